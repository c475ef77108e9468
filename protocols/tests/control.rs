//! Closed-loop stress control on the kinematic simulator: a stress step settles within 2 % and
//! does not overshoot by more than 5 %, at low and high stress (one set of gains).

mod common;

use biax_dry_run::{drive, simulated_rig};
use biax_protocols::executor::{ExecState, Executor, ExecutorConfig};
use biax_protocols::plan::RigContext;
use biax_sim::SimFaults;

/// Run a protocol, returning (time, σx) of every tick of the step with this index.
fn stress_trace(json: &str, step_index: usize) -> (Vec<(f64, f64)>, ExecState) {
    let (trace, state) = trace(json, step_index);
    (trace.iter().map(|p| (p.0, p.1)).collect(), state)
}

/// Run a protocol, returning (time, σx, Lx) of every tick of the step with this index.
fn trace(json: &str, step_index: usize) -> (Vec<(f64, f64, f64)>, ExecState) {
    trace_with(json, step_index, SimFaults::default())
}

/// [`trace`] on a simulator showing `faults`.
fn trace_with(
    json: &str,
    step_index: usize,
    faults: SimFaults,
) -> (Vec<(f64, f64, f64)>, ExecState) {
    let rig = common::rig();
    let plan = common::plan(json);
    let ctx = RigContext::from_rig(&rig);
    let (mut sim, handle, clock) = simulated_rig(&rig, &plan).unwrap();
    handle.set_faults(faults);
    let mut exec = Executor::new(plan, ctx, ExecutorConfig::default());
    let mut trace = Vec::new();
    let mut current = None;
    let report = drive(
        &mut sim,
        &mut exec,
        0.01,
        1200.0,
        |dt| clock.advance(dt),
        |s, out| {
            for ev in &out.events {
                if let biax_protocols::executor::ExecEvent::StepStarted { index, .. } = ev {
                    current = Some(*index);
                }
            }
            if current == Some(step_index) {
                trace.push((s.time_s, s.derived.stress_x_pa, s.derived.lx_m));
            }
        },
    )
    .unwrap();
    (trace, report.final_state)
}

