//! The paper's experiment through the HTTP API on the twin: uniaxial compaction in x without
//! and with a z precompaction, both stored; void ratio falls with σx, the precompacted specimen
//! starts denser, and the curves approach each other at high stress.

use biax::daemon::Daemon;
use biax_rig::ValidRig;
use biax_rig::description::Backend;

use crate::common::{self, OPERATOR, VIEWER, call, json, take_control, wait_for_run};

async fn start_twin(tag: &str) -> Daemon {
    // A small slice keeps the test quick; the physics does not depend on the count.
    start_twin_with(tag, 400).await
}

async fn start_twin_with(tag: &str, discs: usize) -> Daemon {
    let mut rig = ValidRig::braunschweig();
    let mut twin = biax_twin::TwinConfig::of(&rig).unwrap();
    twin.disc_count = discs;
    rig.set_section(&twin).unwrap();
    let d = biax::daemon::start(common::config(tag), rig, Backend::Twin)
        .await
        .unwrap();
    let mut snap = d.control.snapshot.clone();
    snap.wait_for(|s| s.sample.is_some()).await.unwrap();
    d
}

/// The paper's protocol, quicker: approach, compact x at the plates' top speed to 10 kPa, hold (a
/// stress range wide enough that the twin's collapses and its lag under load leave a common
/// range of loading for both curves).
fn protocol(precompaction_pa: Option<f64>) -> String {
    protocol_for(precompaction_pa, 1.94e-6, 10_000.0)
}

