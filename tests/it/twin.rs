//! The paper's experiment through the HTTP API on the twin: uniaxial compaction in x without
//! and with a z precompaction, both stored; void ratio falls with σx, the precompacted specimen
//! starts denser, and the curves approach each other at high stress.

use biax::daemon::Daemon;
use biax_hardware::ValidRig;
use biax_hardware::description::Backend;

use crate::common::{self, OPERATOR, VIEWER, call, json, wait_for_run};

async fn start_twin(tag: &str) -> Daemon {
    let mut rig = ValidRig::braunschweig();
    // A small slice keeps the test quick; the physics does not depend on the count.
    rig.description.twin.disc_count = 400;
    let d = biax::daemon::start(common::config(tag), rig, Backend::Twin)
        .await
        .unwrap();
    let mut snap = d.control.snapshot.clone();
    snap.wait_for(|s| s.sample.is_some()).await.unwrap();
    d
}

/// The paper's protocol, quicker: approach, compact x at the plates' top speed to 6 kPa, hold.
fn protocol(precompaction_pa: Option<f64>) -> String {
    let mut p: serde_json::Value =
        serde_json::from_str(include_str!("../../protocols/examples/uniaxial_x.json")).unwrap();
    p["metadata"]["name"] = "twin: uniaxial compaction in x".into();
    if let Some(s) = precompaction_pa {
        p["specimen"]["preparation"]["precompaction_z"] =
            serde_json::json!({ "kind": "stress", "stress_pa": s, "duration_s": 60.0 });
    }
    p["steps"] = serde_json::json!([
        { "label": "approach", "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.002, "contact_force_n": 2.0 } },
        { "label": "compact", "sample_rate_hz": 20.0,
          "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.002 } },
          "until": { "stress_pa": 6000.0 } },
        { "label": "hold", "hold": { "duration_s": 1.0 } }
    ]);
    p.to_string()
}

/// (σx, void ratio) of a run's stored samples, binned by 40.
fn curve(base: &str, id: i64) -> Vec<(f64, f64)> {
    let (s, text) = call(
        "GET",
        &format!("{base}/api/v1/runs/{id}/samples?format=csv"),
        Some(VIEWER),
        None,
    );
    assert_eq!(s, 200, "{text}");
    let mut rdr = csv::Reader::from_reader(text.as_bytes());
    let h = rdr.headers().unwrap().clone();
    let col = |name: &str| h.iter().position(|c| c == name).expect(name);
    let (cs, ce) = (col("stress_x_pa"), col("void_ratio"));
    let rows: Vec<(f64, f64)> = rdr
        .records()
        .map(|r| {
            let r = r.unwrap();
            (r[cs].parse().unwrap(), r[ce].parse().unwrap())
        })
        .collect();
    rows.chunks(40)
        .map(|c| {
            let n = c.len() as f64;
            (
                c.iter().map(|p| p.0).sum::<f64>() / n,
                c.iter().map(|p| p.1).sum::<f64>() / n,
            )
        })
        .collect()
}

fn void_ratio_at(curve: &[(f64, f64)], sigma: f64) -> f64 {
    let mut pts = curve.to_vec();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    for w in pts.windows(2) {
        if sigma >= w[0].0 && sigma <= w[1].0 {
            let f = (sigma - w[0].0) / (w[1].0 - w[0].0).max(1e-12);
            return w[0].1 + f * (w[1].1 - w[0].1);
        }
    }
    f64::NAN
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_papers_experiment_on_the_twin_shows_history_dependence_through_the_api() {
    let d = start_twin("twin-e2e").await;
    let base = format!("http://{}", d.local_addr);
    let data_dir = d.state.config.data_dir.clone();
    tokio::task::spawn_blocking(move || {
        let (s, b) = call(
            "POST",
            &format!("{base}/api/v1/rig/control"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200, "{b}");
        let mut ids = Vec::new();
        for pre in [None, Some(300.0)] {
            let (s, b) = call(
                "POST",
                &format!("{base}/api/v1/runs"),
                Some(OPERATOR),
                Some(&protocol(pre)),
            );
            assert_eq!(s, 201, "{b}");
            let id = json(&b)["id"].as_i64().unwrap();
            let run = wait_for_run(&base, id, 240.0);
            assert_eq!(run["state"], "done", "{run}");
            assert_eq!(run["start"]["backend"], "twin", "{run}");
            ids.push(id);
        }
        for &id in &ids {
            // The preparation is in the run's record, and the slice it started from is saved.
            let (s, b) = call(
                "GET",
                &format!("{base}/api/v1/runs/{id}/events"),
                Some(VIEWER),
                None,
            );
            assert_eq!(s, 200);
            let ev = json(&b);
            let twin = ev["events"]
                .as_array()
                .unwrap()
                .iter()
                .find(|e| e["kind"] == "twin")
                .unwrap_or_else(|| panic!("no twin event: {b}"));
            assert!(twin["message"].as_str().unwrap().contains("σy is modelled"));
            let path = biax::twin::slice_path(&data_dir, id);
            let saved: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            assert!(saved["world"]["discs"].is_object(), "{path:?}");
        }
        let loose = curve(&base, ids[0]);
        let pre = curve(&base, ids[1]);
        // Void ratio falls as σx rises along each loading curve.
        for c in [&loose, &pre] {
            let (first, last) = (c[1], c[c.len() - 2]);
            assert!(last.0 > 3.0 * first.0.max(100.0) && last.1 < first.1, "{c:?}");
        }
        // The precompacted specimen starts denser…
        assert!(pre[0].1 < loose[0].1 - 0.2, "{:?} vs {:?}", pre[0], loose[0]);
        // …and the gap closes as the stress rises.
        let lo = 1500.0;
        let hi = 5000.0;
        let gap = |s: f64| void_ratio_at(&loose, s) - void_ratio_at(&pre, s);
        let (g_lo, g_hi) = (gap(lo), gap(hi));
        assert!(g_lo > 0.0 && g_hi < 0.6 * g_lo, "gap {g_lo} at {lo} Pa, {g_hi} at {hi} Pa");
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}
