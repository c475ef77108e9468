//! The unit checks S1–S3 of DEM.md section 8 in 3D, and the parameter errors of the sphere core.

use biax_dem::sphere::{Face, Periodicity, SphereLaw, SphereWall, SphereWallLaw, SphereWorld};
use biax_dem::{Convergence, DemError, SolverParams};

fn law(fc: f64, dc: f64) -> SphereLaw {
    SphereLaw {
        friction: 0.3,
        rolling_friction: 0.1,
        torsion_friction: 0.1,
        cohesion_force: fc,
        cohesion_range: dc,
        ..Default::default()
    }
}

/// A tight solver: the wall block (W_tr ≠ 0) converges geometrically over the sweeps, so the
/// stick tests ask for a small relative impulse change.
fn solver(dt: f64) -> SolverParams {
    SolverParams {
        time_step: dt,
        max_iterations: 500,
        convergence: Convergence {
            impulse_tolerance: 1e-11,
            ..Default::default()
        },
        ..Default::default()
    }
}

fn gap01(w: &SphereWorld) -> f64 {
    let s = &w.spheres;
    let d: f64 = (0..3)
        .map(|k| (s.centre(1)[k] - s.centre(0)[k]).powi(2))
        .sum();
    d.sqrt() - s.radius[0] - s.radius[1]
}

/// S1: a pair pulled apart by F along an oblique axis stays closed for F < F_C, opens for
/// F > F_C, and the work done by cohesion while opening equals F_C d_c.
#[test]
fn s1_cohesive_pair_opens_only_above_fc_and_costs_fc_dc() {
    let (fc, dc) = (1.0, 0.01);
    let axis = [2.0f64 / 3.0, -1.0 / 3.0, 2.0 / 3.0];
    for &(f, opens) in &[(0.9, false), (0.99, false), (1.05, true), (2.0, true)] {
        let mut w = SphereWorld::new(
            Periodicity::default(),
            vec![],
            law(fc, dc),
            SphereWallLaw::default(),
            solver(1e-3),
        )
        .unwrap();
        w.add_sphere([0.0; 3], 1.0, 1.0).unwrap();
        w.add_sphere(axis.map(|a| 2.0 * a), 1.0, 1.0).unwrap();
        w.spheres.force[0] = axis.map(|a| -f * a);
        w.spheres.force[1] = axis.map(|a| f * a);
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
            let work = f * gap01(&w) - w.kinetic_energy();
            let rel = (work - fc * dc).abs() / (fc * dc);
            assert!(
                rel < 0.05,
                "F = {f}: cohesion work {work} vs F_C d_c = {}",
                fc * dc
            );
        }
    }
}

fn sphere_on_floor(mu: f64, mu_r: f64, mu_t: f64, fc: f64) -> SphereWorld {
    let wl = SphereWallLaw {
        friction: mu,
        rolling_friction: mu_r,
        torsion_friction: mu_t,
        cohesive: true,
    };
    let mut w = SphereWorld::new(
        Periodicity::default(),
        vec![SphereWall::fixed(Face::Bottom, 0.0)],
        law(fc, 0.01),
        wl,
        solver(1e-3),
    )
    .unwrap();
    w.add_sphere([0.0, 0.0, 1.0], 1.0, 1.0).unwrap();
    w
}

