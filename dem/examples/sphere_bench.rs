//! The 3D core's benchmark: a few thousand spheres compacted under a piston, on one core.
//!
//! `cargo run --release -p biax-dem --example sphere_bench [per_side layers steps]`

use biax_dem::sphere::bench::SphereBench;

fn main() -> Result<(), biax_dem::DemError> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| {
            a.parse()
                .expect("arguments: per_side layers steps (integers)")
        })
        .collect();
    let mut b = SphereBench::default();
    if let [per_side, layers, rest @ ..] = args.as_slice() {
        b.per_side = *per_side;
        b.layers = *layers;
        if let [steps, ..] = rest {
            b.steps = *steps as u64;
        }
    }
    let r = b.run()?;
    println!(
        "spheres {}  steps {}  contacts/step {:.0}  sweeps/step {:.1}  capped {}",
        r.spheres, r.steps, r.mean_contacts, r.mean_iterations, r.capped_steps
    );
    println!(
        "contact updates {}  per s (solver) {:.3e}  per s (whole step) {:.3e}  wall {:.2} s",
        r.contact_updates, r.updates_per_s_solver, r.updates_per_s_total, r.wall_time_s
    );
    let [n, c, s, i] = r.stage_times_s;
    println!("stages (s): neighbours {n:.3}  contacts {c:.3}  solve {s:.3}  integrate {i:.3}");
    println!(
        "bytes per sphere {:.0} (at {:.2} candidate contacts per sphere)  solid fraction {:.4}  hash {}",
        r.bytes_per_sphere, r.final_contacts_per_sphere, r.packing.solid_fraction, r.state_hash
    );
    Ok(())
}
