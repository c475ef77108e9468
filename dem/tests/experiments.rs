//! Determinism, save/restart, the scaling test, S5, and the qualitative P2/P3/P4 of DEM.md.

#![allow(clippy::field_reassign_with_default)]

use biax_dem::experiment::{
    CompactionParams, SweepMode, compact, compact_world, compaction_world, sweep,
};
use biax_dem::generators::{BallisticDeposition, Configuration, Precompaction, Sides};
use biax_dem::{ContactLaw, World};

fn deposit(count: usize, width: f64, capture: f64, seed: u64) -> Configuration {
    BallisticDeposition {
        count,
        width,
        radius: 1.0,
        capture_radius: capture,
        seed,
    }
    .generate()
    .unwrap()
}

fn run_steps(w: &mut World, n: usize) {
    for _ in 0..n {
        w.step().unwrap();
    }
}

/// The settings the golden hashes were recorded with (the compaction's defaults until
/// issue 18 made them converged ones): pinned, so the hashes keep guarding the same bits.
fn golden_params() -> CompactionParams {
    let mut p = CompactionParams::default();
    p.solver.max_iterations = 100;
    p.solver.convergence = biax_dem::Convergence::default();
    p
}

fn parallel_world() -> World {
    let c = deposit(240, 24.0, 2.5, 5);
    let mut p = golden_params();
    p.solver.strips = 4;
    compaction_world(&c, 2.0, &p).unwrap()
}

/// The golden hash of 300 steps of the parallel-split world below. It changes only when the
/// physics or the solver order changes on purpose; update it then (the test prints the new one).
/// Recorded on x86-64 Linux; the arithmetic is IEEE-754 only (no fused multiply-add, no
/// platform maths in the step), so it should hold on any target with the same Rust floats.
const GOLDEN: &str = "08abf11b9c9cee9c4036d9bbec456021ed0aea0e1c89f70cfb577701e9e5e087";

#[test]
fn determinism_same_seed_same_bits_on_any_thread_count() {
    let mut hashes = Vec::new();
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let h = pool.install(|| {
            let mut w = parallel_world();
            // Every step on the team (the adaptive default may step alone on a busy machine).
            w.set_always_team(true);
            run_steps(&mut w, 300);
            assert!(w.last_stats().pair_contacts > 100);
            assert_eq!(w.last_stats().threads, threads.min(4));
            let team = if threads > 1 { 300 } else { 0 };
            assert_eq!(w.totals().team_steps, team);
            w.state_hash()
        });
        hashes.push(h);
    }
    println!("golden hash: {}", hashes[0]);
    assert!(hashes.iter().all(|h| h == &hashes[0]), "{hashes:?}");
    assert_eq!(hashes[0], GOLDEN, "golden hash changed");
    // A different seed gives a different (shuffled) history.
    let mut w = parallel_world();
    w.solver.seed = 99;
    run_steps(&mut w, 300);
    assert_ne!(w.state_hash(), hashes[0]);
}

/// The golden hash of the same world on one strip (the plain serial sweep the twin uses). It
/// was recorded before the parallel sweep became a team of threads and must not move with it.
const GOLDEN_SERIAL: &str = "a6a07bb1b18300ccb13912b81e4e108eac11ebb27d5e694a8f40fc516c9b1cca";

#[test]
fn determinism_one_strip_is_the_serial_sweep() {
    let c = deposit(240, 24.0, 2.5, 5);
    let p = golden_params();
    assert_eq!(p.solver.strips, 1);
    let mut w = compaction_world(&c, 2.0, &p).unwrap();
    run_steps(&mut w, 300);
    println!("serial golden hash: {}", w.state_hash());
    assert_eq!(w.state_hash(), GOLDEN_SERIAL, "serial golden hash changed");
}

#[test]
fn save_and_restart_continues_bit_identically() {
    let mut a = parallel_world();
    run_steps(&mut a, 150);
    let text = a.to_json().unwrap();
    let mut b = World::from_json(&text).unwrap();
    assert_eq!(a, b);
    run_steps(&mut a, 150);
    run_steps(&mut b, 150);
    assert_eq!(a.state_hash(), b.state_hash());
    assert_eq!(a.wall_forces(1), b.wall_forces(1));
}

