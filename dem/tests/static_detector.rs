//! The static detector with a converged solver (issue 18): a disc held only by cohesion at a
//! distance, between two neighbours that each pull with F_C, oscillates undamped (perfectly
//! inelastic contacts dissipate only on impact); it carries no load and moves no porosity, so it
//! must not keep the packing from counting as static.

#![allow(clippy::field_reassign_with_default)]

use biax_dem::experiment::{CompactionParams, compact};
use biax_dem::generators::BallisticDeposition;
use biax_dem::measure::touching_kinetic_energy_per_disc;

/// Regression: this compaction (240 discs, x = 1, it_max 2000, shuffle seed 2) hit the
/// 200 000-step budget with one disc rattling between discs 172 and 180; it now ends static
/// within a few thousand steps, its rattler still moving.
#[test]
fn issue18_a_disc_rattling_in_a_cohesive_well_does_not_keep_a_packing_from_being_static() {
    let c = BallisticDeposition {
        count: 240,
        width: 20.0,
        radius: 1.0,
        capture_radius: 2.5,
        seed: 11,
    }
    .generate()
    .unwrap();
    let mut p = CompactionParams::default();
    p.solver.max_iterations = 2000;
    p.solver.seed = 2;
    p.max_steps = 20_000;
    let (r, w) = compact(&c, 1.0, &p).unwrap();
    assert!(r.reached_static, "not static after {} steps", r.steps);
    let n = w.discs.len() as f64;
    let criteria = p.criteria(1.0, 1.0);
    let all = w.kinetic_energy() / n;
    let touching = touching_kinetic_energy_per_disc(&w);
    println!(
        "KE per disc: {all:.3e} (all), {touching:.3e} (touching); {} steps",
        r.steps
    );
    // The rattler is what the old criterion saw: the whole packing's mean is above the
    // threshold, that of the discs that touch something below.
    assert!(
        all >= criteria.kinetic_energy_per_disc,
        "{all} (no rattler left?)"
    );
    assert!(touching < criteria.kinetic_energy_per_disc, "{touching}");
}
