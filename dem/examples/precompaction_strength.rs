//! Why the laterally precompacted deposit ends looser than the plain ones in the transition
//! (dem/README.md, "The figure"): the same 500-disc r_capt = 2.5 deposit prepared five ways and
//! compacted at one x with a converged solver; prints, per preparation, the as-built solid
//! fraction and coordination, and ε, z and the share of capped steps after the compaction.
//!
//! `cargo run --release -p biax-dem --example precompaction_strength -- [SEED] [X]`
//! (defaults 1 and 10; about 3 min on one core).

use biax_dem::experiment::{CompactionParams, compact};
use biax_dem::generators::{BallisticDeposition, Configuration, Precompaction, Sides};
use biax_dem::measure::{StaticCriteria, geometric_coordination};
use biax_dem::{ContactLaw, Side, SolverParams, Wall, WallLaw};

/// Geometric coordination (gap ≤ d_c = 0.01 r) of the discs 10 r away from the floor and top.
fn coordination(c: &Configuration) -> Result<f64, biax_dem::DemError> {
    let w = c.to_world(
        ContactLaw::default(),
        WallLaw::default(),
        SolverParams::default(),
        vec![],
    )?;
    let top = c.y.iter().cloned().fold(c.floor, f64::max);
    Ok(geometric_coordination(&w, 0.01, c.floor + 10.0, top - 10.0))
}

/// The squeezed packing with its walls backed off by `gap` each and relaxed under the light
/// lid: the horizontal stress the squeeze locked in is released before the compaction.
fn eased(c: &Configuration, gap: f64) -> Result<Configuration, biax_dem::DemError> {
    let mut c = c.clone();
    c.x_min -= gap;
    c.width += 2.0 * gap;
    let top = (0..c.len())
        .map(|i| c.y[i] + c.radius[i])
        .fold(c.floor, f64::max);
    let lid = Wall::piston(Side::Top, top, 10.0, 0.01);
    let solver = SolverParams {
        time_step: 0.01,
        max_iterations: 1000,
        ..Default::default()
    };
    let mut w = c.to_world(ContactLaw::default(), WallLaw::default(), solver, vec![lid])?;
    w.run_until_static(&StaticCriteria::scaled(1.0, 1.0, 1.0), 200_000)?;
    if let Some(k) = w.wall_on(Side::Top) {
        w.walls.remove(k);
    }
    let mut out = Configuration::from_world(&w, c.description.clone())?;
    out.sides = c.sides;
    Ok(out)
}

fn main() -> Result<(), biax_dem::DemError> {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let x: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let plain = BallisticDeposition {
        count: 500,
        width: 30.0,
        radius: 1.0,
        capture_radius: 2.5,
        seed,
    }
    .generate()?;
    let squeeze = |speed: f64, sides: Sides| {
        Precompaction {
            wall_speed: speed,
            sides_after: sides,
            ..Default::default()
        }
        .run(&plain)
        .map(|(c, _)| c)
    };
    let standard = squeeze(0.05, Sides::Walls)?;
    let preparations = [
        ("plain deposit", plain.clone()),
        ("squeezed to 75 % (standard P)", standard.clone()),
        ("the same, periodic after", squeeze(0.05, Sides::Periodic)?),
        ("the same, stress released", eased(&standard, 0.02)?),
        ("squeezed 5x slower", squeeze(0.01, Sides::Walls)?),
    ];
    // Converged: the cap is a safety net here (the share of capped steps is printed).
    let mut params = CompactionParams::default();
    params.solver.max_iterations = 1000;
    params.solver.convergence.impulse_tolerance = 1e-4;
    println!("seed {seed}, x = {x}, it_max 1000, C1 1e-4");
    for (name, c) in &preparations {
        let (r, _) = compact(c, params.contact_law.cohesion_force / x, &params)?;
        println!(
            "{name:32} as built φ {:.3} z {:.2} | ε {:.3} z {:.2} static {} capped {:.1} %",
            c.box_solid_fraction(),
            coordination(c)?,
            r.porosity,
            r.coordination,
            r.reached_static,
            100.0 * r.capped_fraction
        );
    }
    Ok(())
}