/// S2: a sphere on a plane under N and Q (in an oblique horizontal direction) sticks iff
/// Q ≤ μ (N + F_C) (rolling blocked by a large μ_r); sliding goes along Q.
#[test]
fn s2_coulomb_bound_includes_cohesion() {
    let (mu, n, fc) = (0.3, 1.0, 1.0);
    let bound = mu * (n + fc);
    let dir = [0.6f64, -0.8, 0.0];
    for &(q, sticks) in &[
        (0.9 * bound, true),
        (0.99 * bound, true),
        (1.02 * bound, false),
        (1.5 * bound, false),
    ] {
        let mut w = sphere_on_floor(mu, 100.0, 0.0, fc);
        w.spheres.force[0] = [q * dir[0], q * dir[1], -n];
        for _ in 0..1000 {
            w.step().unwrap();
        }
        let (x, y) = (w.spheres.x[0], w.spheres.y[0]);
        let moved = x.hypot(y);
        if sticks {
            assert!(moved < 1e-9, "Q = {q}: moved {moved}");
            let f = w.wall_forces(0);
            let ft = f.force[0].hypot(f.force[1]);
            assert!(
                (f.normal_force - n).abs() < 1e-6 && (ft - q).abs() < 1e-6,
                "Q = {q}: {f:?}"
            );
        } else {
            // Sliding: acceleration (Q − μ(N + F_C)) / m over t = 1, along Q.
            let expect = 0.5 * (q - bound);
            assert!(
                moved > 0.5 * expect && moved < 2.0 * expect,
                "Q = {q}: moved {moved}, expected ≈ {expect}"
            );
            assert!((x / moved - dir[0]).abs() < 1e-6 && (y / moved - dir[1]).abs() < 1e-6);
        }
        assert!(w.spheres.z[0] > 1.0 - 1e-6, "sphere sank into the floor");
    }
}

/// Integral of |ω| over `steps` steps (radian): how far the sphere turned.
fn turn(w: &mut SphereWorld, steps: usize) -> f64 {
    let mut turned = 0.0;
    for _ in 0..steps {
        w.step().unwrap();
        let o = w.spheres.omega[0];
        turned += (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt() * w.solver.time_step;
    }
    turned
}

/// S3: a sphere on a plane under a torque T about a horizontal axis does not roll iff
/// T ≤ μ_r r (N + F_C) (sliding blocked by a large μ).
#[test]
fn s3_rolling_bound_includes_cohesion() {
    let (mu_r, n, fc) = (0.1, 1.0, 1.0);
    let bound = mu_r * 1.0 * (n + fc);
    let axis = [0.28f64, 0.96, 0.0];
    for &(t, still) in &[
        (0.95 * bound, true),
        (1.05 * bound, false),
        (2.0 * bound, false),
    ] {
        let mut w = sphere_on_floor(10.0, mu_r, 0.0, fc);
        w.spheres.torque[0] = axis.map(|a| t * a);
        w.spheres.force[0] = [0.0, 0.0, -n];
        let turned = turn(&mut w, 1000);
        if still {
            assert!(turned < 1e-9, "T = {t}: turned {turned}");
        } else {
            assert!(turned > 1e-3, "T = {t}: turned only {turned}");
        }
    }
}

/// S3, torsion: a torque T about the normal does not twist the sphere iff T ≤ μ_t r (N + F_C).
#[test]
fn s3_torsion_bound_includes_cohesion() {
    let (mu_t, n, fc) = (0.05, 1.0, 1.0);
    let bound = mu_t * 1.0 * (n + fc);
    for &(t, still) in &[
        (0.95 * bound, true),
        (1.05 * bound, false),
        (2.0 * bound, false),
    ] {
        let mut w = sphere_on_floor(0.3, 0.1, mu_t, fc);
        w.spheres.torque[0] = [0.0, 0.0, t];
        w.spheres.force[0] = [0.0, 0.0, -n];
        let turned = turn(&mut w, 1000);
        if still {
            assert!(turned < 1e-9, "T = {t}: twisted {turned}");
        } else {
            // Free twisting: ω̇ = (T − bound) / I, I = 2/5.
            let expect = 0.5 * (t - bound) / 0.4;
            assert!(
                (turned - expect).abs() < 0.05 * expect,
                "T = {t}: twisted {turned}, expected {expect}"
            );
            let o = w.spheres.omega[0];
            assert!(
                o[0].abs() < 1e-9 && o[1].abs() < 1e-9,
                "twist tilted: {o:?}"
            );
        }
    }
}

fn invalid_name(e: DemError) -> &'static str {
    match e {
        DemError::InvalidParameter { name, .. } => name,
        other => panic!("expected InvalidParameter, got {other}"),
    }
}

