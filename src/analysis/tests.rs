//! Tests of the analysis as a whole: synthetic powders with known truth, and stored runs.

use serde_json::json;

use super::synthetic::{History, Powder, synthetic_curve};
use super::*;
use crate::store::synthetic::{SampleGenerator, ScratchDir};
use crate::store::{RunStart, RunState, RunStop, WriterConfig};

/// Two powders (r and 2r), each prepared two ways: the second way leaves an offset in E that
/// is constant above 30 kPa.
fn two_powders() -> (Vec<Curve>, [f64; 2], f64) {
    let base = Powder {
        noise_sd: 0.002,
        points: 600,
        ..Powder::default()
    };
    let offsets = [0.08, 0.05];
    let sigma_c = 3e4;
    let mut curves = Vec::new();
    for (k, (radius_m, offset)) in [(1e-6, offsets[0]), (2e-6, offsets[1])]
        .into_iter()
        .enumerate()
    {
        let plain = Powder { radius_m, ..base };
        let prepared = Powder {
            radius_m,
            history: Some(History {
                offset,
                constant_above_pa: sigma_c,
                excess: 0.02,
            }),
            ..base
        };
        let mut a = synthetic_curve(&plain, 10 + k as u64, &format!("r{} plain", k + 1)).unwrap();
        let mut b =
            synthetic_curve(&prepared, 20 + k as u64, &format!("r{} prepared", k + 1)).unwrap();
        a.powder = Some(format!("powder {k}"));
        b.powder = Some(format!("powder {k}"));
        curves.push(a);
        curves.push(b);
    }
    (curves, offsets, sigma_c)
}

#[test]
fn r_rescaling_collapses_two_powders_and_finds_the_history_offset() {
    let (curves, offsets, sigma_c) = two_powders();
    let options = AnalysisOptions {
        min_stress_pa: Some(5e4),
        ..AnalysisOptions::default()
    };
    let report = analyze_curves(curves, &options).unwrap();

    eprintln!(
        "raw score {:?}, rescaled {:?}, history {:?}",
        report.raw_collapse, report.collapse, report.history
    );
    // Raw derivatives: a factor 2 between the powders, score about ln(2)/2 ≈ 0.35.
    let raw = report.raw_collapse.as_ref().expect("raw score");
    assert!(raw.score > 0.25, "raw score {}", raw.score);
    assert_eq!(raw.verdict, Verdict::NotCollapsed);
    // Rescaled by r: one curve.
    let c = report.collapse.as_ref().expect("rescaled score");
    assert!(
        c.noise_floor < c.threshold / 2.0,
        "noise floor {}",
        c.noise_floor
    );
    assert!(c.score < c.threshold, "rescaled score {}", c.score);
    assert_eq!(c.verdict, Verdict::Collapsed);

    // The offsets, each against the plain curve of its powder.
    assert_eq!(report.history.len(), 2, "{:?}", report.history);
    for (h, truth) in report.history.iter().zip(offsets) {
        assert!(h.curve.ends_with("prepared") && h.reference.ends_with("plain"));
        assert!(
            (h.offset - truth).abs() < 3.0 * h.offset_se + 0.003,
            "offset {} ± {} vs {truth}",
            h.offset,
            h.offset_se
        );
        let found = h
            .constant_above_pa
            .expect("a constant offset above some stress");
        assert!(
            (sigma_c / 2.0..sigma_c * 2.0).contains(&found),
            "constant above {found} Pa, truth {sigma_c} Pa"
        );
    }

    // The joint fit above σ_c, where the history is only an offset: λ and σ_l recovered.
    let fit = report.fit.as_ref().expect("fit");
    let truth = Powder::default();
    assert!(fit.lambda_m.covers(truth.lambda_m), "{:?}", fit.lambda_m);
    assert!(
        fit.sigma_l_pa.covers(truth.sigma_l_pa),
        "{:?}",
        fit.sigma_l_pa
    );
    assert_eq!(fit.offsets.len(), 4);
    // And the offsets C_k differ by the history offsets.
    assert!((fit.offsets[1].value - fit.offsets[0].value - offsets[0]).abs() < 0.01);
}

