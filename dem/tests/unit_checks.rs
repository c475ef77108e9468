//! The unit checks S1–S4 of DEM.md section 8, determinism, and save/restart.

use biax_dem::measure::StaticCriteria;
use biax_dem::{ContactLaw, PeriodicX, Side, SolverParams, Wall, WallLaw, World};

fn law(mu: f64, mu_r: f64, fc: f64, dc: f64) -> ContactLaw {
    ContactLaw {
        friction: mu,
        rolling_friction: mu_r,
        cohesion_force: fc,
        cohesion_range: dc,
        ..Default::default()
    }
}

fn solver(dt: f64) -> SolverParams {
    SolverParams {
        time_step: dt,
        max_iterations: 500,
        ..Default::default()
    }
}

fn gap01(w: &World) -> f64 {
    let d = &w.discs;
    ((d.x[1] - d.x[0]).powi(2) + (d.y[1] - d.y[0]).powi(2)).sqrt() - d.radius[0] - d.radius[1]
}

/// S1: a pair pulled apart by F stays closed for F < F_C, opens for F > F_C, and the work done
/// by cohesion while opening equals F_C d_c.
#[test]
fn s1_cohesive_pair_opens_only_above_fc_and_costs_fc_dc() {
    let (fc, dc) = (1.0, 0.01);
    for &(f, opens) in &[(0.9, false), (0.99, false), (1.05, true), (2.0, true)] {
        let mut w = World::new(
            None,
            vec![],
            law(0.3, 0.1, fc, dc),
            WallLaw::default(),
            solver(1e-3),
        )
        .unwrap();
        w.add_disc(0.0, 0.0, 1.0, 1.0).unwrap();
        w.add_disc(2.0, 0.0, 1.0, 1.0).unwrap();
        w.discs.force_x[0] = -f;
        w.discs.force_x[1] = f;
        let mut opened_at = None;
        for k in 0..4000 {
            w.step().unwrap();
            if gap01(&w) > 3.0 * dc {
                opened_at = Some(k);
                break;
            }
        }
        assert_eq!(opened_at.is_some(), opens, "F = {f}: gap {}", gap01(&w));
        if !opens {
            assert!(
                gap01(&w).abs() < 1e-9,
                "F = {f}: closed pair drifted to gap {}",
                gap01(&w)
            );
        } else {
            // Work of the external forces minus kinetic energy = work done against cohesion.
            let s = gap01(&w);
            let work = f * s - w.kinetic_energy();
            let rel = (work - fc * dc).abs() / (fc * dc);
            assert!(
                rel < 0.05,
                "F = {f}: cohesion work {work} vs F_C d_c = {}",
                fc * dc
            );
        }
    }
}

fn disc_on_floor(mu: f64, mu_r: f64, fc: f64) -> World {
    let wl = WallLaw {
        friction: mu,
        rolling_friction: mu_r,
        cohesive: true,
    };
    let mut w = World::new(
        None,
        vec![Wall::fixed(Side::Bottom, 0.0)],
        law(0.3, 0.1, fc, 0.01),
        wl,
        solver(1e-3),
    )
    .unwrap();
    w.add_disc(0.0, 1.0, 1.0, 1.0).unwrap();
    w
}

/// S2: a disc on a plane under N and Q sticks iff Q ≤ μ (N + F_C) (rolling blocked).
#[test]
fn s2_coulomb_bound_includes_cohesion() {
    let (mu, n, fc) = (0.3, 1.0, 1.0);
    let bound = mu * (n + fc);
    for &(q, sticks) in &[
        (0.9 * bound, true),
        (0.99 * bound, true),
        (1.02 * bound, false),
        (1.5 * bound, false),
    ] {
        let mut w = disc_on_floor(mu, 100.0, fc);
        w.discs.force_x[0] = q;
        w.discs.force_y[0] = -n;
        for _ in 0..1000 {
            w.step().unwrap();
        }
        let moved = w.discs.x[0].abs();
        if sticks {
            assert!(moved < 1e-9, "Q = {q}: moved {moved}");
            let f = w.wall_forces(0);
            assert!(
                (f.normal_force - n).abs() < 1e-6 && (f.tangential_force.abs() - q).abs() < 1e-6,
                "{f:?}"
            );
        } else {
            // Sliding: acceleration (Q − μ(N + F_C)) / m over t = 1.
            let expect = 0.5 * (q - bound) * 1.0;
            assert!(
                moved > 0.5 * expect && moved < 2.0 * expect,
                "Q = {q}: moved {moved}, expected ≈ {expect}"
            );
        }
        assert!(w.discs.y[0] > 1.0 - 1e-6, "disc sank into the floor");
    }
}

/// S3: a disc on a plane under a torque T does not roll iff T ≤ μ_r r (N + F_C).
#[test]
fn s3_rolling_bound_includes_cohesion() {
    let (mu_r, n, fc) = (0.1, 1.0, 1.0);
    let bound = mu_r * 1.0 * (n + fc);
    for &(t, still) in &[
        (0.95 * bound, true),
        (1.05 * bound, false),
        (2.0 * bound, false),
    ] {
        let mut w = disc_on_floor(10.0, mu_r, fc);
        w.discs.torque[0] = t;
        w.discs.force_y[0] = -n;
        for _ in 0..1000 {
            w.step().unwrap();
        }
        let turned = w.discs.angle[0].abs();
        if still {
            assert!(turned < 1e-9, "T = {t}: turned {turned}");
        } else {
            assert!(turned > 1e-3, "T = {t}: turned only {turned}");
        }
    }
}

