//! The kinematic simulator on the stepped clock: plates reach their targets, the analytic
//! powder loads the cells through the real calibration path, tare works, runs are repeatable.

// The rig model's test helpers (a quiet rig, an edited description).
#[path = "../../rig/tests/common.rs"]
mod common;

use biax_rig::{
    AxisCommand, AxisState, Clock, LoadCellId, PlateCommand, PlateId, Rig, Sample, ValidRig,
};
use biax_sim::kinematic_rig;

fn block<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap()
        .block_on(f)
}

fn run_for(rig: &mut impl Rig, clock: &Clock, seconds: f64) -> Vec<Sample> {
    let n = (seconds * 100.0).round() as usize;
    (0..n)
        .map(|_| {
            clock.advance(0.01);
            block(rig.sample()).unwrap()
        })
        .collect()
}

fn move_to(plate: PlateId, position_m: f64) -> PlateCommand {
    PlateCommand {
        plate,
        command: AxisCommand::MoveTo {
            position_m,
            velocity_m_per_s: 0.002,
            acceleration_m_per_s2: 0.01,
        },
    }
}

#[test]
fn plates_reach_their_targets_within_tolerance_on_the_stepped_clock() {
    let clock = Clock::stepped();
    let (mut rig, _) = kinematic_rig(ValidRig::braunschweig(), clock.clone()).unwrap();
    let targets = [-0.06, 0.055, -0.0612, 0.0588];
    let cmds: Vec<_> = PlateId::ALL
        .iter()
        .map(|&p| move_to(p, targets[p.index()]))
        .collect();
    block(rig.apply(&cmds)).unwrap();
    let samples = run_for(&mut rig, &clock, 1.0);
    assert!(
        samples
            .last()
            .unwrap()
            .axes
            .iter()
            .any(|a| a.state == AxisState::Moving)
    );
    let samples = run_for(&mut rig, &clock, 10.0);
    let last = samples.last().unwrap();
    for p in PlateId::ALL {
        let a = last.axis(p);
        // Readback noise is 0.1 µm (seeded): 1 µm is a generous tolerance.
        assert!(
            (a.position_m - targets[p.index()]).abs() < 1e-6,
            "{p}: {}",
            a.position_m
        );
        assert_eq!(a.state, AxisState::Idle);
        assert!((last.setpoints[p.index()].target_position_m - targets[p.index()]).abs() < 1e-12);
    }
    // Sequence numbers are consecutive and time is monotonic.
    for w in samples.windows(2) {
        assert_eq!(w[1].sequence, w[0].sequence + 1);
        assert!(w[1].time_s > w[0].time_s);
    }
}

#[test]
fn compaction_in_x_loads_the_x_cell_and_void_ratio_falls() {
    let clock = Clock::stepped();
    let (mut rig, handle) = kinematic_rig(ValidRig::braunschweig(), clock.clone()).unwrap();
    block(rig.tare(&LoadCellId::ALL)).unwrap();
    let start = block(rig.sample()).unwrap();
    assert!(
        start.derived.stress_x_pa.abs() < 50.0,
        "loose at the start: {}",
        start.derived.stress_x_pa
    );
    // Compact in x with x+ from 65 to 30 mm (Lx 130 → 95 mm).
    block(rig.apply(&[move_to(PlateId::XPlus, 0.030)])).unwrap();
    let samples = run_for(&mut rig, &clock, 20.0);
    let last = samples.last().unwrap();
    let d = &last.derived;
    assert!((d.lx_m - 0.095).abs() < 1e-6);
    assert!(d.stress_x_pa > 10_000.0, "σx = {}", d.stress_x_pa);
    // Uniaxial: σy = σz = K0·σx (K0 = 0.5), up to noise.
    assert!((d.stress_y_pa / d.stress_x_pa - 0.5).abs() < 0.01);
    assert!((d.stress_z_pa / d.stress_x_pa - 0.5).abs() < 0.01);
    // The void ratio from geometry: V_s = 1.35 kg / 7800 kg/m³.
    let vs = 1.35 / 7800.0;
    let e = 0.095 * 0.130 * 0.0365 / vs - 1.0;
    assert!((d.void_ratio.unwrap() - e).abs() < 1e-4);
    // On the loading line the stress follows E = 2.2 − 0.35·log10(σ/1 kPa).
    let sigma = 1000.0 * 10f64.powf((2.2 - e) / 0.35);
    assert!(
        (d.stress_x_pa / sigma - 1.0).abs() < 0.01,
        "{} vs {sigma}",
        d.stress_x_pa
    );
    assert!((handle.preconsolidation_pa().unwrap() / sigma - 1.0).abs() < 1e-3);
    // Void ratio falls monotonically while stress rises (beyond noise).
    let loaded: Vec<_> = samples
        .iter()
        .filter(|s| s.derived.stress_x_pa > 1000.0)
        .collect();
    for w in loaded.windows(2) {
        // Readback noise of 0.1 µm moves E by ~5e-6 (σ); one 10 ms step of motion by 5e-4.
        let (a, b) = (
            w[0].derived.void_ratio.unwrap(),
            w[1].derived.void_ratio.unwrap(),
        );
        assert!(
            b <= a + 1e-4,
            "E rose from {a} to {b} at σx = {}",
            w[1].derived.stress_x_pa
        );
    }
    // The x load cell's centre of pressure is the box centre in y (at y = 0 here).
    let cop = last
        .load_cell(LoadCellId::Lc2)
        .wrench
        .centre_of_pressure_m(1.0)
        .unwrap();
    assert!(cop[0].abs() < 1e-3 && cop[1].abs() < 1e-3, "{cop:?}");
}

