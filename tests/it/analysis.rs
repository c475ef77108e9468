//! `GET /api/v1/analysis` through a real daemon on the kinematic simulator: two compaction
//! runs of one powder (loose, and precompacted in z) are analysed, and the numbers are checked
//! against the simulator's powder (E = 2.2 − 0.35 log₁₀(σ/1 kPa) on first loading).

use crate::common::{self, OPERATOR, VIEWER, call, json, wait_for_run};

/// The kinematic powder's compression index (hardware/braunschweig.toml).
const COMPRESSION_INDEX: f64 = 0.35;

fn protocol(precompaction_pa: Option<f64>, compact: bool) -> String {
    let mut p: serde_json::Value =
        serde_json::from_str(include_str!("../../protocols/examples/uniaxial_x.json")).unwrap();
    p["metadata"]["name"] = "analysis test".into();
    p.as_object_mut().unwrap().remove("start");
    if let Some(stress_pa) = precompaction_pa {
        p["specimen"]["preparation"]["precompaction_z"] =
            serde_json::json!({ "kind": "stress", "stress_pa": stress_pa, "duration_s": 1.0 });
    }
    // Each run gets a fresh specimen of its own history (plates home, tare, fill).
    let mut steps = vec![serde_json::json!({ "label": "new specimen", "new_specimen": {} })];
    if compact {
        steps.extend([
            serde_json::json!({ "label": "approach", "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.002, "contact_force_n": 2.0 } }),
            serde_json::json!({ "label": "compact", "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.004 } }, "until": { "stress_pa": 40000.0, "time_s": 20.0 } }),
        ]);
    }
    steps.push(serde_json::json!({ "label": "hold", "hold": { "duration_s": 0.3 } }));
    p["steps"] = serde_json::Value::Array(steps);
    p.to_string()
}

fn run_protocol(base: &str, text: &str) -> i64 {
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/runs"),
        Some(OPERATOR),
        Some(text),
    );
    assert_eq!(s, 201, "{b}");
    let id = json(&b)["id"].as_i64().unwrap();
    let run = wait_for_run(base, id, 120.0);
    assert_eq!(run["state"], "done", "{run}");
    id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_compaction_runs_are_analysed_through_the_api() {
    let d = common::start("analysis").await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        common::take_control(&base);
        let loose = run_protocol(&base, &protocol(None, true));
        let empty = run_protocol(&base, &protocol(None, false));
        let dense = run_protocol(&base, &protocol(Some(5000.0), true));

        let url = format!("{base}/api/v1/analysis?runs={loose},{dense}&min_stress_pa=15000");
        let (s, b) = call("GET", &url, Some(VIEWER), None);
        assert_eq!(s, 200, "{b}");
        let r = json(&b);
        let curves = r["curves"].as_array().unwrap();
        assert_eq!(curves.len(), 2);
        for c in curves {
            assert!(c["samples"].as_u64().unwrap() > 50, "{}", c["samples"]);
            // The approach and the hold are not part of the loading branch.
            assert!(c["dropped"]["outside_loading_steps"].as_u64().unwrap() > 0);
            // r from the specimen's median diameter (1.94 µm).
            assert!((c["radius_m"].as_f64().unwrap() - 0.97e-6).abs() < 1e-12);
            // On the normal compression line −σ ln10 dE/dσ = Cc.
            let top = c["stress_range_pa"][1].as_f64().unwrap();
            let mut checked = 0;
            for p in c["derivative"].as_array().unwrap() {
                let s = p["stress_pa"].as_f64().unwrap();
                if s < 15000.0 || s > top / 1.5 {
                    continue;
                }
                let cc = -p["de_dsigma_per_pa"].as_f64().unwrap() * s * std::f64::consts::LN_10;
                assert!(
                    (cc - COMPRESSION_INDEX).abs() < 0.1 * COMPRESSION_INDEX,
                    "Cc {cc} at {s} Pa in {c}"
                );
                checked += 1;
            }
            assert!(checked >= 3, "only {checked} derivative points on the NCL");
        }
        // One powder: the rescaled derivatives collapse on the NCL, and the precompacted
        // specimen's offset vanishes there (it joins the loose one's curve).
        let collapse = &r["collapse"];
        assert_eq!(collapse["verdict"], "collapsed", "{collapse}");
        let history = r["history"].as_array().unwrap();
        assert_eq!(
            history.len(),
            1,
            "no history offset; curves' ranges {} and {}, {} and {} samples",
            curves[0]["stress_range_pa"],
            curves[1]["stress_range_pa"],
            curves[0]["samples"],
            curves[1]["samples"]
        );
        let offset = history[0]["offset"].as_f64().unwrap();
        assert!(offset.abs() < 0.01, "offset {offset}");
        assert!(
            history[0]["constant_above_pa"].as_f64().unwrap() < 20000.0,
            "{}",
            history[0]
        );
        // The fit: on the NCL E = C − (λ/r) ln(σ/σ_l) for σ ≫ σ_l, so λ = r Cc/ln 10. With
        // every point far above σ_l, σ_l is only an offset the per-run constants absorb: the
        // fit may rightly call itself degenerate (it then gives no intervals). Either way it
        // must not give a wrong λ.
        let expected_m = 0.97e-6 * COMPRESSION_INDEX / std::f64::consts::LN_10;
        match r["fit"]["lambda_m"]["value"].as_f64() {
            Some(lambda_m) => assert!(
                (lambda_m / expected_m - 1.0).abs() < 0.01,
                "λ {lambda_m} m, expected {expected_m} m"
            ),
            None => {
                let note = r["fit_note"].as_str().unwrap_or_default();
                assert!(
                    note.contains("degenerate") && note.contains("Pa"),
                    "no λ and no reason: fit {}, note {note}",
                    r["fit"]
                );
            }
        }
        eprintln!(
            "kinematic: collapse {}, fit {}, fit note {}, history {}",
            r["collapse"], r["fit"], r["fit_note"], r["history"]
        );

        // Bad requests name what was wrong.
        let get = |q: &str| {
            let (s, b) = call(
                "GET",
                &format!("{base}/api/v1/analysis?{q}"),
                Some(VIEWER),
                None,
            );
            (s, json(&b))
        };
        let (s, e) = get("runs=abc");
        assert_eq!(
            (s, e["error"]["field"].as_str()),
            (400, Some("runs")),
            "{e}"
        );
        let (s, e) = get("");
        assert_eq!(s, 400, "{e}");
        let (s, e) = get("runs=999");
        assert_eq!(s, 404, "{e}");
        assert!(
            e["error"]["message"].as_str().unwrap().contains("999"),
            "{e}"
        );
        let (s, e) = get(&format!("runs={loose}&bandwidth_decades=-1"));
        assert_eq!(
            (s, e["error"]["field"].as_str()),
            (400, Some("bandwidth_decades")),
            "{e}"
        );
        let (s, e) = get(&format!("runs={loose}&family=power"));
        assert_eq!(
            (s, e["error"]["field"].as_str()),
            (400, Some("family")),
            "{e}"
        );
        let (s, e) = get(&format!("runs={loose}&colour=red"));
        assert_eq!(s, 400, "{e}");
        let (s, e) = get(&format!("runs={loose},{loose}"));
        assert_eq!(s, 400, "{e}");
        // A run with no compaction step has no loading branch.
        let (s, e) = get(&format!("runs={loose},{empty}"));
        assert_eq!(s, 422, "{e}");
        let message = e["error"]["message"].as_str().unwrap();
        assert!(message.contains(&format!("run {empty}")), "{message}");
        // No token.
        let (s, _) = call(
            "GET",
            &format!("{base}/api/v1/analysis?runs={loose}"),
            None,
            None,
        );
        assert_eq!(s, 401);
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}