/// Varying F_C at fixed σ and σ at fixed F_C gives the same ε at the same x. (The chosen x are
/// powers of 4, so the rescaled runs are exact in floating point and must agree to the bit; any
/// hidden absolute scale in the code would break that.)
#[test]
fn scaling_depends_on_x_only() {
    let c = deposit(150, 16.0, 2.5, 2);
    for &x in &[16.0, 0.25] {
        let mut pa = CompactionParams::default();
        pa.contact_law = ContactLaw {
            cohesion_force: 1.0,
            ..Default::default()
        };
        let (a, _) = compact(&c, 1.0 / x, &pa).unwrap();
        let mut pb = pa;
        pb.contact_law.cohesion_force = x;
        let (b, _) = compact(&c, 1.0, &pb).unwrap();
        println!("x = {x}: ε {} vs {}", a.porosity, b.porosity);
        assert!((a.x - b.x).abs() < 1e-12);
        assert!(
            (a.porosity - b.porosity).abs() < 0.005,
            "x = {x}: {} vs {}",
            a.porosity,
            b.porosity
        );
        assert!(a.reached_static && b.reached_static);
    }
}

fn eps(c: &Configuration, x: f64, p: &CompactionParams) -> f64 {
    let (r, _) = compact(c, p.contact_law.cohesion_force / x, p).unwrap();
    assert!(
        r.reached_static,
        "x = {x}: not static after {} steps",
        r.steps
    );
    r.porosity
}

/// S5: ε(x) does not depend on it_max, Δt or the piston mass. In the memory regime (large x) the
/// check is strict (< 0.005). In the collapse regime a few-hundred-disc sample differs by ~0.01
/// from one shuffle seed to the next, so there the means over seeds are compared with 0.02 (the
/// README gives the large-system figures).
#[test]
fn s5_quasi_static_results_do_not_depend_on_numerics() {
    let c = deposit(240, 20.0, 2.5, 11);
    let base = CompactionParams::default();
    let mut it2 = base;
    it2.solver.max_iterations *= 2;
    let mut dt2 = base;
    dt2.time_step_factor /= 2.0;
    let mut m4 = base;
    m4.piston_mass_per_width *= 4.0;
    let e0 = eps(&c, 1000.0, &base);
    for (name, p) in [("it_max x2", it2), ("dt / 2", dt2), ("piston mass x4", m4)] {
        let e = eps(&c, 1000.0, &p);
        println!("x = 1000, {name}: ε {e:.4} vs {e0:.4}");
        assert!((e - e0).abs() < 0.005, "x = 1000, {name}: {e} vs {e0}");
    }
    let mean = |p: &CompactionParams| -> f64 {
        (1..=2u64)
            .map(|s| {
                let mut q = *p;
                q.solver.seed = s;
                eps(&c, 1.0, &q)
            })
            .sum::<f64>()
            / 2.0
    };
    let m0 = mean(&base);
    for (name, p) in [("it_max x2", it2), ("piston mass x4", m4)] {
        let m = mean(&p);
        println!("x = 1, {name}: mean ε {m:.4} vs {m0:.4}");
        assert!((m - m0).abs() < 0.02, "x = 1, {name}: {m} vs {m0}");
    }
}