/// Bad parameters give errors that name the parameter.
#[test]
fn bad_parameters_name_the_parameter() {
    let new = |law: SphereLaw, wl: SphereWallLaw, s: SolverParams, walls: Vec<SphereWall>| {
        SphereWorld::new(Periodicity::default(), walls, law, wl, s)
    };
    let d = || {
        (
            SphereLaw::default(),
            SphereWallLaw::default(),
            SolverParams::default(),
        )
    };
    let (l, wl, s) = d();
    let cases: Vec<(&str, biax_dem::Result<SphereWorld>)> = vec![
        (
            "sphere_law.friction",
            new(
                SphereLaw {
                    friction: -0.1,
                    ..l
                },
                wl,
                s,
                vec![],
            ),
        ),
        (
            "sphere_law.torsion_friction",
            new(
                SphereLaw {
                    torsion_friction: f64::NAN,
                    ..l
                },
                wl,
                s,
                vec![],
            ),
        ),
        (
            "sphere_law.cohesion_range",
            new(
                SphereLaw {
                    cohesion_range: -1.0,
                    ..l
                },
                wl,
                s,
                vec![],
            ),
        ),
        (
            "sphere_wall_law.rolling_friction",
            new(
                l,
                SphereWallLaw {
                    rolling_friction: -1.0,
                    ..wl
                },
                s,
                vec![],
            ),
        ),
        (
            "solver.time_step",
            new(
                l,
                wl,
                SolverParams {
                    time_step: 0.0,
                    ..s
                },
                vec![],
            ),
        ),
        (
            "solver.strips",
            new(l, wl, SolverParams { strips: 0, ..s }, vec![]),
        ),
        (
            "wall.piston.mass",
            new(l, wl, s, vec![SphereWall::piston(Face::Top, 5.0, 0.0, 1.0)]),
        ),
        (
            "wall.position",
            new(
                l,
                wl,
                s,
                vec![SphereWall::fixed(Face::Bottom, f64::INFINITY)],
            ),
        ),
    ];
    for (want, got) in cases {
        assert_eq!(invalid_name(got.unwrap_err()), want);
    }
    let mut w = new(l, wl, s, vec![]).unwrap();
    assert_eq!(
        invalid_name(w.add_sphere([0.0; 3], -1.0, 1.0).unwrap_err()),
        "sphere.radius"
    );
    assert_eq!(
        invalid_name(w.add_sphere([0.0; 3], 1.0, 0.0).unwrap_err()),
        "sphere.mass"
    );
    assert_eq!(
        invalid_name(w.add_sphere([0.0, f64::NAN, 0.0], 1.0, 1.0).unwrap_err()),
        "sphere.y"
    );
    // A period too short for the minimal image is refused at the step, by name.
    let mut p = SphereWorld::new(Periodicity::xy(3.0, 20.0), vec![], l, wl, s).unwrap();
    p.add_sphere([1.0, 1.0, 1.0], 1.0, 1.0).unwrap();
    assert_eq!(invalid_name(p.step().unwrap_err()), "periodic.x.length");
    // A periodic axis with walls on its faces is a configuration error.
    let e = SphereWorld::new(
        Periodicity::xy(10.0, 10.0),
        vec![SphereWall::fixed(Face::XMinus, 0.0)],
        l,
        wl,
        s,
    )
    .unwrap_err();
    assert!(e.to_string().contains("periodic.x"), "{e}");
    // A piston without the extents of its plane cannot compute its area.
    let mut q = new(l, wl, s, vec![SphereWall::piston(Face::Top, 5.0, 1.0, 1.0)]).unwrap();
    q.add_sphere([0.0, 0.0, 1.0], 1.0, 1.0).unwrap();
    let e = q.step().unwrap_err();
    assert!(e.to_string().contains("Top"), "{e}");
}