#[test]
fn a_single_powder_without_rescaling_does_not_pass_as_collapsed_with_radii_apart() {
    // Same λ and σ_l, radii r and 4r, rescaling "forgotten" (radius set equal): the score
    // sees the factor 4.
    let (mut curves, _, _) = two_powders();
    curves.retain(|c| c.label.ends_with("plain"));
    curves[1].radius_m = curves[0].radius_m;
    curves[1]
        .points
        .iter_mut()
        .for_each(|p| p.void_ratio = 2.5 + (p.void_ratio - 2.5) / 2.0);
    let options = AnalysisOptions {
        min_stress_pa: Some(5e4),
        ..AnalysisOptions::default()
    };
    let report = analyze_curves(curves, &options).unwrap();
    let c = report.collapse.unwrap();
    assert!(c.score > 3.0 * c.threshold, "score {}", c.score);
    assert_eq!(c.verdict, Verdict::NotCollapsed, "score {}", c.score);
}

#[test]
fn sigma0_scaling_needs_a_cohesion_force_and_says_so() {
    let (curves, _, _) = two_powders();
    let options = AnalysisOptions {
        pressure_scale: PressureScale::Sigma0,
        ..AnalysisOptions::default()
    };
    let report = analyze_curves(curves.clone(), &options).unwrap();
    assert!(report.collapse.is_none());
    assert!(report.collapse_note.unwrap().contains("cohesion_force_n"));
    let options = AnalysisOptions {
        cohesion_force_n: Some(1e-9),
        ..options
    };
    let report = analyze_curves(curves, &options).unwrap();
    let first = &report.curves[0];
    let s0 = first.sigma0_pa.unwrap();
    assert!((s0 - 1e-9 / 1e-12).abs() < 1e-6 * s0, "σ0 = F_C/r² in 3D");
    assert!(first.loading[0].cohesion_ratio.is_some());
}

#[test]
fn bad_options_are_named() {
    let (curves, _, _) = two_powders();
    for (options, name) in [
        (
            AnalysisOptions {
                bandwidth_decades: -1.0,
                ..Default::default()
            },
            "bandwidth_decades",
        ),
        (
            AnalysisOptions {
                dimension: 1,
                ..Default::default()
            },
            "dimension",
        ),
        (
            AnalysisOptions {
                pressure_scale: PressureScale::Fixed { stress_pa: 0.0 },
                ..Default::default()
            },
            "characteristic_pressure_pa",
        ),
        (
            AnalysisOptions {
                min_stress_pa: Some(f64::NAN),
                ..Default::default()
            },
            "min_stress_pa",
        ),
    ] {
        let err = analyze_curves(curves.clone(), &options).unwrap_err();
        assert!(err.to_string().contains(name), "{err}");
    }
}

fn start(specimen: serde_json::Value) -> RunStart {
    RunStart {
        name: "analysis test".into(),
        operator: "ada".into(),
        tags: vec![],
        backend: "kinematic".into(),
        software_version: "0.1.0".into(),
        protocol: json!({ "steps": [] }),
        rig_description: json!({}),
        calibration_ids: vec![],
        specimen,
    }
}

fn store_run(
    store: &crate::store::Store,
    specimen: serde_json::Value,
    samples: Vec<biax_rig::types::Sample>,
) -> RunId {
    let mut writer = store
        .begin_run(&start(specimen), WriterConfig::default())
        .unwrap();
    for s in samples {
        writer.push_blocking(s).unwrap();
    }
    writer
        .finish(RunStop {
            state: RunState::Done,
            reason: "done".into(),
            fault: None,
        })
        .unwrap();
    writer.run()
}

fn full_specimen() -> serde_json::Value {
    json!({"powder": "iron", "mass_kg": 1.0, "particle_density_kg_per_m3": 7800.0, "median_diameter_m": 2e-6})
}

