//! Every geometric and motion limit, and the four-plate box interlock, on the kinematic
//! simulator: one example test per rule, and a property test that no command sequence the
//! checker accepts ever drives the simulated rig into a violating state.

// The rig model's test helpers (a quiet rig, an edited description).
#[path = "../../rig/tests/common.rs"]
mod common;

use biax_rig::limits::{GEOMETRY_TOLERANCE_M, Limits};
use biax_rig::{AxisCommand, Clock, ErrorKind, PlateCommand, PlateId, Rig};
use biax_sim::{KinematicRig, SimHandle, kinematic_rig};
use proptest::prelude::*;

fn rig() -> (KinematicRig, SimHandle, Clock, Limits) {
    let valid = common::quiet_rig();
    let limits = Limits::from_rig(&valid);
    let clock = Clock::stepped();
    let (rig, handle) = kinematic_rig(valid, clock.clone()).unwrap();
    (rig, handle, clock, limits)
}

fn move_to(plate: PlateId, position_m: f64, v: f64) -> PlateCommand {
    PlateCommand {
        plate,
        command: AxisCommand::MoveTo {
            position_m,
            velocity_m_per_s: v,
            acceleration_m_per_s2: 0.01,
        },
    }
}

fn run(rig: &mut KinematicRig, clock: &Clock, seconds: f64) {
    let steps = (seconds / 0.01).ceil() as usize;
    for _ in 0..steps {
        clock.advance(0.01);
        futures_lite_block(rig.sample()).unwrap();
    }
}

/// The sim's futures complete at once (no I/O); poll them without a runtime.
fn futures_lite_block<F: std::future::Future>(f: F) -> F::Output {
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();
    rt.block_on(f)
}

fn apply(rig: &mut KinematicRig, cmds: &[PlateCommand]) -> Result<(), biax_rig::Error> {
    futures_lite_block(rig.apply(cmds))
}

#[test]
fn plate_travel_is_enforced() {
    let (mut rig, _, _, _) = rig();
    // x+ home is 65 mm, travel [5, 65] mm: 66 mm is outside.
    let err = apply(&mut rig, &[move_to(PlateId::XPlus, 0.066, 0.001)]).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::LimitViolated);
    assert!(err.message().contains("plate x_plus"), "{err}");
    assert!(err.message().contains("travel"), "{err}");
}

#[test]
fn minimum_distance_is_enforced() {
    let (mut rig, _, clock, _) = rig();
    // Lx from 130 mm: x+ to 10 mm with x− at −65 → 75 mm: fine; then x− to −5 → 15 mm: not.
    apply(&mut rig, &[move_to(PlateId::XPlus, 0.010, 0.002)]).unwrap();
    run(&mut rig, &clock, 40.0);
    let err = apply(&mut rig, &[move_to(PlateId::XMinus, -0.005, 0.002)]).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::LimitViolated);
    assert!(
        err.message().contains("below the minimum distance 70.0 mm"),
        "{err}"
    );
    // Exactly 70 mm is allowed.
    apply(&mut rig, &[move_to(PlateId::XMinus, -0.060, 0.002)]).unwrap();
}

