//! A fresh specimen between runs: a `new_specimen` first step takes the plates home, tares and
//! asks for the fill; a stress `until` already beyond its target in the step's direction is
//! met at once; a protocol's start requirements name what is off.

mod common;

use biax_dry_run::{drive, simulated_rig};
use biax_protocols::executor::{ExecEvent, ExecState, Executor, ExecutorConfig, RigRequest};
use biax_protocols::plan::{RigContext, parse_and_validate};
use biax_protocols::start::{BoxContents, unmet};
use biax_rig::PlateId;

const APPROACH: &str = r#"{ "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.002, "contact_force_n": 2.0 } }"#;

/// Step-finished reasons of a run on a simulator that stays alive (the next run starts where
/// this one left the plates), and every rig request the executor made.
fn run_on(
    sim: &mut biax_rig::supervisor::SupervisedRig<biax_sim::KinematicRig>,
    clock: &biax_rig::Clock,
    json: &str,
) -> (ExecState, Vec<String>, Vec<RigRequest>) {
    let rig = common::rig();
    let ctx = RigContext::from_rig(&rig);
    let mut exec = Executor::new(common::plan(json), ctx, ExecutorConfig::default());
    let mut reasons = Vec::new();
    let mut requests = Vec::new();
    let report = drive(
        sim,
        &mut exec,
        0.01,
        900.0,
        |dt| clock.advance(dt),
        |_, out| {
            requests.extend(out.rig_requests.iter().copied());
            for ev in &out.events {
                if let ExecEvent::StepFinished { reason, .. } = ev {
                    reasons.push(reason.clone());
                }
            }
        },
    )
    .unwrap();
    (report.final_state, reasons, requests)
}

#[test]
fn a_stress_until_already_beyond_its_target_is_met_at_once() {
    let rig = common::rig();
    let json = common::with_steps(&format!(
        r#"[ {APPROACH},
        {{ "compact": {{ "axis": "x", "drive": {{ "mode": "velocity", "speed_m_per_s": 0.002 }} }}, "until": {{ "stress_pa": 40000.0 }} }},
        {{ "label": "again to a lower target", "compact": {{ "axis": "x", "drive": {{ "mode": "velocity", "speed_m_per_s": 0.002 }} }}, "until": {{ "stress_pa": 20000.0 }} }} ]"#
    ));
    let plan = common::plan(&json);
    let (mut sim, _h, clock) = simulated_rig(&rig, &plan).unwrap();
    let (state, reasons, _) = run_on(&mut sim, &clock, &json);
    assert_eq!(state, ExecState::Done, "{reasons:?}");
    assert!(
        reasons[2].contains("reached 20000 Pa") && reasons[2].contains("already"),
        "the second compaction must stop at once, saying it started beyond: {reasons:?}"
    );
}

#[test]
fn a_new_specimen_step_takes_the_plates_home_tares_and_asks_for_the_fill() {
    let rig = common::rig();
    let ctx = RigContext::from_rig(&rig);
    let compact = common::with_steps(&format!(
        r#"[ {APPROACH},
        {{ "compact": {{ "axis": "x", "drive": {{ "mode": "velocity", "speed_m_per_s": 0.002 }} }}, "until": {{ "stress_pa": 30000.0 }} }} ]"#
    ));
    let plan = common::plan(&compact);
    let (mut sim, handle, clock) = simulated_rig(&rig, &plan).unwrap();
    assert_eq!(run_on(&mut sim, &clock, &compact).0, ExecState::Done);
    let closed = handle.true_positions_m();
    assert!(
        (closed[PlateId::XMinus.index()] - ctx.home_positions_m[0]).abs() > 1e-3,
        "the first run closed the box"
    );
    // The box is off its filling size now: a protocol that needs it is told why.
    let mut needs = common::plan(&compact);
    needs.protocol.start.box_at_filling_size = true;
    needs.protocol.start.fresh_specimen = true;
    let sample = biax_dry_run::ready(biax_rig::Rig::sample(&mut sim)).unwrap();
    let problems = unmet(&needs, &ctx, Some(&sample), BoxContents::Used(1));
    assert_eq!(problems.len(), 2, "{problems:?}");
    assert!(problems[0].contains("not at its filling size") && problems[0].contains("x_minus"));
    assert!(problems[1].contains("compacted by 1 run"));

    let fresh = common::with_steps(&format!(
        r#"[ {{ "new_specimen": {{}} }}, {APPROACH},
        {{ "compact": {{ "axis": "x", "drive": {{ "mode": "velocity", "speed_m_per_s": 0.002 }} }}, "until": {{ "stress_pa": 30000.0 }} }} ]"#
    ));
    let (state, reasons, requests) = run_on(&mut sim, &clock, &fresh);
    assert_eq!(state, ExecState::Done, "{reasons:?}");
    assert_eq!(
        requests,
        vec![
            RigRequest::EmptyBox,
            RigRequest::TareLoadCells,
            RigRequest::FillSpecimen
        ]
    );
    assert!(reasons[0].contains("fresh specimen"), "{reasons:?}");
    // Its approach started from home: the compaction reached the target from the filled box.
    assert!(
        reasons[2].contains("reached 30000 Pa") && !reasons[2].contains("already"),
        "{reasons:?}"
    );
    // A run that starts with a new specimen makes its own start: nothing is unmet.
    let mut own = common::plan(&fresh);
    own.protocol.start.box_at_filling_size = true;
    assert!(unmet(&own, &ctx, Some(&sample), BoxContents::Used(3)).is_empty());
}

#[test]
fn a_new_specimen_step_is_only_allowed_first() {
    let json = common::with_steps(&format!(r#"[ {APPROACH}, {{ "new_specimen": {{}} }} ]"#));
    let e = parse_and_validate(&json, &RigContext::from_rig(&common::rig())).unwrap_err();
    assert!(
        e.0.iter()
            .any(|e| e.path == "steps[1].new_specimen" && e.message.contains("first step")),
        "{e}"
    );
    let json = common::with_steps(r#"[ { "new_specimen": { "speed_m_per_s": 5.0 } } ]"#);
    let e = parse_and_validate(&json, &RigContext::from_rig(&common::rig())).unwrap_err();
    assert!(
        e.to_string()
            .contains("steps[0].new_specimen.speed_m_per_s"),
        "{e}"
    );
}
