//! Fault injection on the simulator: a plate that stops moving, a load cell that freezes and a
//! force spike each end the run as faulted with the right reason, and nothing moves afterwards.

mod common;

use biax_dry_run::{DryRunReport, drive, simulated_rig};
use biax_protocols::executor::{ExecEvent, ExecState, Executor, ExecutorConfig};
use biax_protocols::plan::RigContext;
use biax_sim::SimFaults;

/// Run the uniaxial example, injecting `faults` 5 s into the compaction step. Returns the
/// report and whether any plate moved after the run ended.
fn run_with_fault(faults: impl Fn(&mut SimFaults)) -> (DryRunReport, bool) {
    let rig = common::rig();
    let plan = common::plan(&common::example("uniaxial_x.json"));
    let ctx = RigContext::from_rig(&rig);
    let (mut sim, handle, clock) = simulated_rig(&rig, &plan).unwrap();
    let mut exec = Executor::new(plan, ctx, ExecutorConfig::default());
    let mut compaction_started = None;
    let mut injected = false;
    let h = handle.clone();
    let report = drive(
        &mut sim,
        &mut exec,
        0.01,
        600.0,
        |dt| clock.advance(dt),
        |s, out| {
            for ev in &out.events {
                if let ExecEvent::StepStarted {
                    index: 1, time_s, ..
                } = ev
                {
                    compaction_started = Some(*time_s);
                }
            }
            if let Some(t0) = compaction_started
                && !injected
                && s.time_s - t0 >= 5.0
            {
                h.update_faults(&faults);
                injected = true;
            }
        },
    )
    .unwrap();
    assert!(
        injected,
        "the run ended before the fault was injected: {report:?}"
    );
    // Let any stop ramp finish, then watch for motion.
    clock.advance(1.0);
    let before = handle.true_positions_m();
    clock.advance(10.0);
    let after = handle.true_positions_m();
    (report, before != after)
}

#[test]
fn a_plate_that_stops_moving_faults_the_run_naming_it() {
    let (r, moved) = run_with_fault(|f| f.stalled[1] = true);
    assert_eq!(r.final_state, ExecState::Faulted);
    let fault = r.fault.unwrap();
    assert!(fault.contains("plate x_plus did not move"), "{fault}");
    assert!(!moved);
}

#[test]
fn a_frozen_load_cell_faults_the_run() {
    let (r, moved) = run_with_fault(|f| f.frozen[1] = true);
    assert_eq!(r.final_state, ExecState::Faulted);
    let fault = r.fault.unwrap();
    assert!(fault.contains("load cell lc2 frozen"), "{fault}");
    assert!(!moved);
}

#[test]
fn a_force_spike_stops_the_rig_and_faults_the_run() {
    let (r, moved) = run_with_fault(|f| f.force_spike_n[1] = 5000.0);
    assert_eq!(r.final_state, ExecState::Faulted);
    let fault = r.fault.unwrap();
    assert!(
        fault.contains("load cell lc2: normal force")
            && fault.contains("exceeds its range ±2000 N"),
        "{fault}"
    );
    assert!(!moved);
    assert!(
        r.limit_hits
            .iter()
            .any(|(_, why)| why.contains("all plates stopped")),
        "{:?}",
        r.limit_hits
    );
}

#[test]
fn a_drive_fault_refuses_commands_and_faults_the_run() {
    let (r, moved) = run_with_fault(|f| f.drive_fault[0] = Some(0x2310));
    assert_eq!(r.final_state, ExecState::Faulted);
    let fault = r.fault.unwrap();
    assert!(
        fault.contains("x_minus") && fault.contains("fault"),
        "{fault}"
    );
    assert!(!moved);
}
