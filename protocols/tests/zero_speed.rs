//! No command the executor sends asks for a zero speed: drives refuse a profile velocity of 0
//! (the unload after a hold used to start with one and faulted the real backend). A zero-speed
//! request is a stop, or nothing. Every shipped example, tick by tick on the simulator.

mod common;

use biax_dry_run::{ready, simulated_rig};
use biax_protocols::executor::{Executor, ExecutorConfig};
use biax_protocols::plan::RigContext;
use biax_rig::{AxisCommand, Rig};

#[test]
fn no_shipped_example_sends_a_command_with_zero_speed() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".json"))
        .collect();
    names.sort();
    assert!(!names.is_empty());
    for name in names {
        let rig = common::rig();
        let plan = common::plan(&common::example(&name));
        let (mut sim, _handle, clock) = simulated_rig(&rig, &plan).unwrap();
        let mut exec = Executor::new(plan, RigContext::from_rig(&rig), ExecutorConfig::default());
        exec.start();
        let dt_s = 1.0 / rig.description.control.control_rate_hz;
        let mut ticks = 0u64;
        while !exec.state().is_final() {
            let s = ready(sim.sample()).unwrap();
            let out = exec.tick(&s);
            for c in &out.commands {
                let speed = match c.command {
                    AxisCommand::MoveTo {
                        velocity_m_per_s, ..
                    }
                    | AxisCommand::Velocity {
                        velocity_m_per_s, ..
                    } => Some(velocity_m_per_s),
                    AxisCommand::Stop => None,
                };
                assert!(
                    speed != Some(0.0),
                    "{name}: at {:.2} s (step {:?}) the executor sent {c:?}",
                    s.time_s,
                    exec.current_step()
                );
            }
            if !out.commands.is_empty() {
                // A refusal ends the run as a fault, as the daemon does.
                if let Err(e) = ready(sim.apply(&out.commands)) {
                    exec.fault(e.to_string());
                }
            }
            clock.advance(dt_s);
            ticks += 1;
            assert!(ticks < 10_000_000, "{name} never ended");
        }
    }
}
