//! Twin throughput (`cargo bench -p biax-protocols --bench twin`): the paper's protocol
//! (`protocols/examples/uniaxial_x.json`: approach, compaction in x at 0.4 mm/s towards 80 kPa,
//! hold, unload) on the DEM twin, on the stepped clock as fast as one core allows. Prints
//! control ticks per second and the ratio of simulated to wall-clock time for the 2D slice of
//! 2,000 and 20,000 discs and the 3D cell (`twin.dim = 3`, settled to the protocol's mass) of
//! 2,000 and 10,000 spheres. Goals: the 2,000-disc and the 2,000-sphere twin at least as fast
//! as real time (ratio ≥ 1).
//!
//! `BIAX_TWIN_BENCH_DISCS=2000,20000`, `BIAX_TWIN_BENCH_SPHERES=2000` and
//! `BIAX_TWIN_BENCH_MAX_RIG_S=…` choose the sizes and the rig time simulated per size (the
//! largest runs are capped by default: at a few times slower than real time the whole
//! protocol would take most of an hour). Without `--bench`
//! (as `cargo test --all-targets` runs it) a small smoke run checks the bench still works.

use std::time::Instant;

use biax_dry_run::{drive, simulated_twin};
use biax_protocols::executor::{Executor, ExecutorConfig};
use biax_protocols::plan::{RigContext, parse_and_validate};
use biax_rig::ValidRig;
use biax_twin::TwinSpecimen;

/// `(dimension, particles, rig-time cap)` from an environment variable listing sizes.
fn sizes_from(var: &str, dim: u8) -> Option<Vec<(u8, usize, f64)>> {
    let v = std::env::var(var).ok()?;
    let cap = std::env::var("BIAX_TWIN_BENCH_MAX_RIG_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600.0);
    Some(
        v.split(',')
            .filter_map(|s| s.trim().parse().ok())
            .map(|n| (dim, n, cap))
            .collect(),
    )
}

fn main() {
    let bench = std::env::args().any(|a| a == "--bench");
    let chosen: Vec<(u8, usize, f64)> = [
        sizes_from("BIAX_TWIN_BENCH_DISCS", 2),
        sizes_from("BIAX_TWIN_BENCH_SPHERES", 3),
    ]
    .into_iter()
    .flatten()
    .flatten()
    .collect();
    let sizes = if !chosen.is_empty() {
        chosen
    } else if bench {
        vec![
            (2, 2000, 600.0),
            (2, 20_000, 20.0),
            (3, 2000, 600.0),
            (3, 10_000, 20.0),
        ]
    } else {
        vec![(2, 300, 2.0), (3, 200, 1.0)]
    };
    let text = include_str!("../examples/uniaxial_x.json");
    println!(
        "twin bench: the paper's protocol (uniaxial_x.json), 100 Hz control, stepped clock, one thread"
    );
    for (dim, count, max_rig_s) in sizes {
        let mut rig = ValidRig::braunschweig();
        let mut twin = biax_twin::TwinConfig::of(&rig).expect("twin settings");
        twin.dim = dim;
        if dim == 3 {
            twin.sphere_count = count;
        } else {
            twin.disc_count = count;
        }
        rig.set_section(&twin).expect("twin settings");
        let ctx = RigContext::from_rig(&rig);
        let plan = parse_and_validate(text, &ctx).expect("example protocol");
        let t0 = Instant::now();
        let (mut sim, handle, clock, prep) = simulated_twin(&rig, &plan).expect("twin");
        let prep_s = t0.elapsed().as_secs_f64();
        let mut exec = Executor::new(plan, ctx.clone(), ExecutorConfig::default());
        let t1 = Instant::now();
        let report = drive(
            &mut sim,
            &mut exec,
            1.0 / ctx.control_rate_hz,
            max_rig_s,
            |dt| clock.advance(dt),
            |_, _| {},
        )
        .expect("drive");
        let wall_s = t1.elapsed().as_secs_f64();
        let stats = handle.with_specimen(|s| {
            s.as_any()
                .downcast_ref::<TwinSpecimen>()
                .map(|t| t.stats())
                .unwrap_or_default()
        });
        println!(
            "{} {:6}: prepared in {prep_s:.2} s; {:.1} s of rig time in {wall_s:.2} s wall: ratio sim/wall {:.2}, {:.0} control ticks/s; DEM {} steps ({:.0}/s), {:.3e} contact updates/s; ended {}{}",
            if dim == 3 { "3D spheres" } else { "2D discs  " },
            prep.discs,
            report.duration_s,
            report.duration_s / wall_s,
            report.ticks as f64 / wall_s,
            stats.dem_steps,
            stats.dem_steps as f64 / wall_s,
            stats.contact_updates as f64 / stats.dem_wall_time_s.max(1e-9),
            if report.duration_s >= max_rig_s - 0.02 {
                format!("at the rig-time cap of {max_rig_s} s")
            } else {
                format!("{:?}", report.final_state)
            },
            report
                .fault
                .as_ref()
                .map(|f| format!(" ({f})"))
                .unwrap_or_default(),
        );
    }
}