#[test]
fn tare_removes_the_amplifier_drift() {
    let mut valid = ValidRig::braunschweig();
    valid.description.sim.raw_noise = 1e-5;
    let clock = Clock::stepped();
    let (mut rig, _) = kinematic_rig(valid, clock.clone()).unwrap();
    let before = block(rig.sample()).unwrap();
    // Unloaded, but the simulated amplifiers drift by ~50× their noise: LC2 reads a few N.
    let f_before = before.load_cell(LoadCellId::Lc2).wrench.normal_force_n;
    assert!(f_before.abs() > 0.05, "{f_before}");
    let records = block(rig.tare(&LoadCellId::ALL)).unwrap();
    assert_eq!(records.len(), 3);
    let after = block(rig.sample()).unwrap();
    let f_after = after.load_cell(LoadCellId::Lc2).wrench.normal_force_n;
    assert!(
        f_after.abs() < f_before.abs() / 5.0,
        "{f_after} vs {f_before}"
    );
    assert_eq!(after.load_cell(LoadCellId::Lc2).tare_count, 1);
    assert_eq!(
        after.load_cell(LoadCellId::Lc2).calibration_id,
        "LC2-crosstalk-assumed"
    );
}

#[test]
fn the_same_seed_gives_the_same_samples() {
    let go = || {
        let clock = Clock::stepped();
        let (mut rig, _) = kinematic_rig(ValidRig::braunschweig(), clock.clone()).unwrap();
        block(rig.apply(&[move_to(PlateId::XPlus, 0.04)])).unwrap();
        run_for(&mut rig, &clock, 3.0)
    };
    assert_eq!(go(), go());
}

#[test]
fn a_precompacted_specimen_is_denser_at_low_stress_and_merges_at_high() {
    // Drive both specimens along the same strain path; compare E at equal σx.
    let curve = |preconsolidation_pa: f64| {
        let mut valid = ValidRig::braunschweig();
        valid.description.sim.powder.preconsolidation_pa = preconsolidation_pa;
        // The denser specimen holds more powder in the same box.
        valid.description.sim.powder.mass_kg = if preconsolidation_pa > 1000.0 {
            1.55
        } else {
            1.35
        };
        let clock = Clock::stepped();
        let (mut rig, _) = kinematic_rig(valid, clock.clone()).unwrap();
        block(rig.apply(&[move_to(PlateId::XPlus, 0.015)])).unwrap();
        run_for(&mut rig, &clock, 26.0)
            .into_iter()
            .filter(|s| s.derived.stress_x_pa > 200.0 && s.derived.stress_x_pa < 90_000.0)
            .map(|s| (s.derived.stress_x_pa, s.derived.void_ratio.unwrap()))
            .collect::<Vec<_>>()
    };
    let loose = curve(300.0);
    let dense = curve(8000.0);
    let at = |c: &[(f64, f64)], sigma: f64| {
        c.iter()
            .min_by(|a, b| {
                (a.0 / sigma)
                    .ln()
                    .abs()
                    .total_cmp(&(b.0 / sigma).ln().abs())
            })
            .map(|p| p.1)
            .unwrap()
    };
    assert!(at(&dense, 2000.0) < at(&loose, 2000.0) - 0.1);
    assert!((at(&dense, 50_000.0) - at(&loose, 50_000.0)).abs() < 0.02);
}
