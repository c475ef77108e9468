//! The 3D compaction experiment (DEM.md sections 7 and 9) on small sphere deposits: lateral
//! precompaction in x, y or both, the scaling test ε = f(x₃), rolling and torsion friction, a
//! mini S5, and the independent and ramp sweeps with their CSV rows. Every run prints its time.

#![allow(clippy::field_reassign_with_default)]

use std::time::Instant;

use biax_dem::SolverParams;
use biax_dem::experiment::SweepMode;
use biax_dem::generators::Sides;
use biax_dem::sphere::experiment::{
    CSV_HEADER, SphereCompactionParams, SphereCompactionResult, compact, csv_rows, stress_of, sweep,
};
use biax_dem::sphere::generators::{SphereConfiguration, SpherePrecompaction, Squeeze};
use biax_dem::sphere::{SphereLaw, SphereWallLaw};

mod sphere_common;
use sphere_common::deposit;

/// One compaction of `c` at σ, which must end static; prints ε and the time.
fn run(
    c: &SphereConfiguration,
    stress: f64,
    p: &SphereCompactionParams,
    what: &str,
) -> SphereCompactionResult {
    let t = Instant::now();
    let (r, _) = compact(c, stress, p).unwrap();
    println!(
        "{what}: x₃ = {:.4}, ε = {:.4}, {} steps, {:.1} sweeps/step, capped {:.3} ({:.1} s)",
        r.x,
        r.porosity,
        r.steps,
        r.mean_iterations,
        r.capped_fraction,
        t.elapsed().as_secs_f64()
    );
    assert!(
        r.reached_static,
        "{what}: not static after {} steps (ε {})",
        r.steps, r.porosity
    );
    r
}

/// ε at x₃ with `p`'s F_C.
fn eps(c: &SphereConfiguration, x3: f64, p: &SphereCompactionParams, what: &str) -> f64 {
    run(c, stress_of(c, x3, p), p, what).porosity
}

/// Squeezing x, y or both to 75 % of the walled extent (the period plus one radius on each
/// side): the squeezed extents are 0.75 of it, the other one is unchanged, the packing is
/// denser, valid and at rest. With `sides_after` periodic (here for `Both`) the squeezed box
/// becomes the period.
#[test]
fn precompaction_squeezes_x_y_or_both_to_75_percent() {
    let c = deposit(120, 8.0, 2.5, 1);
    let phi0 = c.box_solid_fraction();
    let walled = [c.lx + 2.0, c.ly + 2.0];
    for (squeeze, axes, after) in [
        (Squeeze::X, [true, false], Sides::Walls),
        (Squeeze::Y, [false, true], Sides::Walls),
        (Squeeze::Both, [true, true], Sides::Periodic),
    ] {
        let t = Instant::now();
        let p = SpherePrecompaction {
            squeeze,
            sides_after: after,
            ..Default::default()
        };
        let (out, rep) = p.run(&c).unwrap();
        let phi1 = out.box_solid_fraction();
        println!(
            "{squeeze:?} ({after:?} after): extents {:?} -> {:?}, {} + {} steps, static {}, \
             φ {phi0:.4} -> {phi1:.4} ({:.1} s)",
            rep.extents[0],
            rep.extents[1],
            rep.squeeze_steps,
            rep.relax_steps,
            rep.reached_static,
            t.elapsed().as_secs_f64()
        );
        out.validate().unwrap();
        assert!(rep.reached_static, "{squeeze:?}: {rep:?}");
        assert_eq!(out.len(), c.len());
        let got = [out.lx, out.ly];
        let sides = [out.sides_x, out.sides_y];
        let mins = [out.x_min, out.y_min];
        for a in 0..2 {
            if axes[a] {
                assert_eq!(rep.extents[0][a], walled[a], "{squeeze:?}: {rep:?}");
                assert!(
                    (got[a] - 0.75 * walled[a]).abs() < 1e-6,
                    "{squeeze:?}, axis {a}: extent {} vs {}",
                    got[a],
                    0.75 * walled[a]
                );
                assert_eq!(sides[a], after, "{squeeze:?}, axis {a}");
                // The walls moved in symmetrically from one radius outside the period.
                let lo = -1.0 + 0.125 * walled[a];
                assert!((mins[a] - lo).abs() < 1e-6, "{squeeze:?}: {mins:?}");
            } else {
                assert_eq!(got[a], [c.lx, c.ly][a], "{squeeze:?}, axis {a}");
                assert_eq!(mins[a], 0.0);
                assert_eq!(sides[a], Sides::Periodic);
            }
            assert_eq!(rep.extents[1][a], got[a]);
        }
        assert!(phi1 > phi0, "{squeeze:?}: not denser: φ {phi0} -> {phi1}");
        // It builds a world: a floor plus the walls of the walled axes only.
        let w = out
            .to_world(
                SphereLaw::default(),
                SphereWallLaw::default(),
                SolverParams::default(),
                vec![],
            )
            .unwrap();
        let walled_axes = sides.iter().filter(|&&s| s == Sides::Walls).count();
        assert_eq!(w.walls.len(), 1 + 2 * walled_axes);
        assert_eq!(w.periodic.axis(0).is_some(), sides[0] == Sides::Periodic);
        assert_eq!(w.periodic.axis(1).is_some(), sides[1] == Sides::Periodic);
    }
}