fn protocol_for(precompaction_pa: Option<f64>, median_diameter_m: f64, until_pa: f64) -> String {
    let mut p: serde_json::Value =
        serde_json::from_str(include_str!("../../protocols/examples/uniaxial_x.json")).unwrap();
    p["metadata"]["name"] = "twin: uniaxial compaction in x".into();
    p.as_object_mut().unwrap().remove("start");
    p["specimen"]["median_diameter_m"] = median_diameter_m.into();
    if let Some(s) = precompaction_pa {
        p["specimen"]["preparation"]["precompaction_z"] =
            serde_json::json!({ "kind": "stress", "stress_pa": s, "duration_s": 60.0 });
    }
    p["steps"] = serde_json::json!([
        // Each run gets a fresh slice of its own history.
        { "label": "new specimen", "new_specimen": {} },
        { "label": "approach", "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.002, "contact_force_n": 2.0 } },
        { "label": "compact", "sample_rate_hz": 20.0,
          "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.002 } },
          "until": { "stress_pa": until_pa } },
        { "label": "hold", "hold": { "duration_s": 1.0 } }
    ]);
    p.to_string()
}

/// The loading branches (σx, void ratio) of runs, as the analysis extracts them (the samples
/// of the compact steps above every earlier stress, binned in ln σ).
fn loading_curves(base: &str, ids: &[i64]) -> Vec<Vec<(f64, f64)>> {
    let runs: Vec<String> = ids.iter().map(|i| i.to_string()).collect();
    let (s, b) = call(
        "GET",
        &format!("{base}/api/v1/analysis?runs={}", runs.join(",")),
        Some(VIEWER),
        None,
    );
    assert_eq!(s, 200, "{b}");
    let a = json(&b);
    a["curves"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            c["loading"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    (
                        p["stress_pa"].as_f64().unwrap(),
                        p["void_ratio"].as_f64().unwrap(),
                    )
                })
                .collect()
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
        // The rig says which of its quantities the twin models rather than simulates.
        let (s, b) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
        assert_eq!(s, 200, "{b}");
        let rig = json(&b);
        assert_eq!(rig["backend"], "twin");
        assert_eq!(rig["modelled"][0]["quantity"], "stress_y_pa", "{b}");
        take_control(&base);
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
            assert!(
                twin["message"]
                    .as_str()
                    .unwrap()
                    .contains("σy modelled by plane strain")
            );
            let path = biax::twin::slice_path(&data_dir, id);
            let saved: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            assert!(saved["world"]["discs"].is_object(), "{path:?}");
        }
        let curves = loading_curves(&base, &ids);
        let (loose, pre) = (&curves[0], &curves[1]);
        // Void ratio falls as σx rises along each loading branch.
        for c in [loose, pre] {
            let (first, last) = (c[0], c[c.len() - 1]);
            assert!(last.0 > 3.0 * first.0 && last.1 < first.1 - 0.05, "{c:?}");
            let falling = c.windows(2).filter(|w| w[1].1 <= w[0].1).count();
            assert!(falling * 10 >= (c.len() - 1) * 7, "not falling: {c:?}");
        }
        // The precompacted specimen starts denser…
        let start = |c: &Vec<(f64, f64)>| c[0].1;
        assert!(start(pre) < start(loose) - 0.2, "{pre:?} vs {loose:?}");
        // …and the gap closes as the stress rises.
        let lo = 1.2 * loose[0].0.max(pre[0].0).max(1000.0);
        let top = |c: &Vec<(f64, f64)>| c.iter().map(|p| p.0).fold(0.0, f64::max);
        let hi = 0.9 * top(loose).min(top(pre));
        assert!(hi > 2.0 * lo, "no common stress range: {lo} .. {hi} Pa");
        let gap = |s: f64| void_ratio_at(loose, s) - void_ratio_at(pre, s);
        let (g_lo, g_hi) = (gap(lo), gap(hi));
        println!("gap in E: {g_lo:.3} at {lo:.0} Pa, {g_hi:.3} at {hi:.0} Pa");
        assert!(
            g_lo > 0.0 && g_hi < 0.6 * g_lo,
            "gap {g_lo} at {lo} Pa, {g_hi} at {hi} Pa"
        );
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_runs_with_radii_r_and_2r_follow_one_curve_against_sigma_over_sigma0_in_the_analysis()
{
    let d = start_twin("twin-scaling").await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        take_control(&base);
        let mut ids = Vec::new();
        for diameter in [1.94e-6, 3.88e-6] {
            let (s, b) = call(
                "POST",
                &format!("{base}/api/v1/runs"),
                Some(OPERATOR),
                Some(&protocol_for(None, diameter, 2500.0)),
            );
            assert_eq!(s, 201, "{b}");
            let id = json(&b)["id"].as_i64().unwrap();
            let run = wait_for_run(&base, id, 240.0);
            assert_eq!(run["state"], "done", "{run}");
            ids.push(id);
        }
        // Van der Waals cohesion: F_C ∝ r, so σ0 ∝ 1/r. The analysis reads r and F_C from the
        // twin's record; against σ/σ0 the two loading branches are one curve, against σ not.
        let (s, b) = call(
            "GET",
            &format!(
                "{base}/api/v1/analysis?runs={},{}&dimension=3",
                ids[0], ids[1]
            ),
            Some(VIEWER),
            None,
        );
        assert_eq!(s, 200, "{b}");
        let a = json(&b);
        let r0 = a["curves"][0]["radius_m"].as_f64().unwrap();
        let r1 = a["curves"][1]["radius_m"].as_f64().unwrap();
        assert!((r1 / r0 - 2.0).abs() < 1e-9, "{b}");
        let s0 = a["curves"][0]["sigma0_pa"].as_f64().unwrap();
        let s1 = a["curves"][1]["sigma0_pa"].as_f64().unwrap();
        assert!((s0 / s1 - 2.0).abs() < 1e-6, "σ0 {s0} vs {s1}");
        let branch = |k: usize, scaled: bool| -> Vec<(f64, f64)> {
            a["curves"][k]["loading"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    let sigma = p["stress_pa"].as_f64().unwrap();
                    let x = if scaled { sigma / [s0, s1][k] } else { sigma };
                    (x, p["void_ratio"].as_f64().unwrap())
                })
                .collect()
        };
        // The median gap: single bins at the lowest stresses, where E is steepest, are noisy.
        let mean_gap = |scaled: bool| {
            let (f, c) = (branch(0, scaled), branch(1, scaled));
            let mut gaps: Vec<f64> = f
                .iter()
                .map(|p| (p.1 - void_ratio_at(&c, p.0)).abs())
                .filter(|g| g.is_finite())
                .collect();
            assert!(
                gaps.len() >= 5,
                "too little overlap (scaled {scaled}): {f:?} {c:?}"
            );
            gaps.sort_by(f64::total_cmp);
            gaps[gaps.len() / 2]
        };
        let (scaled, raw) = (mean_gap(true), mean_gap(false));
        println!("median |ΔE| against σ/σ0: {scaled:.4}; against σ: {raw:.4}");
        // Real-time runs are not repeatable to the disc: the slice's thread sees the plates at
        // slightly different instants each run and a yielding packing amplifies that, so the
        // branches agree within the run-to-run noise of E here (0.004–0.13 in repeated runs),
        // not exactly as on the stepped clock, where twin/tests/twin.rs finds them
        // identical. Against raw σ they differ by the σ0 ratio (0.3–0.5).
        assert!(
            scaled < 0.2 && raw > 1.5 * scaled,
            "E(σ/σ0) differs by {scaled} (median), E(σ) by {raw}"
        );
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

/// The twin's loads never lag its plates in the daemon: a twin run advances on the twin's own
/// clock (rig time = simulated time), so the shipped protocol's slow approach feels the powder
/// as the dry run does, instead of closing the box to its limit while the slice's thread fell
/// behind (the approach once felt ≤ 1.2 N while the box closed from 130 to 70.8 mm). The pace
/// is on the API and in the metrics.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_twin_runs_on_its_own_clock_so_its_loads_never_lag_the_plates() {
    // The default slice: the size at which the slice's thread fell behind the plates.
    let d = start_twin_with("twin-clock", 2000).await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        let mut p: serde_json::Value = serde_json::from_str(&protocol(None)).unwrap();
        // The shipped protocol's approach: 0.5 mm/s until 2 N.
        p["steps"][1]["approach"]["speed_m_per_s"] = 0.0005.into();
        p["steps"][2]["until"]["stress_pa"] = 3000.0.into();
        take_control(&base);
        let (s, b) = call(
            "POST",
            &format!("{base}/api/v1/runs"),
            Some(OPERATOR),
            Some(&p.to_string()),
        );
        assert_eq!(s, 201, "{b}");
        let id = json(&b)["id"].as_i64().unwrap();
        let run = wait_for_run(&base, id, 300.0);
        assert_eq!(run["state"], "done", "{run}");
        let (_, b) = call(
            "GET",
            &format!("{base}/api/v1/runs/{id}/events"),
            Some(VIEWER),
            None,
        );
        let events = json(&b);
        let approach = events["events"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| {
                e["kind"] == "step_finished"
                    && e["message"].as_str().unwrap().starts_with("step 1 ")
            })
            .unwrap_or_else(|| panic!("no end of the approach: {b}"));
        let message = approach["message"].as_str().unwrap();
        assert!(message.contains("contact felt"), "{message}");
        // Felt where the powder is: the box barely closed (it fills the box at 130 mm).
        let (_, b) = call(
            "GET",
            &format!("{base}/api/v1/runs/{id}/samples?format=json"),
            Some(VIEWER),
            None,
        );
        let v = json(&b);
        let t_contact = approach["time_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("{approach}"));
        let lx_at_contact = v["samples"]
            .as_array()
            .unwrap()
            .iter()
            .take_while(|s| s["time_s"].as_f64().unwrap() <= t_contact)
            .last()
            .map(|s| s["derived"]["lx_m"].as_f64().unwrap())
            .unwrap();
        assert!(
            lx_at_contact > 0.12,
            "contact felt only at Lx = {lx_at_contact} m"
        );
        // The clock and its pace, on the API and in the metrics.
        let (_, b) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
        let rig = json(&b);
        assert_eq!(rig["clock"]["kind"], "twin", "{b}");
        let pace = rig["clock"]["rig_time_per_wall_time"].as_f64().unwrap();
        assert!(pace > 0.0 && pace < 1.1, "rig time per wall time {pace}");
        let (_, text) = call("GET", &format!("{base}/metrics"), None, None);
        assert!(text.contains("biax_rig_time_per_wall_time "), "{text}");
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}
