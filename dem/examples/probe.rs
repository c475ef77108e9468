use biax_dem::experiment::*;
use biax_dem::generators::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(400);
    let w: f64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(20.0);
    let rc: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(2.5);
    let dtf: f64 = args.get(4).map(|s| s.parse().unwrap()).unwrap_or(0.02);
    let itmax: u32 = args.get(5).map(|s| s.parse().unwrap()).unwrap_or(100);
    let c = BallisticDeposition {
        count: n,
        width: w,
        radius: 1.0,
        capture_radius: rc,
        seed: 1,
    }
    .generate()
    .unwrap();
    println!("box phi {}", c.box_solid_fraction());
    let mut p = CompactionParams::default();
    p.time_step_factor = dtf;
    p.solver.max_iterations = itmax;
    p.piston_mass_per_width = args.get(6).map(|s| s.parse().unwrap()).unwrap_or(0.5);
    for &x in &[1000.0, 10.0, 1.0, 0.1, 0.01] {
        let (r, _) = compact(&c, 1.0 / x, &p).unwrap();
        println!(
            "x {:8.3} eps {:.4} z {:.3} sl {:.3} ro {:.3} steps {} it {:.1} static {} t {:.2}s upd/s {:.2e}",
            r.x,
            r.porosity,
            r.coordination,
            r.sliding_fraction,
            r.rolling_fraction,
            r.steps,
            r.mean_iterations,
            r.reached_static,
            r.wall_time_s,
            r.contact_updates as f64 / r.wall_time_s
        );
    }
}
