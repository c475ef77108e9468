//! An operator's day over real TCP on the kinematic rig: the paper's two protocols (quicker),
//! one after the other, with a new specimen between them. A protocol that needs the box at
//! its filling size is refused on a closed box, or waits in the queue, naming what is off;
//! the New specimen action (`POST /rig/specimen`) goes first in line and makes the start;
//! the idle rig shows the specimen in it; runs tell their backend, rig, duration and time
//! into the run.

use crate::common::{self, OPERATOR, VIEWER, call, json, wait_for_run};

/// A shipped example, quicker (faster approach and compaction to 20 kPa, short hold, quick
/// unload), keeping its `start` requirements.
fn quick_example(name: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("protocols/examples")
        .join(name);
    let mut p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert!(
        p["start"]["box_at_filling_size"].as_bool() == Some(true),
        "{name} says it starts at the filling size"
    );
    p["steps"] = serde_json::json!([
        { "label": "approach x until contact", "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.002, "contact_force_n": 2.0 } },
        { "label": "compact x", "sample_rate_hz": 20.0, "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.002 } }, "until": { "stress_pa": 20000.0 } },
        { "label": "hold", "hold": { "duration_s": 0.5 } },
        { "label": "unload x", "unload": { "axis": "x", "rate_pa_per_s": 20000.0, "to_stress_pa": 0.0 } }
    ]);
    p.to_string()
}

fn post(base: &str, path: &str, body: Option<&str>) -> (u16, serde_json::Value) {
    let (s, b) = call("POST", &format!("{base}{path}"), Some(OPERATOR), body);
    (
        s,
        if b.is_empty() {
            serde_json::Value::Null
        } else {
            json(&b)
        },
    )
}

fn rig(base: &str) -> serde_json::Value {
    let (s, b) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
    assert_eq!(s, 200, "{b}");
    json(&b)
}

fn run_to_done(base: &str, id: i64) -> serde_json::Value {
    let run = wait_for_run(base, id, 300.0);
    assert_eq!(run["state"], "done", "run {id}: {run}");
    run
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_paper_protocols_run_back_to_back_with_a_new_specimen_between_them() {
    let d = common::start("specimen-day").await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        common::take_control(&base);
        let r = rig(&base);
        assert_eq!(r["specimen"]["runs_since_filled"], 0, "{}", r["specimen"]);
        assert!(
            r["loop_health"]["watchdog_s"].as_f64().unwrap() > 0.0,
            "{}",
            r["loop_health"]
        );

        // Run 1: the plain paper protocol, from the start-up box.
        let plain = quick_example("uniaxial_x.json");
        let (s, v) = post(&base, "/api/v1/runs", Some(&plain));
        assert_eq!(s, 201, "{v}");
        let first = v["id"].as_i64().unwrap();
        run_to_done(&base, first);
        let r = rig(&base);
        assert_eq!(r["specimen"]["runs_since_filled"], 1, "{}", r["specimen"]);
        assert!(
            r["specimen"]["summary"]
                .as_str()
                .unwrap()
                .contains("compacted by 1 run"),
            "{}",
            r["specimen"]
        );

        // The precompacted protocol on the closed box: refused, saying what is off and how
        // to fix it.
        let pre = quick_example("uniaxial_x_precompacted_z.json");
        let (s, v) = post(&base, "/api/v1/runs", Some(&pre));
        assert_eq!(s, 409, "{v}");
        assert_eq!(v["error"]["code"], "rig_not_at_start", "{v}");
        let m = v["error"]["message"].as_str().unwrap();
        assert!(
            m.contains("not at its filling size") && m.contains("New specimen"),
            "{m}"
        );

        // A new specimen made from the precompacted protocol's preparation.
        let (s, v) = post(&base, "/api/v1/rig/specimen", Some(&pre));
        assert_eq!(s, 201, "{v}");
        let fill = v["id"].as_i64().unwrap();
        run_to_done(&base, fill);
        let r = rig(&base);
        assert_eq!(r["specimen"]["filled_by_run"], fill, "{}", r["specimen"]);
        assert_eq!(r["specimen"]["runs_since_filled"], 0);
        let (_, b) = call(
            "GET",
            &format!("{base}/api/v1/runs/{fill}/events"),
            Some(VIEWER),
            None,
        );
        let events = json(&b);
        let kinds: Vec<&str> = events["events"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["kind"].as_str().unwrap())
            .collect();
        assert!(
            kinds.contains(&"tare") && kinds.contains(&"specimen"),
            "{kinds:?}"
        );

        // Run 2: the precompacted protocol now starts.
        let (s, v) = post(&base, "/api/v1/runs", Some(&pre));
        assert_eq!(s, 201, "{v}");
        let second = v["id"].as_i64().unwrap();
        run_to_done(&base, second);

        // The runs list tells them apart.
        let (_, b) = call("GET", &format!("{base}/api/v1/runs"), Some(VIEWER), None);
        let list = json(&b);
        let item = list["items"]
            .as_array()
            .unwrap()
            .iter()
            .find(|i| i["id"] == second)
            .unwrap()
            .clone();
        assert_eq!(item["backend"], "kinematic", "{item}");
        assert!(
            item["rig"].as_str().unwrap().contains("Braunschweig"),
            "{item}"
        );
        assert!(item["duration_s"].as_f64().unwrap() > 1.0, "{item}");
        // Events carry the time into the run; the CSV too.
        let (_, b) = call(
            "GET",
            &format!("{base}/api/v1/runs/{second}/events"),
            Some(VIEWER),
            None,
        );
        let events = json(&b);
        let ev = &events["events"].as_array().unwrap()[0];
        assert!(ev["t_run_s"].as_f64().unwrap().abs() < 1.0, "{ev}");
        let (s, csv) = call(
            "GET",
            &format!("{base}/api/v1/runs/{second}/samples?format=csv"),
            Some(VIEWER),
            None,
        );
        assert_eq!(s, 200);
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        assert_eq!(&header[..2], &["time_s", "t_run_s"]);
        let first_row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
        assert_eq!(first_row[1], "0", "{first_row:?}");
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_queued_run_that_needs_the_filling_size_waits_for_a_new_specimen_which_goes_first() {
    let d = common::start("specimen-queue").await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        common::take_control(&base);
        let (s, v) = post(&base, "/api/v1/runs", Some(&common::short_protocol(1.0)));
        assert_eq!(s, 201, "{v}");
        let first = v["id"].as_i64().unwrap();
        let pre = quick_example("uniaxial_x_precompacted_z.json");
        let (s, v) = post(&base, "/api/v1/runs", Some(&pre));
        assert_eq!(s, 201, "queued behind a running run: {v}");
        let waiting = v["id"].as_i64().unwrap();
        run_to_done(&base, first);
        // The queue waits, saying why (checked on states, not on time).
        let t0 = std::time::Instant::now();
        let why = loop {
            let r = rig(&base);
            if let Some(w) = r["queue_waiting"].as_str() {
                break w.to_string();
            }
            assert!(
                t0.elapsed().as_secs() < 60,
                "the queue never said it waits: {r}"
            );
            std::thread::sleep(std::time::Duration::from_millis(50));
        };
        assert!(
            why.contains(&format!("run {waiting} waits")) && why.contains("filling size"),
            "{why}"
        );
        // New specimen without a body: the newest run's specimen; it goes before the waiting run.
        let (s, v) = post(&base, "/api/v1/rig/specimen", None);
        assert_eq!(s, 201, "{v}");
        assert_eq!(v["queue_position"], 0, "{v}");
        let fill = v["id"].as_i64().unwrap();
        run_to_done(&base, fill);
        run_to_done(&base, waiting);
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_specimen_needs_control_and_a_protocol_to_take_it_from() {
    let d = common::start("specimen-refused").await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        let (s, v) = post(&base, "/api/v1/rig/specimen", None);
        assert_eq!(s, 409, "{v}");
        assert_eq!(v["error"]["code"], "control_not_held", "{v}");
        assert!(
            v["error"]["message"]
                .as_str()
                .unwrap()
                .contains("Take control"),
            "{v}"
        );
        common::take_control(&base);
        let (s, v) = post(&base, "/api/v1/rig/specimen", None);
        assert_eq!(s, 422, "{v}");
        assert_eq!(v["error"]["code"], "no_specimen_known", "{v}");
        let (s, v) = post(&base, "/api/v1/rig/specimen", Some("{\"metadata\": 3}"));
        assert_eq!(s, 400, "{v}");
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}
