//! A few hundred spheres under a piston (periodic in x and y): S4, determinism (golden hash),
//! save and restart, and the measurements of a static packing.

use biax_dem::measure::StaticCriteria;
use biax_dem::sphere::measure::{box_packing, contact_stats, stress_tensor};
use biax_dem::sphere::{Face, Periodicity, SphereLaw, SphereWall, SphereWallLaw, SphereWorld};
use biax_dem::{SolverParams, SweepOrder, VelocityNorm};
use rand::{Rng, SeedableRng};

/// `count` spheres of radius 1 and mass 1 placed at random without overlap (solid fraction
/// about 0.3) in a box periodic in x and y of side `side`, between a fixed floor and a piston
/// of mass `side²/4` pushing with `sigma` (force per area).
fn gas(count: usize, side: f64, sigma: f64, solver: SolverParams) -> SphereWorld {
    let height = count as f64 * 4.19 / (0.3 * side * side);
    let mut w = SphereWorld::new(
        Periodicity::xy(side, side),
        vec![
            SphereWall::fixed(Face::Bottom, 0.0),
            SphereWall::piston(Face::Top, height, 0.25 * side * side, sigma),
        ],
        SphereLaw::default(),
        SphereWallLaw::default(),
        solver,
    )
    .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut placed: Vec<[f64; 3]> = Vec::new();
    while placed.len() < count {
        let c = [
            rng.random::<f64>() * side,
            rng.random::<f64>() * side,
            1.0 + rng.random::<f64>() * (height - 2.0),
        ];
        let free = placed.iter().all(|p| {
            let mut d2 = 0.0;
            for k in 0..3 {
                let mut d = c[k] - p[k];
                if k < 2 {
                    d -= side * (d / side).round();
                }
                d2 += d * d;
            }
            d2 > 2.05f64.powi(2)
        });
        if free {
            placed.push(c);
            w.add_sphere(c, 1.0, 1.0).unwrap();
        }
    }
    w
}

fn solver() -> SolverParams {
    SolverParams {
        time_step: 1e-2,
        max_iterations: 500,
        ..Default::default()
    }
}

/// S4: a static packing under σ (cohesive, and without cohesion): floor and piston carry σ A within 1e-3, overlaps < 1e-4 r,
/// and the contact stress tensor's σ_zz is σ.
#[test]
fn s4_static_packing_carries_sigma_a() {
    let sigma = 1.0;
    for (order, norm, fc) in [
        (SweepOrder::ShuffledPerStep, VelocityNorm::Off, 1.0),
        (SweepOrder::Spatial, VelocityNorm::Quad, 1.0),
        (SweepOrder::ShuffledPerStep, VelocityNorm::Off, 0.0),
    ] {
        let mut s = solver();
        s.sweep_order = order;
        s.convergence.velocity_norm = norm;
        let mut w = gas(150, 8.0, sigma, s);
        w.law.cohesion_force = fc;
        let crit = StaticCriteria::scaled(sigma, 1.0, 1.0);
        let t = std::time::Instant::now();
        let rep = w.run_until_static(&crit, 20_000).unwrap();
        let phi = box_packing(&w).unwrap().solid_fraction;
        let stats = contact_stats(&w);
        eprintln!(
            "{order:?}/{norm:?}/F_C = {fc}: {} spheres, {} steps, {} capped, {:.1} sweeps/step, {:.2} s, φ = {phi:.4}, Z = {:.2}, {stats:?}",
            w.spheres.len(),
            rep.steps,
            rep.capped_steps,
            rep.iterations as f64 / rep.steps as f64,
            t.elapsed().as_secs_f64(),
            stats.coordination,
        );
        assert!(
            rep.reached_static,
            "{order:?}: not static after {} steps",
            rep.steps
        );
        let area = w.wall_area(1).unwrap();
        let want = sigma * area;
        let floor = w.wall_forces(0).normal_force;
        let piston = w.wall_forces(1).normal_force;
        assert!(
            (floor - want).abs() < 1e-3 * want,
            "floor {floor} vs σA {want}"
        );
        assert!(
            (piston - want).abs() < 1e-3 * want,
            "piston {piston} vs σA {want}"
        );
        let overlap = w.contacts().iter().map(|c| -c.gap).fold(0.0, f64::max);
        let st = stress_tensor(&w).unwrap();
        eprintln!(
            "  floor/σA − 1 = {:.2e}, piston/σA − 1 = {:.2e}, max overlap {overlap:.2e} r, σ_zz/σ = {:.5}, σ_xx/σ = {:.3}",
            floor / want - 1.0,
            piston / want - 1.0,
            st[2][2] / sigma,
            st[0][0] / sigma
        );
        assert!(overlap < 1e-4, "overlap {overlap} r");
        let st = stress_tensor(&w).unwrap();
        assert!(
            (st[2][2] - sigma).abs() < 1e-2 * sigma,
            "σ_zz = {} vs {sigma}",
            st[2][2]
        );
        assert!(phi > 0.3 && phi < 0.75, "φ = {phi}");
        assert!(stats.coordination > 2.0, "Z = {}", stats.coordination);
    }
}

fn run(w: &mut SphereWorld, steps: usize) {
    for _ in 0..steps {
        w.step().unwrap();
    }
}

/// The golden hash of 300 steps of the compaction (shuffled sweeps, seed 1). A change of the
/// floating-point operations or their order changes it: update it only for a deliberate
/// change of the solver, and say so in the commit.
const GOLDEN: &str = "a4d1f3e0c7959958348869629ed1927e363626b910c5a6103c396ff9545c7c13";

/// The same seed gives bit-identical states (the golden hash); another seed another state.
#[test]
fn determinism_golden_hash() {
    let mut a = gas(150, 8.0, 1.0, solver());
    let mut b = gas(150, 8.0, 1.0, solver());
    let mut c = gas(
        150,
        8.0,
        1.0,
        SolverParams {
            seed: 2,
            ..solver()
        },
    );
    run(&mut a, 300);
    run(&mut b, 300);
    run(&mut c, 300);
    assert!(a.last_stats().pair_contacts > 50, "{:?}", a.last_stats());
    assert_eq!(a.state_hash(), b.state_hash());
    assert_ne!(
        a.state_hash(),
        c.state_hash(),
        "the seed must change the sweep order"
    );
    assert_eq!(a.state_hash(), GOLDEN);
}

/// A world saved mid-run continues bit-identically after loading.
#[test]
fn save_and_restart_continue_bit_identically() {
    let mut a = gas(150, 8.0, 1.0, solver());
    run(&mut a, 100);
    let text = a.to_json().unwrap();
    let mut b = SphereWorld::from_json(&text).unwrap();
    assert!(a == b, "the loaded world differs from the saved one");
    assert!(
        !a.impulses().is_empty(),
        "no warm-start impulses were saved"
    );
    run(&mut a, 60);
    run(&mut b, 60);
    assert_eq!(a.state_hash(), b.state_hash());
    assert!(a == b);
    // A world rebuilt without its impulses (a cold start) does not continue identically: the
    // warm start is part of the state.
    let mut cold = SphereWorld::from_json(&text).unwrap();
    let mut fresh = SphereWorld::new(
        cold.periodic,
        cold.walls.clone(),
        cold.law,
        cold.wall_law,
        cold.solver,
    )
    .unwrap();
    fresh.spheres = std::mem::take(&mut cold.spheres);
    fresh.time = cold.time;
    fresh.steps = cold.steps;
    run(&mut fresh, 60);
    assert_ne!(fresh.state_hash(), a.state_hash());
}
