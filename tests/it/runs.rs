//! Runs end to end over real TCP on 127.0.0.1: a protocol is posted, runs on the simulated
//! rig, is stored and exported; queued runs follow; pause/abort; e-stop; shutdown closes a
//! running run as aborted.

use crate::common::{self, ADMIN, OPERATOR, VIEWER, call, json, take_control, wait_for_run};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_protocol_runs_to_done_is_stored_and_exports_as_csv_and_json() {
    let d = common::start("runs-e2e").await;
    let base = format!("http://{}", d.local_addr);
    let b2 = base.clone();
    tokio::task::spawn_blocking(move || {
        let base = b2;
        take_control(&base);
        let (s, b) = call(
            "POST",
            &format!("{base}/api/v1/runs"),
            Some(OPERATOR),
            Some(&common::short_protocol(1.5)),
        );
        assert_eq!(s, 201, "{b}");
        let id = json(&b)["id"].as_i64().unwrap();
        // A second run queues behind the first.
        let (s, b) = call(
            "POST",
            &format!("{base}/api/v1/runs"),
            Some(OPERATOR),
            Some(&common::short_protocol(0.5)),
        );
        assert_eq!(s, 201, "{b}");
        let id2 = json(&b)["id"].as_i64().unwrap();
        let run = wait_for_run(&base, id, 60.0);
        assert_eq!(run["state"], "done", "{run}");
        let n = run["sample_count"].as_u64().unwrap();
        assert!(n > 50, "{run}");
        assert_eq!(
            run["start"]["specimen"]["powder"],
            "carbonyl iron powder, median 1.94 µm"
        );
        assert!(
            run["start"]["calibration_ids"][1]
                .as_str()
                .unwrap()
                .starts_with("LC2-crosstalk-assumed")
        );
        assert_eq!(
            run["start"]["rig_description"]["geometry"]["lz_m"]["value"],
            0.0365
        );
        // CSV: one row per stored sample, void ratio falling while compacting.
        let (s, csv_text) = call(
            "GET",
            &format!("{base}/api/v1/runs/{id}/samples?format=csv"),
            Some(VIEWER),
            None,
        );
        assert_eq!(s, 200);
        let mut rdr = csv::Reader::from_reader(csv_text.as_bytes());
        let headers = rdr.headers().unwrap().clone();
        let e_col = headers
            .iter()
            .position(|h| h == "void_ratio")
            .expect("void_ratio column");
        assert!(
            headers.iter().any(|h| h == "lc2_raw_1"),
            "raw channels kept: {headers:?}"
        );
        let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
        assert_eq!(rows.len() as u64, n);
        let e_first: f64 = rows[0][e_col].parse().unwrap();
        let e_last: f64 = rows[rows.len() - 1][e_col].parse().unwrap();
        assert!(e_last < e_first - 0.05, "{e_first} → {e_last}");
        // Decimated and ranged.
        let (_, every) = call(
            "GET",
            &format!("{base}/api/v1/runs/{id}/samples?format=csv&every=10"),
            Some(VIEWER),
            None,
        );
        assert_eq!(every.lines().count() as u64 - 1, n.div_ceil(10));
        let (s, j) = call(
            "GET",
            &format!("{base}/api/v1/runs/{id}/samples?format=json&from=0&to=0.5"),
            Some(VIEWER),
            None,
        );
        assert_eq!(s, 200);
        let v = json(&j);
        let samples = v["samples"].as_array().unwrap();
        assert!(!samples.is_empty() && (samples.len() as u64) < n);
        // Events.
        let (_, ev) = call(
            "GET",
            &format!("{base}/api/v1/runs/{id}/events"),
            Some(VIEWER),
            None,
        );
        assert!(
            ev.contains("step_started") && ev.contains("step_finished"),
            "{ev}"
        );
        // The queued run followed.
        let run2 = wait_for_run(&base, id2, 60.0);
        assert_eq!(run2["state"], "done");
        // A run aborted while still queued is closed in the store, never started. The run
        // ahead of it only holds (a long compaction could end on a limit before the abort).
        let holding =
            common::short_protocol(0.1).replace("\"duration_s\":0.3", "\"duration_s\":60.0");
        assert!(holding.contains("60.0"));
        let (_, b) = call(
            "POST",
            &format!("{base}/api/v1/runs"),
            Some(OPERATOR),
            Some(&holding),
        );
        let id3 = json(&b)["id"].as_i64().unwrap();
        let (_, b) = call(
            "POST",
            &format!("{base}/api/v1/runs"),
            Some(OPERATOR),
            Some(&common::short_protocol(0.5)),
        );
        let id4 = json(&b)["id"].as_i64().unwrap();
        let (s, b) = call(
            "POST",
            &format!("{base}/api/v1/runs/{id4}/abort"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200, "{b}");
        let run4 = wait_for_run(&base, id4, 10.0);
        assert_eq!(run4["state"], "aborted");
        assert_eq!(run4["sample_count"], 0);
        assert!(
            run4["stop"]["reason"]
                .as_str()
                .unwrap()
                .contains("removed from the queue by olga"),
            "{run4}"
        );
        let (s, b) = call(
            "POST",
            &format!("{base}/api/v1/runs/{id3}/abort"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200, "{b}");
        assert_eq!(wait_for_run(&base, id3, 10.0)["state"], "aborted");
        // Lists and filters.
        let (_, l) = call(
            "GET",
            &format!("{base}/api/v1/runs?state=done&tag=test&limit=1"),
            Some(VIEWER),
            None,
        );
        let l = json(&l);
        assert_eq!(l["total"], 2, "{l}");
        assert_eq!(l["items"].as_array().unwrap().len(), 1);
        assert_eq!(l["next_offset"], 1);
        // Soft delete (admin), audited, hidden from lists.
        let (s, b) = call(
            "DELETE",
            &format!("{base}/api/v1/runs/{id2}?reason=test"),
            Some(ADMIN),
            None,
        );
        assert_eq!(s, 200, "{b}");
        let (_, l) = call(
            "GET",
            &format!("{base}/api/v1/runs?state=done"),
            Some(VIEWER),
            None,
        );
        assert_eq!(json(&l)["total"], 1);
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pause_resume_and_abort_change_the_run_state() {
    let d = common::start("runs-control").await;
    let base = format!("http://{}", d.local_addr);
    let b2 = base.clone();
    tokio::task::spawn_blocking(move || {
        let base = b2;
        take_control(&base);
        let (_, b) = call(
            "POST",
            &format!("{base}/api/v1/runs"),
            Some(OPERATOR),
            Some(&common::short_protocol(30.0)),
        );
        let id = json(&b)["id"].as_i64().unwrap();
        let live = |base: &str| {
            json(
                &call(
                    "GET",
                    &format!("{base}/api/v1/runs/{id}"),
                    Some(VIEWER),
                    None,
                )
                .1,
            )["live"]["state"]
                .clone()
        };
        let t0 = std::time::Instant::now();
        while live(&base) != "running" {
            assert!(t0.elapsed().as_secs() < 20, "never running");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        let (s, _) = call(
            "POST",
            &format!("{base}/api/v1/runs/{id}/pause"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200);
        std::thread::sleep(std::time::Duration::from_millis(200));
        assert_eq!(live(&base), "paused");
        let (s, _) = call(
            "POST",
            &format!("{base}/api/v1/runs/{id}/resume"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200);
        std::thread::sleep(std::time::Duration::from_millis(200));
        assert_eq!(live(&base), "running");
        let (s, _) = call(
            "POST",
            &format!("{base}/api/v1/runs/{id}/abort"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200);
        let run = wait_for_run(&base, id, 10.0);
        assert_eq!(run["state"], "aborted");
        assert!(run["sample_count"].as_u64().unwrap() > 0, "data kept");
        // Controlling a finished run is a conflict.
        let (s, _) = call(
            "POST",
            &format!("{base}/api/v1/runs/{id}/pause"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 409);
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estop_needs_no_token_stops_motion_faults_the_run_and_needs_a_reset() {
    let d = common::start("runs-estop").await;
    let base = format!("http://{}", d.local_addr);
    let b2 = base.clone();
    tokio::task::spawn_blocking(move || {
        let base = b2;
        take_control(&base);
        let (_, b) = call("POST", &format!("{base}/api/v1/runs"), Some(OPERATOR), Some(&common::short_protocol(30.0)));
        let id = json(&b)["id"].as_i64().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1500));
        let (s, b) = call("POST", &format!("{base}/api/v1/rig/estop"), None, None);
        assert_eq!(s, 200, "{b}");
        let run = wait_for_run(&base, id, 10.0);
        assert_eq!(run["state"], "faulted");
        assert!(run["stop"]["fault"].as_str().unwrap().contains("emergency stop"), "{run}");
        let pos = |base: &str| json(&call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None).1)["sample"]["axes"][1]["position_m"].as_f64().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(200));
        let p1 = pos(&base);
        std::thread::sleep(std::time::Duration::from_millis(500));
        assert!((pos(&base) - p1).abs() < 2e-6, "motion after e-stop");
        let (_, r) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
        assert_eq!(json(&r)["estopped"], true);
        // Jogging is refused until a reset.
        let jog = r#"{"plate":"x_plus","velocity_m_per_s":0.001,"duration_s":0.1}"#;
        let (s, b) = call("POST", &format!("{base}/api/v1/rig/jog"), Some(OPERATOR), Some(jog));
        assert_eq!(s, 422, "{b}");
        assert!(b.contains("emergency-stopped"), "{b}");
        let (s, _) = call("POST", &format!("{base}/api/v1/rig/reset"), Some(OPERATOR), None);
        assert_eq!(s, 200);
        let (s, b) = call("POST", &format!("{base}/api/v1/rig/jog"), Some(OPERATOR), Some(jog));
        assert_eq!(s, 200, "{b}");
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_faults_the_run_stops_motion_and_keeps_what_was_stored() {
    let mut cfg = common::config("runs-diskfull");
    cfg.test_store_page_limit = Some(8);
    let d = common::start_with(cfg).await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        take_control(&base);
        let (_, b) = call("POST", &format!("{base}/api/v1/runs"), Some(OPERATOR), Some(&common::short_protocol(60.0)));
        let id = json(&b)["id"].as_i64().unwrap();
        let run = wait_for_run(&base, id, 60.0);
        assert_eq!(run["state"], "faulted", "{run}");
        let fault = run["stop"]["fault"].as_str().unwrap();
        assert!(fault.contains("the run store failed") && fault.contains("full"), "{fault}");
        let pos = |base: &str| json(&call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None).1)["sample"]["axes"][1]["position_m"].as_f64().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(300));
        let p1 = pos(&base);
        std::thread::sleep(std::time::Duration::from_millis(500));
        assert!((pos(&base) - p1).abs() < 2e-6, "motion after the store failed");
        // What was committed before the disk filled is still readable.
        let (s, csv_text) = call("GET", &format!("{base}/api/v1/runs/{id}/samples"), Some(VIEWER), None);
        assert_eq!(s, 200);
        assert_eq!(csv_text.lines().count() as u64 - 1, run["sample_count"].as_u64().unwrap());
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_closes_the_running_run_as_aborted() {
    let cfg = common::config("runs-shutdown");
    let dir = cfg.data_dir.clone();
    let d = common::start_with(cfg).await;
    let base = format!("http://{}", d.local_addr);
    let b2 = base.clone();
    let id = tokio::task::spawn_blocking(move || {
        take_control(&b2);
        let (_, b) = call(
            "POST",
            &format!("{b2}/api/v1/runs"),
            Some(OPERATOR),
            Some(&common::short_protocol(30.0)),
        );
        std::thread::sleep(std::time::Duration::from_millis(1500));
        json(&b)["id"].as_i64().unwrap()
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
    let store = biax::store::Store::open(&dir).unwrap();
    let rec = store.get_run(biax::store::RunId(id)).unwrap();
    assert_eq!(rec.state, biax::store::RunState::Aborted);
    assert_eq!(rec.stop.unwrap().reason, "shutdown");
    assert!(rec.sample_count > 10);
}

/// A run deleted once is gone from the lists; deleting it again is the documented 409 (the
/// store's "already deleted" is a conflict with the run's state, not a store failure).
#[tokio::test]
async fn deleting_a_deleted_run_again_is_a_conflict() {
    let d = common::start("runs-delete-twice").await;
    let start = biax::store::RunStart {
        name: "finished".into(),
        operator: "ada".into(),
        tags: vec!["test".into()],
        backend: "kinematic".into(),
        software_version: "test".into(),
        protocol: serde_json::json!({}),
        rig_description: serde_json::json!({}),
        calibration_ids: Vec::new(),
        specimen: serde_json::json!({}),
    };
    let id = d.store.create_run(&start).unwrap();
    d.store
        .stop_run(
            id,
            &biax::store::RunStop {
                state: biax::store::RunState::Done,
                reason: "test".into(),
                fault: None,
            },
        )
        .unwrap();
    let uri = format!("/api/v1/runs/{}?reason=test", id.0);
    let (s, b) = common::oneshot(&d.state, "DELETE", &uri, Some(ADMIN), "").await;
    assert_eq!(s, 200, "{b}");
    let (s, b) = common::oneshot(&d.state, "DELETE", &uri, Some(ADMIN), "").await;
    assert_eq!(s, 409, "{b}");
    assert_eq!(json(&b)["error"]["code"], "conflict", "{b}");
    assert!(b.contains("already deleted"), "{b}");
    d.shutdown().await.unwrap();
}
