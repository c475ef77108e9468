//! Executor benchmarks (`cargo bench -p biax-protocols --bench executor`): prints figures,
//! asserts nothing.
//!
//! 1. Executor tick alone (a closed-loop stress step on recorded samples).
//! 2. Supervisor overhead per tick (the supervised simulator against the bare one).
//! 3. A 10,000-step protocol end to end on the stepped simulator: time per protocol step.
//!
//! For comparison (from the issue, same machine class): Bluesky's RunEngine took 2.5 ms per
//! step for a bare `count` and 6.2 ms for a one-motor `scan`. Goals: ≤ 2 µs per executor tick,
//! ≤ 25 µs per protocol step end to end.

use std::hint::black_box;
use std::time::Instant;

use biax_dry_run::{drive, ready, simulated_rig};
use biax_protocols::executor::{Executor, ExecutorConfig};
use biax_protocols::plan::{RigContext, parse_and_validate};
use biax_rig::supervisor::SupervisedRig;
use biax_rig::{Rig, Sample, ValidRig};

fn protocol(steps: &str) -> String {
    format!(
        r#"{{ "metadata": {{ "name": "bench" }},
  "specimen": {{ "powder": "cip", "mass_kg": 1.35, "particle_density_kg_per_m3": 7800.0, "median_diameter_m": 1.94e-6,
    "preparation": {{ "sieving": {{ "mesh_m": 0.0005, "method": "hand" }}, "precompaction_z": {{ "kind": "none" }}, "grease": true, "membranes": true }} }},
  "steps": {steps} }}"#
    )
}

fn main() {
    let rig = ValidRig::braunschweig();
    let ctx = RigContext::from_rig(&rig);

    // 1. The executor alone, on samples recorded from a stress-controlled run.
    let json = protocol(
        r#"[ { "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.001, "contact_force_n": 2.0 } },
             { "compact": { "axis": "x", "drive": { "mode": "stress_steps", "levels_pa": [20000.0, 40000.0] } } } ]"#,
    );
    let plan = parse_and_validate(&json, &ctx).expect("bench protocol");
    let (mut sim, _h, clock) = simulated_rig(&rig, &plan).expect("sim");
    let mut recorder = Executor::new(plan.clone(), ctx.clone(), ExecutorConfig::default());
    let mut samples: Vec<Sample> = Vec::new();
    drive(
        &mut sim,
        &mut recorder,
        0.01,
        200.0,
        |dt| clock.advance(dt),
        |s, _| samples.push(s.clone()),
    )
    .expect("run");
    let n = samples.len();
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let mut exec = Executor::new(plan.clone(), ctx.clone(), ExecutorConfig::default());
        exec.start();
        let t = Instant::now();
        for s in &samples {
            black_box(exec.tick(black_box(s)));
        }
        best = best.min(t.elapsed().as_secs_f64() / n as f64);
    }
    println!(
        "executor tick (stress control, {n} recorded samples): {:.3} µs per tick (best of 5; goal ≤ 2 µs)",
        best * 1e6
    );

    // 2. Supervisor overhead: sample + apply(stop) on the bare and the supervised simulator.
    let (bare, _h2, clock2) = simulated_rig(&rig, &plan).expect("sim");
    let mut bare = bare.into_inner_for_bench();
    let (mut supervised, _h3, clock3) = simulated_rig(&rig, &plan).expect("sim");
    let stop = [biax_rig::PlateCommand {
        plate: biax_rig::PlateId::XPlus,
        command: biax_rig::AxisCommand::Stop,
    }];
    let iters = 200_000;
    let t = Instant::now();
    for _ in 0..iters {
        clock2.advance(0.001);
        black_box(ready(bare.sample()).expect("sample"));
        ready(bare.apply(&stop)).expect("apply");
    }
    let bare_s = t.elapsed().as_secs_f64() / iters as f64;
    let t = Instant::now();
    for _ in 0..iters {
        clock3.advance(0.001);
        black_box(ready(supervised.sample()).expect("sample"));
        ready(supervised.apply(&stop)).expect("apply");
    }
    let sup_s = t.elapsed().as_secs_f64() / iters as f64;
    println!(
        "simulator sample+apply: bare {:.3} µs, supervised {:.3} µs → supervisor overhead {:.3} µs per tick",
        bare_s * 1e6,
        sup_s * 1e6,
        (sup_s - bare_s) * 1e6
    );

    // 3. 10,000-step protocols end to end on the stepped simulator.
    for (name, step) in [
        ("hold 10 ms", r#"{ "hold": { "duration_s": 0.01 } }"#),
        (
            "move x+ by 10 µm and back",
            r#"{ "move": { "positions_m": { "x_plus": 0.06499 }, "speed_m_per_s": 0.002 } }, { "move": { "positions_m": { "x_plus": 0.065 }, "speed_m_per_s": 0.002 } }"#,
        ),
    ] {
        let per_repeat = step.matches("\"move\"").count().max(1);
        let times = 10_000 / per_repeat;
        let json = protocol(&format!(
            r#"[ {{ "repeat": {{ "times": {times}, "steps": [ {step} ] }} }} ]"#
        ));
        let t_validate = Instant::now();
        let plan = parse_and_validate(&json, &ctx).expect("bench protocol");
        let validate_s = t_validate.elapsed().as_secs_f64();
        let steps = plan.steps.len();
        let (mut sim, _h, clock) = simulated_rig(&rig, &plan).expect("sim");
        let mut exec = Executor::new(plan, ctx.clone(), ExecutorConfig::default());
        let t = Instant::now();
        let report = drive(
            &mut sim,
            &mut exec,
            0.01,
            1e7,
            |dt| clock.advance(dt),
            |_, _| {},
        )
        .expect("run");
        let run_s = t.elapsed().as_secs_f64();
        if let Some(f) = &report.fault {
            println!("  fault: {f}");
        }
        println!(
            "{steps}-step protocol ({name}): {:?} in {:.3} s wall, {} ticks, {:.0} s rig time → {:.2} µs per step, {:.2} µs per tick (validation {:.1} ms); Bluesky: 2500-6200 µs per step; goal ≤ 25 µs",
            report.final_state,
            run_s,
            report.ticks,
            report.duration_s,
            run_s / steps as f64 * 1e6,
            run_s / report.ticks as f64 * 1e6,
            validate_s * 1e3
        );
    }
    let _ = SupervisedRig::<biax_sim::KinematicRig>::new;
}
