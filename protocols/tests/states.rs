//! The executor's operator controls on the simulator: pause stops motion (but a stress hold
//! keeps holding) and freezes the step clock, resume continues, abort stops and keeps data,
//! halt asks for an emergency stop.

mod common;

use biax_dry_run::{ready, simulated_rig};
use biax_protocols::executor::{ExecState, Executor, ExecutorConfig, TickOutput};
use biax_protocols::plan::RigContext;
use biax_rig::Rig;

struct Bench {
    sim: biax_rig::supervisor::SupervisedRig<biax_sim::KinematicRig>,
    handle: biax_sim::SimHandle,
    clock: biax_rig::Clock,
    exec: Executor,
}

impl Bench {
    fn new(json: &str) -> Self {
        let rig = common::rig();
        let plan = common::plan(json);
        let (sim, handle, clock) = simulated_rig(&rig, &plan).unwrap();
        let exec = Executor::new(plan, RigContext::from_rig(&rig), ExecutorConfig::default());
        Bench {
            sim,
            handle,
            clock,
            exec,
        }
    }

    fn tick(&mut self) -> TickOutput {
        let s = ready(self.sim.sample()).unwrap();
        let out = self.exec.tick(&s);
        if !out.commands.is_empty() {
            ready(self.sim.apply(&out.commands)).unwrap();
        }
        self.clock.advance(0.01);
        out
    }

    fn run(&mut self, seconds: f64) -> Vec<TickOutput> {
        (0..(seconds * 100.0) as usize)
            .map(|_| self.tick())
            .collect()
    }

    fn x_plus(&self) -> f64 {
        self.handle.true_positions_m()[1]
    }
}

const COMPACT: &str = r#"[
  { "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.001 } }, "until": { "time_s": 20.0 } }
]"#;

#[test]
fn pause_stops_motion_and_freezes_the_step_clock_resume_continues() {
    let mut b = Bench::new(&common::with_steps(COMPACT));
    b.exec.start();
    b.run(5.0);
    assert_eq!(b.exec.state(), ExecState::Running);
    let x0 = b.x_plus();
    assert!(x0 < 0.065 - 0.002, "compacting: {x0}");
    b.exec.pause();
    b.run(0.5);
    assert_eq!(b.exec.state(), ExecState::Paused);
    let xp = b.x_plus();
    b.run(30.0);
    assert_eq!(b.x_plus(), xp, "a paused run must not move");
    assert_eq!(
        b.exec.state(),
        ExecState::Paused,
        "the step clock is frozen while paused"
    );
    b.exec.resume();
    b.run(1.0);
    assert_eq!(b.exec.state(), ExecState::Running);
    assert!(b.x_plus() < xp);
    // The step's 20 s count only the unpaused time: ~14.5 s remain after resuming.
    b.run(13.0);
    assert_eq!(b.exec.state(), ExecState::Running);
    b.run(2.0);
    assert_eq!(b.exec.state(), ExecState::Done);
}

#[test]
fn pause_during_a_stress_hold_keeps_the_stress() {
    let mut b = Bench::new(&common::with_steps(
        r#"[ { "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.001, "contact_force_n": 2.0 } },
             { "compact": { "axis": "x", "drive": { "mode": "stress_steps", "levels_pa": [20000.0] } } },
             { "hold": { "duration_s": 100.0, "x": { "kind": "stress", "stress_pa": 20000.0 } } } ]"#,
    ));
    b.exec.start();
    let mut t = 0;
    while b.exec.state() != ExecState::Holding {
        b.tick();
        t += 1;
        assert!(t < 20_000, "never reached the hold");
    }
    b.exec.pause();
    let outs = b.run(5.0);
    assert_eq!(b.exec.state(), ExecState::Paused);
    // The stress loop keeps commanding the x plates while paused.
    assert!(outs.iter().skip(2).all(|o| {
        o.commands
            .iter()
            .all(|c| c.plate.axis() == biax_rig::BoxAxis::X)
    }));
    assert!(outs.iter().skip(2).any(|o| !o.commands.is_empty()));
}

#[test]
fn abort_stops_and_ends_the_run_keeping_the_last_sample() {
    let mut b = Bench::new(&common::with_steps(COMPACT));
    b.exec.start();
    b.run(3.0);
    b.exec.abort("operator changed their mind");
    let out = b.tick();
    assert_eq!(b.exec.state(), ExecState::Aborted);
    assert_eq!(out.commands.len(), 4, "stop to every plate");
    assert!(out.record, "the final sample is recorded");
    assert!(!out.emergency_stop);
    b.run(1.0);
    let x = b.x_plus();
    b.run(5.0);
    assert_eq!(b.x_plus(), x);
}

#[test]
fn halt_asks_for_an_emergency_stop() {
    let mut b = Bench::new(&common::with_steps(COMPACT));
    b.exec.start();
    b.run(3.0);
    b.exec.halt("button");
    let out = b.tick();
    assert!(out.emergency_stop);
    assert_eq!(b.exec.state(), ExecState::Aborted);
}

#[test]
fn sample_rate_decimates_recording() {
    let mut b = Bench::new(&common::with_steps(
        r#"[ { "hold": { "duration_s": 10.0 }, "sample_rate_hz": 5.0 } ]"#,
    ));
    b.exec.start();
    let outs = b.run(12.0);
    let recorded = outs.iter().filter(|o| o.record).count();
    // 10 s at 5 Hz, plus the final sample.
    assert!((50..=53).contains(&recorded), "{recorded}");
}