/// P2/P3/P4: at large x the deposits keep their ordering and the precompacted one is denser; at
/// small x their spread has shrunk to a small fraction of the as-built one.
#[test]
fn p2_p3_p4_memory_at_weak_load_and_loss_at_strong_load() {
    let p = CompactionParams::default();
    let loose = deposit(300, 24.0, 2.5, 4);
    let configs = [
        ("r_capt 2", deposit(300, 24.0, 2.0, 4)),
        ("r_capt 2.5", loose.clone()),
        ("r_capt 4", deposit(300, 24.0, 4.0, 4)),
    ];
    // Periodic after the squeeze: a 18-radius-wide box between frictionless walls would add a
    // wall layer worth ~0.02 of porosity, a finite-size effect, not memory.
    let pre = Precompaction {
        wall_speed: 0.1,
        sides_after: Sides::Periodic,
        ..Default::default()
    }
    .run(&loose)
    .unwrap()
    .0;
    let mut large = Vec::new();
    let mut small = Vec::new();
    let mut initial = Vec::new();
    for (name, c) in configs
        .iter()
        .chain(std::iter::once(&("precompacted", pre.clone())))
    {
        let (a, b) = (eps(c, 1000.0, &p), eps(c, 0.01, &p));
        println!(
            "{name}: ε(1000) = {a:.4}, ε(0.01) = {b:.4}, initial {:.4}",
            1.0 - c.box_solid_fraction()
        );
        large.push(a);
        small.push(b);
        initial.push(1.0 - c.box_solid_fraction());
    }
    assert!(
        large[0] < large[1] && large[1] < large[2],
        "ordering lost at x = 1000: {large:?}"
    );
    assert!(
        large[3] < large[1] - 0.05,
        "precompacted not denser at x = 1000: {large:?}"
    );
    // Memory lost at x = 0.01: the deposits' spread of ε shrinks below 15 % of the as-built
    // one (measured with the converged solver: 0.221 as built, 0.022 at x = 0.01, where the
    // loosest deposit ends densest by a hair, a few-hundred-disc sample's scatter).
    let spread = |e: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = e.fold((1.0f64, 0.0f64), |(l, h), e| (l.min(e), h.max(e)));
        hi - lo
    };
    let built = spread(&mut initial.iter().copied());
    let compacted = spread(&mut small.iter().copied());
    assert!(
        compacted < 0.15 * built && compacted < 0.03,
        "memory not lost at x = 0.01: spread {compacted:.4} (as built {built:.4}): {small:?}"
    );
}

#[test]
fn ramp_and_independent_sweeps_and_the_svg() {
    let c = deposit(120, 14.0, 2.0, 8);
    let p = CompactionParams::default();
    let xs = [100.0, 1.0];
    let ind = sweep(&c, &xs, SweepMode::Independent, &p, &|_| {}).unwrap();
    let ramp = sweep(&c, &xs, SweepMode::Ramp, &p, &|_| {}).unwrap();
    assert_eq!(ind.len(), 2);
    assert_eq!(ramp.len(), 2);
    assert!(ind[1].porosity < ind[0].porosity, "{ind:?}");
    assert!(ramp[1].porosity < ramp[0].porosity, "{ramp:?}");
    // The first ramp stage is an independent run.
    assert_eq!(ramp[0].porosity, ind[0].porosity);
    // The sweep's SVG is drawn by biax's figures now (biax-dem has no plotting): the check
    // moved to `sweep_figure_is_drawn_like_the_analysis_figures` in src/analysis/figures.
    let mut w = compaction_world(&c, 1.0, &p).unwrap();
    let r = compact_world(&mut w, 1.0, &p).unwrap();
    assert!(r.reached_static);
    // S4 again, on a random packing: the floor carries the piston load σ L.
    let f = w.wall_forces(0).normal_force;
    assert!(
        (f - 14.0).abs() < 1e-3 * 14.0,
        "floor force {f} vs σ L = 14"
    ); // The contact stress tensor of the static packing: σ_yy = σ, symmetric.
    let st = biax_dem::measure::stress_tensor(&w).unwrap();
    println!("stress tensor {st:?}");
    assert!(
        (st[1][1] - 1.0).abs() < 0.01,
        "σ_yy = {} vs σ = 1",
        st[1][1]
    );
    assert!((st[0][1] - st[1][0]).abs() < 0.01, "asymmetric {st:?}");
    let cs = biax_dem::measure::contact_stats(&w);
    assert!(cs.coordination > 2.5 && cs.coordination < 4.5, "{cs:?}");
}

/// P1: deposits of different system sizes (the same capture radius, so the same initial
/// density; 4× the discs in a box twice as wide) give the same porosity against x = F_C/(σ r),
/// within 0.02, in the collapse and the dense limit. (Measured with the converged defaults:
/// 0.012 and 0.016 at x = 10 and 0.1 for 300 and 1200 discs; 0.013 at x = 1000, left out here
/// because its 1200-disc run alone takes two minutes of the suite and the memory regime is
/// P2/P3's.)
#[test]
fn p1_system_sizes_collapse_against_x() {
    let p = CompactionParams::default();
    let small = deposit(300, 24.0, 2.5, 4);
    let large = deposit(1200, 48.0, 2.5, 4);
    for x in [10.0, 0.1] {
        let (a, b) = (eps(&small, x, &p), eps(&large, x, &p));
        println!("x = {x}: ε {a:.4} (300 discs) vs {b:.4} (1200 discs)");
        assert!((a - b).abs() < 0.02, "x = {x}: {a} vs {b}");
    }
}
