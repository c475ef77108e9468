//! Property test: random valid protocols, executed on the kinematic simulator through the
//! supervisor, never drive the rig outside its limits — whatever the executor asks for, only
//! commands the limit checker proved safe reach the (simulated) hardware — and always end.

mod common;

use biax_dry_run::{drive, simulated_rig};
use biax_protocols::executor::{Executor, ExecutorConfig};
use biax_protocols::plan::{RigContext, parse_and_validate};
use biax_rig::limits::{GEOMETRY_TOLERANCE_M, Limits};
use proptest::prelude::*;

fn step() -> impl Strategy<Value = String> {
    let plate = prop::sample::select(vec!["x_minus", "x_plus", "y_minus", "y_plus"]);
    let axis = prop::sample::select(vec!["x", "y"]);
    prop_oneof![
        (0.0002f64..0.002, 1.0f64..20.0).prop_map(|(v, f)| format!(
            r#"{{ "approach": {{ "plates": ["x_minus", "x_plus"], "speed_m_per_s": {v}, "contact_force_n": {f} }} }}"#
        )),
        (plate.clone(), -0.07f64..0.07, 0.0002f64..0.002).prop_map(|(p, x, v)| format!(
            r#"{{ "move": {{ "positions_m": {{ "{p}": {x} }}, "speed_m_per_s": {v} }} }}"#
        )),
        (axis.clone(), 0.0002f64..0.004, 1.0f64..40.0, 1000.0f64..200000.0).prop_map(|(a, v, t, s)| format!(
            r#"{{ "compact": {{ "axis": "{a}", "drive": {{ "mode": "velocity", "speed_m_per_s": {v} }} }}, "until": {{ "time_s": {t}, "stress_pa": {s} }} }}"#
        )),
        (axis.clone(), 0.001f64..0.03, 1.0f64..30.0).prop_map(|(a, r, t)| format!(
            r#"{{ "compact": {{ "axis": "{a}", "drive": {{ "mode": "strain_rate", "rate_per_s": {r} }}, "sides": {{ "kind": "one_sided", "plate": "{a}_plus" }} }}, "until": {{ "time_s": {t} }} }}"#
        )),
        (1000.0f64..100000.0).prop_map(|s| format!(
            r#"{{ "compact": {{ "axis": "x", "drive": {{ "mode": "stress_steps", "levels_pa": [{s}], "settle": {{ "within_s": 0.5, "max_wait_s": 20.0 }} }} }} }}"#
        )),
        (0.5f64..10.0, 0.0f64..50000.0).prop_map(|(d, s)| format!(
            r#"{{ "hold": {{ "duration_s": {d}, "x": {{ "kind": "stress", "stress_pa": {s} }} }} }}"#
        )),
        (axis, 500.0f64..20000.0).prop_map(|(a, r)| format!(
            r#"{{ "unload": {{ "axis": "{a}", "rate_pa_per_s": {r}, "to_stress_pa": 0.0 }}, "until": {{ "time_s": 20.0 }} }}"#
        )),
        (-0.1f64..0.1, 2.0f64..20.0).prop_map(|(e, t)| format!(
            r#"{{ "path": {{ "points": [ {{ "time_s": 0.0, "x": {{ "strain": 0.0 }}, "y": {{ "strain": 0.0 }} }},
               {{ "time_s": {t}, "x": {{ "strain": {e} }}, "y": {{ "strain": {neg} }} }} ] }} }}"#,
            neg = -e
        )),
    ]
}

fn legal(limits: &Limits, p: &[f64; 4]) -> Result<(), String> {
    let tol = GEOMETRY_TOLERANCE_M;
    for (i, l) in limits.plates.iter().enumerate() {
        if p[i] < l.travel_min_m - tol || p[i] > l.travel_max_m + tol {
            return Err(format!("plate {i} at {} outside travel", p[i]));
        }
    }
    for (name, l) in [("Lx", p[1] - p[0]), ("Ly", p[3] - p[2])] {
        if l < limits.min_opposite_distance_m - tol || l > limits.max_opposite_distance_m + tol {
            return Err(format!("{name} = {l}"));
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, .. ProptestConfig::default() })]

    #[test]
    fn random_valid_protocols_never_leave_the_limits(steps in prop::collection::vec(step(), 1..6)) {
        let json = common::with_steps(&format!("[{}]", steps.join(",")));
        let rig = common::rig();
        let ctx = RigContext::from_rig(&rig);
        let plan = match parse_and_validate(&json, &ctx) {
            Ok(p) => p,
            Err(_) => return Ok(()), // invalid protocols never start
        };
        let limits = Limits::from_rig(&rig);
        let (mut sim, handle, clock) = simulated_rig(&rig, &plan).unwrap();
        let mut exec = Executor::new(plan, ctx, ExecutorConfig::default());
        let mut violation = None;
        let report = drive(&mut sim, &mut exec, 0.01, 300.0, |dt| clock.advance(dt), |_, _| {
            if violation.is_none()
                && let Err(e) = legal(&limits, &handle.true_positions_m()) {
                    violation = Some(e);
                }
        }).unwrap();
        prop_assert!(violation.is_none(), "{violation:?}\n{json}");
        prop_assert!(report.final_state.is_final(), "{:?}", report.final_state);
        // Settle: whatever state it ended in, the rig stays legal and comes to rest.
        for _ in 0..200 {
            clock.advance(0.01);
            prop_assert!(legal(&limits, &handle.true_positions_m()).is_ok());
        }
    }
}
