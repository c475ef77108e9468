//! The safety supervisor over the kinematic simulator on the stepped clock: a drive that enters
//! fault after an accepted command trips it at once, naming the plate and the code; readbacks
//! that make an impossible box keep the rig from moving until they are plausible again.

use biax_rig::supervisor::{Intervention, SupervisedRig, SupervisorConfig};
use biax_rig::{AxisCommand, AxisState, Clock, PlateCommand, PlateId, Rig, Sample, ValidRig};
use biax_sim::{SimHandle, kinematic_rig};

type Supervised = SupervisedRig<biax_sim::KinematicRig>;

fn block<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap()
        .block_on(f)
}

fn supervised() -> (Supervised, SimHandle, Clock) {
    let clock = Clock::stepped();
    let (sim, handle) = kinematic_rig(ValidRig::braunschweig(), clock.clone()).unwrap();
    (
        SupervisedRig::new(sim, SupervisorConfig::default()),
        handle,
        clock,
    )
}

fn tick(rig: &mut Supervised, clock: &Clock) -> Sample {
    clock.advance(0.01);
    block(rig.sample()).unwrap()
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

/// The kind of an event as the API writes it (`drive_fault`, ...).
fn kind(ev: &Intervention) -> String {
    serde_json::to_value(ev.kind)
        .unwrap()
        .as_str()
        .unwrap()
        .to_string()
}

/// The state as the API writes it (`armed`, `tripped`, ...) and its reason, if any.
fn state(rig: &Supervised) -> (String, String) {
    let v = serde_json::to_value(rig.state()).unwrap();
    (
        v["state"].as_str().unwrap().to_string(),
        v["reason"].as_str().unwrap_or("").to_string(),
    )
}

#[test]
fn a_drive_fault_after_an_accepted_command_trips_at_once_naming_the_plate_and_the_code() {
    let (mut rig, handle, clock) = supervised();
    tick(&mut rig, &clock);
    // An accepted command: both x plates compact.
    block(rig.apply(&[
        move_to(PlateId::XMinus, -0.055),
        move_to(PlateId::XPlus, 0.055),
    ]))
    .unwrap();
    for _ in 0..50 {
        tick(&mut rig, &clock);
    }
    assert_eq!(state(&rig).0, "armed");
    rig.take_events();

    handle.update_faults(|f| f.drive_fault[PlateId::XPlus.index()] = Some(0x0A01));
    let s = tick(&mut rig, &clock);
    assert_eq!(
        s.axis(PlateId::XPlus).state,
        AxisState::Fault { code: 0x0A01 }
    );
    // At once: the sample that shows the fault trips the supervisor.
    let (st, reason) = state(&rig);
    assert_eq!(st, "tripped", "{:?}", rig.state());
    for part in ["x_plus", "0x0A01", "2561"] {
        assert!(reason.contains(part), "`{part}` in: {reason}");
    }
    let events = rig.take_events();
    let ev = events
        .iter()
        .find(|e| kind(e) == "drive_fault")
        .unwrap_or_else(|| panic!("a drive_fault event in {events:?}"));
    assert!(
        ev.reason
            .contains("plate x_plus: drive fault 0x0A01 (2561)")
            && ev.reason.contains("all plates stopped"),
        "{}",
        ev.reason
    );

    // Every plate stops: x_minus, which was not faulted, comes to rest within its stopping
    // distance (2 mm/s at 10 mm/s²: 0.2 mm), short of its target.
    for _ in 0..100 {
        tick(&mut rig, &clock);
    }
    let before = handle.true_positions_m();
    for _ in 0..100 {
        tick(&mut rig, &clock);
    }
    assert_eq!(handle.true_positions_m(), before);
    assert!(before[PlateId::XMinus.index()] < -0.056, "{before:?}");
    // Motion is refused until a reset, and the refusal says why.
    let e = block(rig.apply(&[move_to(PlateId::YPlus, 0.060)])).unwrap_err();
    assert!(e.message().contains("0x0A01 (2561)"), "{e}");

    // The fault cleared at the drive and a reset: armed again, and only then.
    handle.update_faults(|f| f.drive_fault[PlateId::XPlus.index()] = None);
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "tripped", "a trip holds until a reset");
    block(rig.reset()).unwrap();
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "armed", "{:?}", rig.state());
}

#[test]
fn a_drive_that_stays_in_fault_trips_again_after_a_reset() {
    let (mut rig, handle, clock) = supervised();
    handle.update_faults(|f| f.drive_fault[PlateId::YMinus.index()] = Some(0x2310));
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "tripped");
    // This simulated fault cannot be cleared: the reset arms, the next sample trips again.
    block(rig.reset()).unwrap();
    tick(&mut rig, &clock);
    let (st, reason) = state(&rig);
    assert_eq!(st, "tripped");
    assert!(
        reason.contains("plate y_minus: drive fault 0x2310 (8976)"),
        "{reason}"
    );
}