fn step_to(level_pa: f64) {
    let json = common::with_steps(&format!(
        r#"[
        {{ "approach": {{ "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.0005, "contact_force_n": 2.0 }} }},
        {{ "compact": {{ "axis": "x", "drive": {{ "mode": "stress_steps", "levels_pa": [{level_pa}],
           "settle": {{ "tolerance_pct": 2.0, "within_s": 2.0, "hold_s": 20.0 }} }} }} }}
        ]"#
    ));
    let (trace, state) = stress_trace(&json, 1);
    assert_eq!(state, ExecState::Done);
    let peak = trace.iter().map(|p| p.1).fold(f64::MIN, f64::max);
    let overshoot = peak / level_pa - 1.0;
    let (t_end, s_end) = *trace.last().unwrap();
    let t0 = trace[0].0;
    // Time to enter the 2 % band for good.
    let settle = trace
        .iter()
        .rposition(|p| (p.1 / level_pa - 1.0).abs() > 0.02)
        .map_or(t0, |i| trace[(i + 1).min(trace.len() - 1)].0);
    println!(
        "level {level_pa} Pa: overshoot {:.2} %, settled after {:.1} s, final error {:.3} %",
        overshoot * 100.0,
        settle - t0,
        (s_end / level_pa - 1.0) * 100.0
    );
    assert!(
        overshoot < 0.05,
        "overshoot {:.2} % at {level_pa} Pa",
        overshoot * 100.0
    );
    assert!(
        (s_end / level_pa - 1.0).abs() < 0.02,
        "final σx {s_end} for {level_pa}"
    );
    // Settled and stayed settled for the hold: the last 20 s are inside the band.
    assert!(
        t_end - settle >= 20.0,
        "settled at {settle}, ended at {t_end}"
    );
}

#[test]
fn a_stress_step_to_5_kpa_settles_without_overshoot() {
    step_to(5_000.0);
}

#[test]
fn a_stress_step_to_50_kpa_settles_without_overshoot() {
    step_to(50_000.0);
}

/// An unload never closes the box: where the powder's stress falls faster than the ramp (a
/// plastic specimen barely springs back), the plates wait for the ramp instead of pushing in
/// to raise the stress again, which recompacted the specimen (the twin closed its box by 6 mm
/// and bursts of 400 kPa overloaded a load cell during `unload x`).
#[test]
fn an_unload_never_closes_the_box() {
    for rate_pa_per_s in [2_000.0, 20_000.0] {
        let json = common::with_steps(&format!(
            r#"[
            {{ "approach": {{ "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.0005, "contact_force_n": 2.0 }} }},
            {{ "compact": {{ "axis": "x", "drive": {{ "mode": "velocity", "speed_m_per_s": 0.0004 }} }},
               "until": {{ "stress_pa": 50000.0 }} }},
            {{ "unload": {{ "axis": "x", "rate_pa_per_s": {rate_pa_per_s}, "to_stress_pa": 0.0 }} }}
            ]"#
        ));
        let (trace, state) = trace(&json, 2);
        assert_eq!(state, ExecState::Done, "at {rate_pa_per_s} Pa/s");
        // The plates come to rest from the compaction's 0.4 mm/s first (a few µm at their
        // acceleration limit); from the first tick the box stops closing, it must never close.
        let at_rest = trace
            .windows(2)
            .position(|w| w[1].2 >= w[0].2)
            .expect("the plates stop");
        let (t0, t_rest) = (trace[0].0, trace[at_rest].0);
        assert!(
            t_rest - t0 < 0.5,
            "still closing {:.2} s into the unload",
            t_rest - t0
        );
        let (mut widest, mut closed_m) = (f64::MIN, 0.0f64);
        for &(_, _, lx) in &trace[at_rest..] {
            widest = widest.max(lx);
            closed_m = closed_m.max(widest - lx);
        }
        let peak = trace.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        println!(
            "unload at {rate_pa_per_s} Pa/s: closed by {:.3} µm at most, peak σx {peak:.0} Pa",
            closed_m * 1e6
        );
        // The plates' resolution, not a motion.
        assert!(
            closed_m < 1e-6,
            "closed by {closed_m} m at {rate_pa_per_s} Pa/s"
        );
        assert!(peak <= trace[0].1 * 1.02 + 50.0, "σx rose to {peak} Pa");
    }
}

/// An unload to zero ends when the cell reads at or below zero, however far below: a cell
/// whose zero has drifted (no tare in the protocol) reads a little negative once the powder is
/// unloaded, and an unload never closes the box to bring it back up. It used to wait for the
/// two-sided band around zero for ever (found on the 3D twin: σx settled at −90 Pa).
#[test]
fn an_unload_to_zero_ends_on_a_cell_that_reads_below_zero() {
    let json = common::with_steps(
        r#"[
        { "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.0005, "contact_force_n": 2.0 } },
        { "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.0004 } },
          "until": { "stress_pa": 20000.0 } },
        { "unload": { "axis": "x", "rate_pa_per_s": 5000.0, "to_stress_pa": 0.0 } }
        ]"#,
    );
    // LC2 (x+) reads 5 N low: about −1 kPa on its plate once the powder carries nothing.
    let faults = SimFaults {
        force_spike_n: [0.0, -5.0, 0.0],
        ..SimFaults::default()
    };
    let (trace, state) = trace_with(&json, 2, faults);
    let last = trace.last().unwrap();
    assert_eq!(state, ExecState::Done, "unload ended at σx {} Pa", last.1);
    assert!(
        last.1 < -50.0,
        "the cell should read below the band: {} Pa",
        last.1
    );
}