#[test]
fn stored_runs_give_their_loading_branch_or_say_what_is_missing() {
    let dir = ScratchDir::new("analysis").unwrap();
    let store = crate::store::Store::open(dir.path()).unwrap();
    let mut generator = SampleGenerator::new(3);
    let rising: Vec<_> = (0..2000).map(|_| generator.next_sample()).collect();

    // Complete specimen: E from the volume, r from the diameter.
    let run = store_run(&store, full_specimen(), rising.clone());
    let c = curve_from_run(&store, run, StressAxis::X).unwrap();
    assert_eq!(c.radius_m, Some(1e-6));
    let s = &rising[100];
    let e = s.derived.volume_m3 * 7800.0 - 1.0;
    assert!(c.points.iter().any(|p| (p.void_ratio - e).abs() < 1e-12));

    // No mass, no density, and samples without a derived void ratio.
    let mut bare = rising.clone();
    bare.iter_mut().for_each(|s| s.derived.void_ratio = None);
    let run = store_run(&store, json!({"powder": "iron"}), bare);
    let err = curve_from_run(&store, run, StressAxis::X).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains(&format!("run {run}")) && text.contains("mass_kg"),
        "{text}"
    );

    // Too few points.
    let run = store_run(&store, full_specimen(), rising[..5].to_vec());
    let err = curve_from_run(&store, run, StressAxis::X).unwrap_err();
    assert!(err.to_string().contains("5 usable loading points"), "{err}");

    // Non-monotone σ: up, down (an unload), up again past the first peak. The unload and the
    // reloading below the old peak are left out and counted.
    let mut zigzag = rising[..1000].to_vec();
    let peak = zigzag[999].derived.stress_x_pa;
    let mut t = zigzag[999].time_s;
    let mut seq = zigzag[999].sequence;
    for k in 0..1000 {
        let mut s = zigzag[999 - k.min(999)].clone();
        t += 1e-3;
        seq += 1;
        s.time_s = t;
        s.sequence = seq;
        if k >= 500 {
            // Reloading, then beyond the old peak.
            s.derived.stress_x_pa = peak * (0.5 + (k - 500) as f64 / 400.0);
        } else {
            s.derived.stress_x_pa = peak * (1.0 - k as f64 / 1000.0);
        }
        zigzag.push(s);
    }
    let run = store_run(&store, full_specimen(), zigzag);
    let c = curve_from_run(&store, run, StressAxis::X).unwrap();
    assert!(c.dropped.below_previous_maximum >= 700, "{:?}", c.dropped);
    assert!(c.points.windows(2).all(|w| w[1].stress_pa > w[0].stress_pa));

    // A twin run: the specimen the twin built (its `twin` event) gives the mass, r and F_C.
    let mut writer = store
        .begin_run(&start(full_specimen()), WriterConfig::default())
        .unwrap();
    writer
        .push_event(crate::store::RunEvent::now(
            0.0,
            "twin",
            "twin specimen",
            json!({ "report": { "mass_kg": 0.5, "units": { "radius_m": 3e-6, "cohesion_force_n": 1.2e-6, "sigma0_pa": 1e5 } } }),
        ))
        .unwrap();
    for s in rising.clone() {
        writer.push_blocking(s).unwrap();
    }
    writer
        .finish(RunStop {
            state: RunState::Done,
            reason: "done".into(),
            fault: None,
        })
        .unwrap();
    let c = curve_from_run(&store, writer.run(), StressAxis::X).unwrap();
    assert_eq!((c.radius_m, c.cohesion_force_n), (Some(3e-6), Some(1.2e-6)));
    let e = s.derived.volume_m3 * 7800.0 / 0.5 - 1.0;
    assert!(
        c.points.iter().any(|p| (p.void_ratio - e).abs() < 1e-12),
        "E from the twin's mass"
    );

    // Unknown run: the store's own message names it.
    let err = curve_from_run(&store, RunId(999), StressAxis::X).unwrap_err();
    assert!(err.to_string().contains("run 999 not found"), "{err}");
}
