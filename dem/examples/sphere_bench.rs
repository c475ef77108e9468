//! The 3D core's benchmark: a few thousand spheres compacted under a piston. Runs the serial
//! sweep (one strip), then the split sweep (`strips` strips along x) on one thread and on two,
//! and prints the speed-up of two threads (wall and CPU time) and whether the split runs'
//! hashes are identical (they must be: the result depends on the strips, not the threads).
//!
//! `cargo run --release -p biax-dem --example sphere_bench [per_side layers steps strips]`

use biax_dem::sphere::bench::{SphereBench, SphereBenchReport};

fn print(label: &str, r: &SphereBenchReport) {
    println!(
        "{label}: {} threads, {} team steps; spheres {}  steps {}  contacts/step {:.0}  sweeps/step {:.1}  capped {}",
        r.threads,
        r.team_steps,
        r.spheres,
        r.steps,
        r.mean_contacts,
        r.mean_iterations,
        r.capped_steps
    );
    println!(
        "  contact updates {}  per s (solver) {:.3e}  per s (whole step) {:.3e}  wall {:.2} s  CPU {:.2} s",
        r.contact_updates,
        r.updates_per_s_solver,
        r.updates_per_s_total,
        r.wall_time_s,
        r.cpu_time_s
    );
    let [n, c, s, i] = r.stage_times_s;
    println!("  stages (s): neighbours {n:.3}  contacts {c:.3}  solve {s:.3}  integrate {i:.3}");
    println!(
        "  bytes per sphere {:.0} (at {:.2} candidate contacts per sphere)  solid fraction {:.4}  hash {}",
        r.bytes_per_sphere, r.final_contacts_per_sphere, r.packing.solid_fraction, r.state_hash
    );
}

fn main() -> Result<(), biax_dem::DemError> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| {
            a.parse()
                .expect("arguments: per_side layers steps strips (integers)")
        })
        .collect();
    let mut b = SphereBench::default();
    let mut strips = 4;
    if let [per_side, layers, rest @ ..] = args.as_slice() {
        b.per_side = *per_side;
        b.layers = *layers;
        if let [steps, rest @ ..] = rest {
            b.steps = *steps as u64;
            if let [s, ..] = rest {
                strips = *s as u32;
            }
        }
    }
    let serial = b.run_on(1, false)?;
    print("serial (1 strip)", &serial);
    b.solver.strips = strips;
    let one = b.run_on(1, true)?;
    print(&format!("split ({strips} strips), 1 thread"), &one);
    let two = b.run_on(2, true)?;
    print(&format!("split ({strips} strips), 2 threads"), &two);
    println!(
        "speed-up of 2 threads over 1 ({strips} strips): wall {:.2}×, solve stage {:.2}×; over the serial sweep: wall {:.2}×; CPU time 2 threads / 1 thread {:.2}",
        one.wall_time_s / two.wall_time_s,
        one.stage_times_s[2] / two.stage_times_s[2],
        serial.wall_time_s / two.wall_time_s,
        two.cpu_time_s / one.cpu_time_s
    );
    println!(
        "hashes of the split runs identical on 1 and 2 threads: {}",
        one.state_hash == two.state_hash
    );
    Ok(())
}