#[test]
fn maximum_distance_and_box_closure_are_enforced_during_a_two_plate_move() {
    // A rig whose x− plate may travel further out than the box may open: only the distance
    // rule keeps the box closed.
    let text = common::edited(
        "travel_min_m = { value = -0.065, provenance = \"assumed\", note = \"home at the 130 mm box\" }",
        "travel_min_m = { value = -0.075, provenance = \"assumed\" }",
    );
    let mut valid = biax_rig::ValidRig::from_toml(&text, "wide").unwrap();
    valid.description.sim.position_noise_m = 0.0;
    let clock = Clock::stepped();
    let (mut rig, _) = kinematic_rig(valid, clock.clone()).unwrap();
    // A 126 mm box, centred.
    apply(
        &mut rig,
        &[
            move_to(PlateId::XMinus, -0.063, 0.002),
            move_to(PlateId::XPlus, 0.063, 0.002),
        ],
    )
    .unwrap();
    run(&mut rig, &clock, 10.0);
    // Translate it by −8 mm with x− fast and x+ slow: both end points are 126 mm boxes, but in
    // between it would stretch past 130 mm and open. Rejected, and nothing moves.
    let err = apply(
        &mut rig,
        &[
            move_to(PlateId::XMinus, -0.071, 0.002),
            move_to(PlateId::XPlus, 0.055, 0.0002),
        ],
    )
    .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::LimitViolated);
    assert!(
        err.message().contains("above the maximum distance"),
        "{err}"
    );
    let s = futures_lite_block(rig.sample()).unwrap();
    assert!((s.axis(PlateId::XMinus).position_m + 0.063).abs() < 1e-9);
    // The same translation with the leading plate moving first is fine.
    apply(
        &mut rig,
        &[
            move_to(PlateId::XMinus, -0.071, 0.0002),
            move_to(PlateId::XPlus, 0.055, 0.002),
        ],
    )
    .unwrap();
    run(&mut rig, &clock, 50.0);
    let s = futures_lite_block(rig.sample()).unwrap();
    assert!((s.derived.lx_m - 0.126).abs() < 1e-9);
}

#[test]
fn a_plate_reversing_mid_move_is_checked_with_its_stopping_distance() {
    let (mut rig, _, clock, limits) = rig();
    // x+ towards 70 mm box at full speed; near the end, command it back out: fine. But a plate
    // approaching the 70 mm limit fast cannot be told to "go to exactly 70 mm" from a point
    // where its stopping distance would overshoot: the checker must see the overshoot.
    apply(&mut rig, &[move_to(PlateId::XPlus, 0.0055, 0.002)]).unwrap();
    run(&mut rig, &clock, 29.0); // moving at 2 mm/s, about 1.6 mm short of 5.5 mm
    let s = futures_lite_block(rig.sample()).unwrap();
    let x = s.axis(PlateId::XPlus).position_m;
    let v = s.axis(PlateId::XPlus).velocity_m_per_s;
    assert!(v < -0.0019, "still cruising: {v}");
    // A travel limit right at its position: the reversal overshoots by v²/2a = 0.2 mm.
    let mut tight = limits.clone();
    tight.plates[PlateId::XPlus.index()].travel_min_m = x - 0.0001;
    let states = s.axes.map(|a| (a.position_m, a.velocity_m_per_s));
    // What the plates are doing now: x+ cruising towards 5.5 mm, the others at rest.
    let current = std::array::from_fn(|i| {
        if i == PlateId::XPlus.index() {
            biax_rig::motion::plan_move(s.time_s, x, v, 0.0055, 0.002, 0.01)
        } else {
            biax_rig::motion::Trajectory::at_rest(s.time_s, states[i].0)
        }
    });
    let err = biax_rig::limits::accept(
        &tight,
        s.time_s,
        &current,
        &states,
        &[move_to(PlateId::XPlus, x + 0.001, 0.002)],
    )
    .unwrap_err();
    assert!(err.message().contains("travel"), "{err}");
    // With the real limits the reversal is accepted, and the plate ends where commanded.
    apply(&mut rig, &[move_to(PlateId::XPlus, x + 0.001, 0.002)]).unwrap();
    run(&mut rig, &clock, 5.0);
    let s = futures_lite_block(rig.sample()).unwrap();
    assert!((s.axis(PlateId::XPlus).position_m - (x + 0.001)).abs() < 1e-9);
}

