//! Every example protocol validates and dry-runs to done on the kinematic simulator, with the
//! outcome each is written for.

mod common;

use biax_dry_run::dry_run;
use biax_protocols::executor::ExecState;

fn run(name: &str) -> biax_dry_run::DryRunReport {
    let plan = common::plan(&common::example(name));
    let r = dry_run(&common::rig(), plan, 3600.0).unwrap();
    assert_eq!(
        r.final_state,
        ExecState::Done,
        "{name}: {:?}\n{:#?}",
        r.fault,
        r.steps
    );
    assert!(r.limit_hits.is_empty(), "{name}: {:?}", r.limit_hits);
    r
}

#[test]
fn uniaxial_compaction_reaches_80_kpa_and_unloads() {
    let r = run("uniaxial_x.json");
    assert!(
        (r.peak_stress_pa[0] / 80_000.0 - 1.0).abs() < 0.01,
        "{:?}",
        r.peak_stress_pa
    );
    // Uniaxial in x: the y and z plates see about K0 = 0.5 of it.
    assert!((r.peak_stress_pa[1] / r.peak_stress_pa[0] - 0.5).abs() < 0.02);
    assert!(r.final_void_ratio < r.initial_void_ratio - 0.5);
    assert_eq!(r.steps.len(), 4);
}

#[test]
fn precompacted_specimen_starts_denser() {
    let loose = run("uniaxial_x.json");
    let dense = run("uniaxial_x_precompacted_z.json");
    assert!(dense.initial_void_ratio < loose.initial_void_ratio - 0.2);
    // Both end on the same loading line at 80 kPa, so they meet.
    assert!((dense.final_void_ratio - loose.final_void_ratio).abs() < 0.02);
}

#[test]
fn stress_steps_settle_at_every_level() {
    let r = run("stress_steps_with_holds.json");
    assert!(
        r.steps[1].reason.contains("all 4 stress levels done"),
        "{:?}",
        r.steps[1]
    );
    assert!(
        r.peak_stress_pa[0] < 40_000.0 * 1.05,
        "overshoot: {:?}",
        r.peak_stress_pa
    );
}

#[test]
fn shear_cycles_run_three_passes() {
    let r = run("volume_preserving_shear.json");
    let cycles = r.steps.iter().filter(|s| s.label == "shear cycle").count();
    assert_eq!(cycles, 3);
}