/// Varying F_C at fixed σ and σ at fixed F_C gives the same ε at the same x₃ = F_C / (σ r²).
/// (Powers of 4: every rescaling is by a power of 2, exact in floating point.)
#[test]
fn scaling_depends_on_x3_only() {
    let c = deposit(150, 7.0, 2.5, 2);
    for &x in &[16.0, 0.25] {
        let mut pa = SphereCompactionParams::default();
        pa.law.cohesion_force = 1.0;
        let a = run(&c, 1.0 / x, &pa, &format!("F_C = 1, σ = 1/{x}"));
        let mut pb = pa;
        pb.law.cohesion_force = x;
        let b = run(&c, 1.0, &pb, &format!("F_C = {x}, σ = 1"));
        println!(
            "x₃ = {x}: ε {} vs {} (difference {:.2e}, same steps: {})",
            a.porosity,
            b.porosity,
            a.porosity - b.porosity,
            a.steps == b.steps
        );
        assert!((a.x - x).abs() < 1e-12 && (a.x - b.x).abs() < 1e-12);
        assert!(
            (a.porosity - b.porosity).abs() < 0.005,
            "x₃ = {x}: {} vs {}",
            a.porosity,
            b.porosity
        );
    }
}

/// Rolling and torsion friction each raise the porosity (Bartels et al. 2005, qualitatively;
/// DEM.md section 9), on one deposit against the law without either (μ_r = μ_t = 0):
/// μ_r = 0.1 at x₃ = 1, μ_t = 0.1 at x₃ = 16.
///
/// Measured on this deposit (150 spheres, 7 × 7, r_capt 2.5, seed 1) over the solver's shuffle
/// seeds 1, 2, 3: at x₃ = 1, ε = 0.4149, 0.4264, 0.4233 without either (a seed scatter of
/// 0.0115) and 0.4463, 0.4450, 0.4512 with rolling friction (+0.019 to +0.031 seed by seed);
/// with torsion friction 0.4279, 0.4477, 0.4464: +0.013 to +0.023, no wider than its own seed
/// scatter (0.020), so torsion is not asserted at x₃ = 1. At x₃ = 16 (seeds 1, 2): 0.4739,
/// 0.4745 without either, 0.4996, 0.4980 with torsion friction (+0.024, +0.026, a scatter of
/// 0.002). Rolling friction alone is not run at x₃ = 16: there a sphere held by one touching
/// contact spins freely about its normal when μ_t = 0 (nothing dissipates that spin), and the
/// packing never counts as static. The margin, 0.012, is the widest seed scatter measured.
#[test]
fn rolling_and_torsion_friction_each_raise_the_porosity() {
    let c = deposit(150, 7.0, 2.5, 1);
    let law = |rolling_friction: f64, torsion_friction: f64| {
        let mut p = SphereCompactionParams::default();
        p.law.rolling_friction = rolling_friction;
        p.law.torsion_friction = torsion_friction;
        p
    };
    let none = law(0.0, 0.0);
    for (x, name, p) in [
        (1.0, "rolling 0.1", law(0.1, 0.0)),
        (16.0, "torsion 0.1", law(0.0, 0.1)),
    ] {
        let e0 = eps(
            &c,
            x,
            &none,
            &format!("x₃ = {x}, no rolling or torsion friction"),
        );
        let e = eps(&c, x, &p, &format!("x₃ = {x}, {name}"));
        println!(
            "x₃ = {x}: {name} ε {e:.4} vs {e0:.4} without ({:+.4})",
            e - e0
        );
        assert!(
            e > e0 + 0.012,
            "x₃ = {x}, {name}: ε {e} not above {e0} + 0.012"
        );
    }
}