/// S4: a static column under σ: wall forces = σ L and overlaps < 1e-4 r.
#[test]
fn s4_static_column_carries_sigma_l() {
    let sigma = 0.5;
    use biax_dem::{SweepOrder, VelocityNorm};
    let variants = [
        (2.0, 0.0, SweepOrder::ShuffledPerStep, VelocityNorm::Off),
        (2.0, 1.0, SweepOrder::ShuffledPerStep, VelocityNorm::Off),
        (10.0, 1.0, SweepOrder::ShuffledPerStep, VelocityNorm::Off),
        (
            10.0,
            1.0,
            SweepOrder::ShuffledPerIteration,
            VelocityNorm::Quad,
        ),
        (10.0, 1.0, SweepOrder::Spatial, VelocityNorm::Maxm),
    ];
    for &(width, fc, order, norm) in &variants {
        let per = PeriodicX {
            x_min: 0.0,
            length: width,
        };
        let mut w = World::new(
            Some(per),
            vec![
                Wall::fixed(Side::Bottom, 0.0),
                Wall::piston(Side::Top, 0.0, 5.0, sigma),
            ],
            law(0.3, 0.1, fc, 0.01),
            WallLaw::default(),
            SolverParams {
                time_step: 5e-3,
                max_iterations: 1000,
                sweep_order: order,
                convergence: biax_dem::Convergence {
                    velocity_norm: norm,
                    ..Default::default()
                },
                ..Default::default()
            },
        )
        .unwrap();
        let per_row = (width / 2.0) as usize;
        for row in 0..10 {
            for k in 0..per_row {
                let off = if row % 2 == 1 && per_row > 1 {
                    0.3
                } else {
                    0.0
                };
                w.add_disc(
                    1.0 + 2.0 * k as f64 + off,
                    1.0 + 2.05 * row as f64,
                    1.0,
                    1.0,
                )
                .unwrap();
            }
        }
        let top = w.discs.y.iter().cloned().fold(0.0, f64::max) + 1.0;
        w.walls[1].position = top;
        let crit = StaticCriteria::scaled(sigma * 2.0, 1.0, 1.0);
        let rep = w.run_until_static(&crit, 100_000).unwrap();
        assert!(
            rep.reached_static,
            "width {width}: not static after {} steps",
            rep.steps
        );
        let fb = w.wall_forces(0).normal_force;
        let ft = w.wall_forces(1).normal_force;
        let load = sigma * width;
        assert!(
            (fb - load).abs() < 1e-3 * load,
            "width {width}: bottom {fb} vs σL {load}"
        );
        assert!(
            (ft - load).abs() < 1e-3 * load,
            "width {width}: piston {ft} vs σL {load}"
        );
        let worst = w.contacts().iter().map(|c| -c.gap).fold(0.0, f64::max);
        assert!(worst < 1e-4, "width {width}: overlap {worst}");
    }
}

/// The twin's view: kinematic side plates driven between steps; per-wall force and moment agree
/// with the per-contact forces, and the plates see the load.
#[test]
fn kinematic_walls_report_forces_and_moments() {
    use biax_dem::generators::BallisticDeposition;
    let c = BallisticDeposition {
        count: 150,
        width: 16.0,
        radius: 1.0,
        capture_radius: 2.0,
        seed: 9,
    }
    .generate()
    .unwrap();
    let mut cfg = c.clone();
    cfg.x_min -= 1.0;
    cfg.width += 2.0;
    cfg.sides = biax_dem::generators::Sides::Walls;
    let mut w = cfg
        .to_world(
            law(0.3, 0.1, 1.0, 0.01),
            WallLaw::default(),
            solver(0.01),
            vec![],
        )
        .unwrap();
    let left = w.wall_on(Side::Left).unwrap();
    let right = w.wall_on(Side::Right).unwrap();
    // Fixed walls cannot be driven.
    assert!(w.set_wall_velocity(left, 0.1).is_err());
    w.walls[left].kind = biax_dem::WallKind::Kinematic;
    w.walls[right].kind = biax_dem::WallKind::Kinematic;
    let mut max_force: f64 = 0.0;
    for k in 0..2200 {
        let v = if k < 2000 { 0.1 } else { 0.0 };
        w.set_wall_velocity(left, v).unwrap();
        w.set_wall_velocity(right, -v).unwrap();
        w.step().unwrap();
        for wall in [left, right] {
            let f = w.wall_forces(wall);
            let p = [3.0, 7.0];
            let from_contacts: f64 = w
                .wall_contact_forces()
                .iter()
                .filter(|c| c.wall == wall)
                .map(|c| {
                    (c.point[0] - p[0]) * c.force[1] - (c.point[1] - p[1]) * c.force[0] + c.torque
                })
                .sum();
            assert!((f.moment_about(p) - from_contacts).abs() < 1e-9 * (1.0 + from_contacts.abs()));
            max_force = max_force.max(f.normal_force);
        }
    }
    let width = w.box_width().unwrap();
    assert!(
        (width - (18.0 - 2.0 * 2000.0 * 0.1 * 0.01)).abs() < 1e-9,
        "width {width}"
    );
    assert!(max_force > 0.0, "the plates never felt the packing");
    // Position-driven plates reach the commanded position after one step.
    let target = w.walls[left].position + 1e-3;
    w.set_wall_target_position(left, target).unwrap();
    w.step().unwrap();
    assert!((w.walls[left].position - target).abs() < 1e-12);
    // Frictionless walls: no tangential force.
    assert!(w.wall_forces(left).tangential_force.abs() < 1e-12);
}