#[test]
fn speed_and_acceleration_limits_are_enforced() {
    let (mut rig, _, _, _) = rig();
    let err = apply(&mut rig, &[move_to(PlateId::YPlus, 0.05, 0.003)]).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::LimitViolated);
    assert!(err.message().contains("speed 3.0000 mm/s exceeds"), "{err}");
    let err = apply(
        &mut rig,
        &[PlateCommand {
            plate: PlateId::YPlus,
            command: AxisCommand::MoveTo {
                position_m: 0.05,
                velocity_m_per_s: 0.001,
                acceleration_m_per_s2: 0.5,
            },
        }],
    )
    .unwrap_err();
    assert!(
        err.message().contains("acceleration 0.5 m/s² exceeds"),
        "{err}"
    );
    let err = apply(
        &mut rig,
        &[PlateCommand {
            plate: PlateId::YPlus,
            command: AxisCommand::Velocity {
                velocity_m_per_s: f64::NAN,
                duration_s: 1.0,
                acceleration_m_per_s2: 0.01,
            },
        }],
    )
    .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::InvalidCommand);
}

#[test]
fn stop_is_always_accepted_and_estop_blocks_motion_until_reset() {
    let (mut rig, _, clock, _) = rig();
    apply(&mut rig, &[move_to(PlateId::YMinus, -0.03, 0.002)]).unwrap();
    run(&mut rig, &clock, 1.0);
    futures_lite_block(rig.emergency_stop()).unwrap();
    run(&mut rig, &clock, 1.0);
    let s = futures_lite_block(rig.sample()).unwrap();
    assert_eq!(s.axis(PlateId::YMinus).velocity_m_per_s, 0.0);
    let err = apply(&mut rig, &[move_to(PlateId::YMinus, -0.04, 0.002)]).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::EmergencyStopped);
    apply(
        &mut rig,
        &[PlateCommand {
            plate: PlateId::YMinus,
            command: AxisCommand::Stop,
        }],
    )
    .unwrap();
    futures_lite_block(rig.reset()).unwrap();
    apply(&mut rig, &[move_to(PlateId::YMinus, -0.04, 0.002)]).unwrap();
}

/// A stop of one plate of a translation whose partner closes in on it stops the partner too
/// (found by the property test below): otherwise the box would shrink below 70 mm.
#[test]
fn stopping_one_plate_of_a_closing_translation_stops_its_partner() {
    let (mut rig, _, clock, limits) = rig();
    // Ly = 77.8 mm, then translate by +8 mm with y− fast and y+ slow: the distance first
    // closes to about 70.6 mm, then opens again. Stopping y+ early would leave 69.9 mm.
    apply(
        &mut rig,
        &[
            move_to(PlateId::YMinus, -0.0389, 0.002),
            move_to(PlateId::YPlus, 0.0389, 0.002),
        ],
    )
    .unwrap();
    run(&mut rig, &clock, 20.0);
    apply(
        &mut rig,
        &[
            move_to(PlateId::YMinus, -0.0309, 0.002),
            move_to(PlateId::YPlus, 0.0469, 0.0002),
        ],
    )
    .unwrap();
    run(&mut rig, &clock, 0.5);
    // Stop the slow, receding plate: the fast one must not run on into it.
    apply(
        &mut rig,
        &[PlateCommand {
            plate: PlateId::YPlus,
            command: AxisCommand::Stop,
        }],
    )
    .unwrap();
    for _ in 0..2000 {
        run(&mut rig, &clock, 0.01);
        let s = futures_lite_block(rig.sample()).unwrap();
        let p = s.axes.map(|a| a.position_m);
        assert_legal(&limits, &p, "after a partial stop");
    }
    let s = futures_lite_block(rig.sample()).unwrap();
    assert_eq!(
        s.axis(PlateId::YMinus).velocity_m_per_s,
        0.0,
        "y− was not stopped"
    );
}

fn assert_legal(limits: &Limits, positions: &[f64; 4], context: &str) {
    let tol = GEOMETRY_TOLERANCE_M;
    for p in PlateId::ALL {
        let l = limits.plate(p);
        let x = positions[p.index()];
        assert!(
            x >= l.travel_min_m - tol && x <= l.travel_max_m + tol,
            "{context}: plate {p} at {x} outside travel"
        );
    }
    let lx = positions[1] - positions[0];
    let ly = positions[3] - positions[2];
    for (name, l) in [("Lx", lx), ("Ly", ly)] {
        assert!(
            l >= limits.min_opposite_distance_m - tol,
            "{context}: {name} = {l} below minimum"
        );
        assert!(
            l <= limits
                .max_opposite_distance_m
                .min(limits.plate_face_length_m)
                + tol,
            "{context}: {name} = {l} above maximum (box open)"
        );
    }
}