/// S5 in 3D in the memory regime, x₃ = 1000 (ε ≈ 0.805; at x₃ = 100 this 150-sphere deposit
/// scatters by 0.011 over shuffle seeds, wider than the bound): doubling it_max or halving Δt
/// moves ε by less than 0.005 (measured +0.0000 and +0.0007; seeds 1–3 give 0.8050, 0.8049,
/// 0.8051).
///
/// The piston mass × 4 does NOT pass S5 here: it moves ε by −0.0096 (seeds 1 and 2 alike),
/// and at x₃ = 100 by −0.010 on this deposit (mean of three seeds) and by +0.007 and +0.008 on
/// deposit seed 1: a heavier piston carries more momentum into each top sphere it lands on. It
/// is printed and held to 0.02 only, so that a change of it shows; not as S5.
#[test]
fn s5_quasi_static_results_do_not_depend_on_numerics() {
    let c = deposit(150, 7.0, 2.5, 3);
    let x = 1000.0;
    let base = SphereCompactionParams::default();
    let mut it2 = base;
    it2.solver.max_iterations *= 2;
    let mut dt2 = base;
    dt2.time_step_factor /= 2.0;
    let mut m4 = base;
    m4.piston_mass_per_area *= 4.0;
    let e0 = eps(&c, x, &base, "x₃ = 1000, defaults");
    for (name, p) in [("it_max x2", it2), ("dt / 2", dt2)] {
        let e = eps(&c, x, &p, &format!("x₃ = 1000, {name}"));
        println!("x₃ = 1000, {name}: ε {e:.4} vs {e0:.4} ({:+.4})", e - e0);
        assert!((e - e0).abs() < 0.005, "x₃ = 1000, {name}: {e} vs {e0}");
    }
    let e = eps(&c, x, &m4, "x₃ = 1000, piston mass x4");
    println!(
        "x₃ = 1000, piston mass x4: ε {e:.4} vs {e0:.4} ({:+.4}; S5 asks < 0.005)",
        e - e0
    );
    assert!(
        (e - e0).abs() < 0.02,
        "x₃ = 1000, piston mass x4: {e} vs {e0}"
    );
}

/// Independent runs and a ramp over three x₃: all static, ε non-increasing as x₃ decreases,
/// the ramp's first stage is the independent run, and one CSV row per point with the header's
/// columns. They do not agree beyond the first point, and that is not asserted: measured ε
/// 0.7225, 0.5526, 0.4784 independent and 0.7225, 0.5761, 0.5419 by the ramp at x₃ = 100, 10,
/// 1 (the ramp stays looser by 0.024 and 0.064; its x₃ = 1 stage stops 41 % of its steps at
/// the iteration cap).
#[test]
fn independent_and_ramp_sweeps_and_their_csv_rows() {
    let c = deposit(120, 7.0, 2.0, 8);
    let p = SphereCompactionParams::default();
    let xs = [100.0, 10.0, 1.0];
    let columns = CSV_HEADER.split(',').count();
    let mut all = Vec::new();
    for mode in [SweepMode::Independent, SweepMode::Ramp] {
        let t = Instant::now();
        let res = sweep(&c, &xs, mode, &p, &|_| {}).unwrap();
        println!("{mode:?} sweep ({:.1} s):", t.elapsed().as_secs_f64());
        assert_eq!(res.len(), xs.len());
        for (r, &x) in res.iter().zip(&xs) {
            println!(
                "  x₃ = {:.1}: ε {:.4}, z {:.2}, {} steps, capped {:.3} ({:.1} s)",
                r.x, r.porosity, r.coordination, r.steps, r.capped_fraction, r.wall_time_s
            );
            assert!((r.x - x).abs() < 1e-9 * x, "{mode:?}: {} vs {x}", r.x);
            assert!(r.reached_static, "{mode:?}, x₃ = {x}: {r:?}");
        }
        for w in res.windows(2) {
            assert!(
                w[1].porosity <= w[0].porosity + 0.003,
                "{mode:?}: ε rose from {} at x₃ = {} to {} at x₃ = {}",
                w[0].porosity,
                w[0].x,
                w[1].porosity,
                w[1].x
            );
        }
        let name = format!("{mode:?}").to_lowercase();
        let rows = csv_rows(&name, &res);
        let lines: Vec<&str> = rows.lines().collect();
        assert_eq!(lines.len(), xs.len(), "{rows}");
        for (line, r) in lines.iter().zip(&res) {
            let fields: Vec<&str> = line.split(',').collect();
            assert_eq!(fields.len(), columns, "{line}");
            assert_eq!(fields[0], name);
            let porosity: f64 = fields[4].parse().unwrap();
            assert!((porosity - r.porosity).abs() < 1e-6, "{line}");
            assert_eq!(fields[14], r.reached_static.to_string());
        }
        all.push(res);
    }
    // The ramp starts with the independent run at the largest x₃.
    assert_eq!(all[1][0].porosity, all[0][0].porosity);
    for k in 1..xs.len() {
        println!(
            "x₃ = {}: independent ε {:.4}, ramp {:.4} ({:+.4})",
            xs[k],
            all[0][k].porosity,
            all[1][k].porosity,
            all[1][k].porosity - all[0][k].porosity
        );
    }
}
