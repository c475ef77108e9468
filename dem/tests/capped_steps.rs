//! The iteration cap as a safety net: every step that stops at the cap unconverged is
//! counted, by the world and by a compaction, so a run that is capped, not converged, says so.

#![allow(clippy::field_reassign_with_default)]

use biax_dem::experiment::{CompactionParams, compact, compaction_world};
use biax_dem::generators::BallisticDeposition;

fn deposit() -> biax_dem::generators::Configuration {
    BallisticDeposition {
        count: 120,
        width: 16.0,
        radius: 1.0,
        capture_radius: 2.5,
        seed: 3,
    }
    .generate()
    .unwrap()
}

#[test]
fn the_world_counts_each_step_that_stopped_at_the_cap() {
    let mut p = CompactionParams::default();
    p.solver.max_iterations = 4;
    let mut w = compaction_world(&deposit(), 1.0, &p).unwrap();
    let mut capped = 0;
    for _ in 0..300 {
        let s = w.step().unwrap();
        assert!(s.iterations <= 4);
        if !s.converged {
            assert_eq!(s.iterations, 4, "an unconverged step ran to the cap");
            capped += 1;
        }
    }
    assert!(
        capped > 100,
        "four sweeps converge a loaded packing too often: {capped}"
    );
    assert_eq!(w.totals().capped_steps, capped);
}

#[test]
fn a_compaction_reports_its_share_of_capped_steps() {
    let c = deposit();
    let mut tight = CompactionParams::default();
    tight.max_steps = 1500;
    tight.solver.max_iterations = 3;
    let (capped, _) = compact(&c, 1.0, &tight).unwrap();
    assert!(capped.capped_fraction > 0.5, "{}", capped.capped_fraction);
    assert!(capped.capped_fraction <= 1.0);
    // A loose tolerance under a high cap: the cap is never the exit. (High indeed: with C2 on,
    // one step of a collapse event needs over 5000 sweeps even at a 10 % velocity tolerance.)
    let mut loose = tight;
    loose.solver.max_iterations = 20_000;
    loose.solver.convergence.impulse_tolerance = 1e-2;
    loose.solver.convergence.overlap_tolerance = 1e-2;
    loose.solver.convergence.velocity_tolerance = 1e-1;
    let (converged, _) = compact(&c, 1.0, &loose).unwrap();
    assert_eq!(converged.capped_fraction, 0.0, "{converged:?}");
}