/// Gravity acts along −z; a kinematic plate's summed reaction is the plate force and its first
/// moment is what a load cell sees (about the origin and about any point).
#[test]
fn gravity_and_load_cell_moments() {
    let solver = SolverParams {
        gravity: 2.0,
        ..solver(1e-3)
    };
    let walls = vec![
        SphereWall::fixed(Face::Bottom, 0.0),
        SphereWall::kinematic(Face::XPlus, 6.0, 0.0),
    ];
    let mut w = SphereWorld::new(
        Periodicity::default(),
        walls,
        law(1.0, 0.01),
        SphereWallLaw::default(),
        solver,
    )
    .unwrap();
    w.add_sphere([5.0, 3.0, 1.0], 1.0, 1.5).unwrap();
    w.spheres.force[0] = [0.5, 0.0, 0.0]; // pushes into the side plate
    for _ in 0..200 {
        w.step().unwrap();
    }
    let floor = w.wall_forces(0);
    assert!((floor.normal_force - 3.0).abs() < 1e-9, "{floor:?}");
    let m = floor.moment_about_origin;
    // Force (0, 0, −3) at (5, 3, 0): moment (−3·3, 3·5, 0) = (−9, 15, 0).
    assert!(
        (m[0] + 9.0).abs() < 1e-6 && (m[1] - 15.0).abs() < 1e-6 && m[2].abs() < 1e-9,
        "{m:?}"
    );
    let about = floor.moment_about([5.0, 3.0, 0.0]);
    assert!(about.iter().all(|v| v.abs() < 1e-6), "{about:?}");
    let plate = w.wall_forces(1);
    assert!((plate.normal_force - 0.5).abs() < 1e-9, "{plate:?}");
    assert!((plate.force[0] - 0.5).abs() < 1e-9);
    // The plate's contact point is (6, 3, 1): force (0.5, 0, 0) there has moment (0, 0.5, −1.5).
    let mp = plate.moment_about_origin;
    assert!(
        mp[0].abs() < 1e-9 && (mp[1] - 0.5).abs() < 1e-6 && (mp[2] + 1.5).abs() < 1e-6,
        "{mp:?}"
    );
    assert!(w.spheres.x[0] > 5.0 - 1e-9 && w.spheres.z[0] > 1.0 - 1e-9);
    // Position-driven: the plate moves in by 0.01 in one step and pushes the sphere along.
    w.set_wall_target_position(1, 5.99).unwrap();
    w.step().unwrap();
    assert!(
        (w.walls[1].position - 5.99).abs() < 1e-12,
        "{:?}",
        w.walls[1]
    );
    assert!(
        (w.spheres.x[0] - 4.99).abs() < 1e-9,
        "x = {}",
        w.spheres.x[0]
    );
    assert!(
        w.set_wall_target_position(0, 1.0).is_err(),
        "the floor is fixed"
    );
}

/// The static test counts the kinetic energy of the spheres that touch something: a sphere
/// flying free (or a rattler held at a distance) carries no load and is left out, while a
/// moving sphere that touches the floor keeps the packing from counting as static.
#[test]
fn static_test_leaves_out_spheres_that_touch_nothing() {
    use biax_dem::measure::StaticCriteria;
    use biax_dem::sphere::touching_kinetic_energy_per_sphere;
    let build = |sliding: bool| {
        let mut w = SphereWorld::new(
            Periodicity::default(),
            vec![SphereWall::fixed(Face::Bottom, 0.0)],
            law(1.0, 0.01),
            SphereWallLaw::default(),
            solver(1e-2),
        )
        .unwrap();
        w.add_sphere([0.0, 0.0, 1.0], 1.0, 1.0).unwrap();
        w.spheres.force[0] = [0.0, 0.0, -1.0];
        // Frictionless floor: a sphere pressed on it slides on for ever if pushed once.
        w.spheres.v[0] = [if sliding { 0.01 } else { 0.0 }, 0.0, 0.0];
        w.add_sphere([10.0, 0.0, 5.0], 1.0, 1.0).unwrap();
        w.spheres.v[1] = [0.1, 0.0, 0.0];
        w
    };
    let crit = StaticCriteria::scaled(1.0, 1.0, 1.0);
    let mut free = build(false);
    let rep = free.run_until_static(&crit, 1000).unwrap();
    assert!(rep.reached_static, "{rep:?}");
    let n = free.spheres.len() as f64;
    assert!(free.kinetic_energy() / n > 1e3 * crit.kinetic_energy_per_disc);
    assert!(touching_kinetic_energy_per_sphere(&free) < 1e-20);
    let mut sliding = build(true);
    let rep = sliding.run_until_static(&crit, 1000).unwrap();
    assert!(
        !rep.reached_static,
        "a sliding sphere on the floor counted as static"
    );
    assert!(touching_kinetic_energy_per_sphere(&sliding) > crit.kinetic_energy_per_disc);
}