#[derive(Debug, Clone)]
enum Op {
    /// (plate index, kind, position parameter, speed, duration, where to aim).
    Command(Vec<(usize, u8, f64, f64, f64, u8)>),
    Wait(f64),
    /// Shift both plates of an axis by the same amount at different speeds: the end points
    /// keep the distance, the motion in between does not.
    Translate {
        axis_y: bool,
        shift_m: f64,
        fast_first: bool,
    },
    /// Bring both plates of an axis to a distance (m), centred at an offset (m).
    Size {
        axis_y: bool,
        length_m: f64,
        centre_m: f64,
    },
    /// Send a moving plate back the way it came, at full speed.
    Reverse {
        plate: usize,
        back_m: f64,
    },
}

fn op() -> impl Strategy<Value = Op> {
    let one = (
        0usize..4,
        0u8..3,
        -0.08f64..0.08,
        0.0001f64..0.0025,
        0.01f64..3.0,
        0u8..3,
    );
    prop_oneof![
        prop::collection::vec(one, 1..4).prop_map(Op::Command),
        (0.01f64..2.0).prop_map(Op::Wait),
        (2.0f64..20.0).prop_map(Op::Wait),
        (any::<bool>(), -0.01f64..0.01, any::<bool>()).prop_map(|(axis_y, shift_m, fast_first)| {
            Op::Translate {
                axis_y,
                shift_m,
                fast_first,
            }
        }),
        (any::<bool>(), 0.069f64..0.131, -0.005f64..0.005).prop_map(
            |(axis_y, length_m, centre_m)| Op::Size {
                axis_y,
                length_m,
                centre_m
            }
        ),
        (0usize..4, 0.0f64..0.002).prop_map(|(plate, back_m)| Op::Reverse { plate, back_m }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, .. ProptestConfig::default() })]

    /// Random sequences of moves, velocity commands and stops to random plates at random times,
    /// including several plates at once and plates re-commanded mid-move: whatever the checker
    /// accepts, the true plate positions, sampled every 5 ms, never leave the limits.
    #[test]
    fn accepted_commands_never_violate_limits(ops in prop::collection::vec(op(), 1..40)) {
        let (mut rig, handle, clock, limits) = rig();
        let mut accepted = 0usize;
        for op in ops {
            match op {
                Op::Command(cmds) => {
                    let mut seen = [false; 4];
                    let cmds: Vec<PlateCommand> = cmds
                        .into_iter()
                        .filter(|(i, ..)| !std::mem::replace(&mut seen[*i], true))
                        .map(|(i, kind, u, v, d, aim)| {
                            let plate = PlateId::ALL[i];
                            // Aim anywhere, or within ±1.6 mm of one of the plate's travel
                            // ends, where mistakes in the checker would show.
                            let lim = limits.plate(plate);
                            let x = match aim {
                                0 => u,
                                1 => lim.travel_min_m + u * 0.02,
                                _ => lim.travel_max_m + u * 0.02,
                            };
                            let command = match kind {
                                0 => AxisCommand::MoveTo { position_m: x, velocity_m_per_s: v, acceleration_m_per_s2: 0.01 },
                                1 => AxisCommand::Velocity { velocity_m_per_s: v * u.signum(), duration_s: d, acceleration_m_per_s2: 0.01 },
                                _ => AxisCommand::Stop,
                            };
                            PlateCommand { plate, command }
                        })
                        .collect();
                    if apply(&mut rig, &cmds).is_ok() {
                        accepted += 1;
                    }
                }
                Op::Translate { axis_y, shift_m, fast_first } => {
                    let p = handle.true_positions_m();
                    let (a, b) = if axis_y { (PlateId::YMinus, PlateId::YPlus) } else { (PlateId::XMinus, PlateId::XPlus) };
                    let (va, vb) = if fast_first { (0.002, 0.0002) } else { (0.0002, 0.002) };
                    let cmds = [
                        move_to(a, p[a.index()] + shift_m, va),
                        move_to(b, p[b.index()] + shift_m, vb),
                    ];
                    if apply(&mut rig, &cmds).is_ok() {
                        accepted += 1;
                    }
                }
                Op::Size { axis_y, length_m, centre_m } => {
                    let (a, b) = if axis_y { (PlateId::YMinus, PlateId::YPlus) } else { (PlateId::XMinus, PlateId::XPlus) };
                    let cmds = [
                        move_to(a, centre_m - length_m / 2.0, 0.002),
                        move_to(b, centre_m + length_m / 2.0, 0.0015),
                    ];
                    if apply(&mut rig, &cmds).is_ok() {
                        accepted += 1;
                    }
                }
                Op::Reverse { plate, back_m } => {
                    let s = futures_lite_block(rig.sample()).unwrap();
                    let a = s.axes[plate];
                    if a.velocity_m_per_s != 0.0 {
                        let target = a.position_m - back_m * a.velocity_m_per_s.signum();
                        // A gentler deceleration than the move had: the plate overshoots.
                        let cmd = PlateCommand {
                            plate: PlateId::ALL[plate],
                            command: AxisCommand::MoveTo {
                                position_m: target,
                                velocity_m_per_s: 0.002,
                                acceleration_m_per_s2: 0.002,
                            },
                        };
                        if apply(&mut rig, &[cmd]).is_ok() {
                            accepted += 1;
                        }
                    }
                }
                Op::Wait(t) => {
                    let steps = (t / 0.005).ceil() as usize;
                    for k in 0..steps {
                        clock.advance(0.005);
                        let p = handle.true_positions_m();
                        assert_legal(&limits, &p, &format!("t = {:.3} s, step {k}", clock.now_s()));
                    }
                    futures_lite_block(rig.sample()).unwrap();
                }
            }
        }
        prop_assert!(accepted <= 40);
        // Let everything come to rest and check the final state too.
        for _ in 0..4000 {
            clock.advance(0.005);
            assert_legal(&limits, &handle.true_positions_m(), "settling");
        }
    }
}