#[test]
fn an_impossible_box_readback_keeps_the_rig_from_moving_until_it_is_plausible_again() {
    let (mut rig, handle, clock) = supervised();
    // Uncommissioned drives read 0: a 0 mm box.
    handle.update_faults(|f| f.position_readback_m = [Some(0.0); 4]);
    tick(&mut rig, &clock);
    let (st, reason) = state(&rig);
    assert_eq!(st, "not_ready", "{:?}", rig.state());
    for part in [
        "Lx = x_plus − x_minus = 0.000 mm",
        "plates x_minus and x_plus",
        "[70.0, 130.0] mm",
    ] {
        assert!(reason.contains(part), "`{part}` in: {reason}");
    }
    let events = rig.take_events();
    assert!(
        events
            .iter()
            .any(|e| kind(e) == "implausible_readback" && e.reason.contains("Lx")),
        "{events:?}"
    );
    // No motion: refused with the reason, and nothing moved.
    let before = handle.true_positions_m();
    let e = block(rig.apply(&[move_to(PlateId::XPlus, 0.060)])).unwrap_err();
    assert!(e.message().contains("Lx = x_plus − x_minus"), "{e}");
    for _ in 0..20 {
        tick(&mut rig, &clock);
    }
    assert_eq!(handle.true_positions_m(), before);
    // One event for the condition, not one per sample.
    assert!(
        !rig.take_events()
            .iter()
            .any(|e| kind(e) == "implausible_readback")
    );

    // Commissioned: the readback is plausible again and the rig is ready without a reset.
    handle.update_faults(|f| f.position_readback_m = [None; 4]);
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "armed", "{:?}", rig.state());
    let events = rig.take_events();
    assert!(
        events.iter().any(|e| kind(e) == "readback_plausible"),
        "{events:?}"
    );
    block(rig.apply(&[move_to(PlateId::XPlus, 0.060)])).unwrap();
}

#[test]
fn a_trip_while_not_ready_holds_until_a_reset() {
    let (mut rig, handle, clock) = supervised();
    handle.update_faults(|f| f.position_readback_m[PlateId::YPlus.index()] = Some(0.2));
    tick(&mut rig, &clock);
    let (st, reason) = state(&rig);
    assert_eq!(st, "not_ready");
    assert!(
        reason.contains("Ly = y_plus − y_minus = 265.000 mm"),
        "{reason}"
    );
    // A drive fault is a trip: it outranks the readiness condition and is latched.
    handle.update_faults(|f| f.drive_fault[PlateId::XMinus.index()] = Some(1));
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "tripped");
    handle.update_faults(|f| *f = Default::default());
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "tripped");
    block(rig.reset()).unwrap();
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "armed");
}

#[test]
fn a_stall_with_every_plate_at_rest_is_reported_but_a_stall_in_motion_stops_the_rig() {
    let (mut rig, _h, clock) = supervised();
    tick(&mut rig, &clock);
    tick(&mut rig, &clock);
    rig.take_events();
    // Idle: half a second without a sample (the watchdog allows 0.25 s).
    clock.advance(0.5);
    block(rig.sample()).unwrap();
    let events = rig.take_events();
    assert_eq!(
        state(&rig).0,
        "armed",
        "an idle stall must not stop the rig"
    );
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(kind(&events[0]), "loop_stalled_at_rest");
    assert!(
        events[0].reason.contains("0.500 s between samples"),
        "{}",
        events[0].reason
    );
    // Moving: the same stall stops the rig, and says why it matters.
    block(rig.apply(&[move_to(PlateId::XMinus, -0.06)])).unwrap();
    for _ in 0..20 {
        tick(&mut rig, &clock);
    }
    clock.advance(0.5);
    block(rig.sample()).unwrap();
    let events = rig.take_events();
    let (st, reason) = state(&rig);
    assert_eq!(st, "tripped", "{events:?}");
    assert!(
        reason.contains("while plates moved") && reason.contains("too busy"),
        "{reason}"
    );
}

#[test]
fn a_reset_with_a_cell_still_over_range_allows_only_opening_the_box_until_the_load_is_off() {
    let (mut rig, h, clock) = supervised();
    tick(&mut rig, &clock);
    // x_plus closes in 10 mm first (at home it is at the end of its travel).
    block(rig.apply(&[move_to(PlateId::XPlus, 0.055)])).unwrap();
    for _ in 0..700 {
        tick(&mut rig, &clock);
    }
    // The plates hold a load beyond lc2's range (as a compaction of a compacted specimen did).
    h.update_faults(|f| f.force_spike_n[1] = 5000.0);
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "tripped");
    rig.take_events();
    block(rig.reset()).unwrap();
    tick(&mut rig, &clock);
    let (st, reason) = state(&rig);
    assert_eq!(
        st, "overloaded",
        "the reset must not leave the rig locked in a trip: {reason}"
    );
    assert!(
        reason.contains("lc2") && reason.contains("open the box"),
        "{reason}"
    );
    // Closing is refused, naming why; opening (x_plus outward) is allowed.
    let x_plus = PlateId::XPlus;
    let at = tick(&mut rig, &clock).axes[x_plus.index()].position_m;
    let e = block(rig.apply(&[move_to(x_plus, at - 0.002)])).unwrap_err();
    assert!(
        e.message().contains("would not open the box"),
        "{}",
        e.message()
    );
    block(rig.apply(&[move_to(x_plus, at + 0.002)])).unwrap();
    for _ in 0..10 {
        tick(&mut rig, &clock);
    }
    assert_eq!(state(&rig).0, "overloaded", "still over range");
    // The load comes off: armed again, with an event that says so.
    h.update_faults(|f| f.force_spike_n[1] = 0.0);
    tick(&mut rig, &clock);
    assert_eq!(state(&rig).0, "armed");
    let events = rig.take_events();
    assert!(
        events.iter().any(|e| kind(e) == "overload_relieved"),
        "{events:?}"
    );
}