#[test]
fn a_readback_box_outside_the_opposite_distance_limits_beyond_the_tolerance_is_impossible() {
    use biax_rig::limits::READBACK_TOLERANCE_M;
    let limits = Limits::from_rig(&common::quiet_rig());
    let home = common::quiet_rig().home_positions_m();
    limits.check_readback_box(&home).unwrap();
    // Within the tolerance beyond the maximum (130 mm): noise, overshoot; still plausible.
    let mut p = home;
    p[PlateId::XPlus.index()] += 0.5 * READBACK_TOLERANCE_M;
    limits.check_readback_box(&p).unwrap();
    // Uncommissioned drives read 0: a 0 mm box, named with its plates and the limits.
    let e = limits.check_readback_box(&[0.0; 4]).unwrap_err();
    let m = e.message();
    for part in [
        "Lx = x_plus − x_minus = 0.000 mm",
        "plates x_minus and x_plus",
        "[70.0, 130.0] mm",
        "1.0 mm tolerance",
    ] {
        assert!(m.contains(part), "`{part}` in: {m}");
    }
    // Beyond the tolerance on y only, above the maximum; and a readback that is no number.
    let mut p = home;
    p[PlateId::YPlus.index()] += 2.0 * READBACK_TOLERANCE_M;
    let m = limits.check_readback_box(&p).unwrap_err().to_string();
    assert!(m.contains("Ly = y_plus − y_minus = 132.000 mm"), "{m}");
    let mut p = home;
    p[PlateId::XMinus.index()] = f64::NAN;
    let m = limits.check_readback_box(&p).unwrap_err().to_string();
    assert!(m.contains("Lx"), "{m}");
}
