//! Stage 3 of a 3D step on one strip: the nonlinear Gauss–Seidel sweeps, serial, in a seeded shuffled (or
//! the spatial) order, until the convergence criteria hold or the iteration cap is reached.
//! Pairs first, then the wall contacts, as in the 2D serial step.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::contact::SweepNorms;
use crate::params::SweepOrder;
use crate::pipeline::convergence::{Judge, Verdict};
use crate::sphere::local::{
    Body3, Coefficients, SolverWall3, SpherePair, SphereWallContact, contact_sphere_wall,
    sweep_pairs,
};

/// How the sweeps run this step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Setup {
    pub judge: Judge,
    pub order: SweepOrder,
    pub max_iterations: u32,
    pub seed: u64,
    /// Index of this step (each step draws from its own stream).
    pub step_index: u64,
    pub dt: f64,
    pub pair_law: Coefficients,
    pub wall_law: Coefficients,
}

/// What the sweeps did.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Solved {
    pub iterations: u32,
    pub converged: bool,
    pub verdict: Option<Verdict>,
}

/// The generator of sweep order `g` (0: pairs, 1: walls) for this step.
pub(crate) fn sweep_rng(setup: &Setup, g: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(setup.seed ^ (g + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    r.set_stream(setup.step_index);
    r
}

/// Sweep until converged or capped.
pub(crate) fn run(
    setup: &Setup,
    pairs: &mut [SpherePair],
    walls: &mut [SphereWallContact],
    bodies: &mut [Body3],
    solver_walls: &mut [SolverWall3],
) -> Solved {
    if pairs.is_empty() && walls.is_empty() {
        return Solved {
            iterations: 0,
            converged: true,
            verdict: None,
        };
    }
    let c2 = setup.judge.velocity_norms();
    let (mut pair_rng, mut wall_rng) = (sweep_rng(setup, 0), sweep_rng(setup, 1));
    let mut iterations = 0;
    let mut verdict = None;
    let mut converged = false;
    while !converged && iterations < setup.max_iterations {
        let shuffle = match setup.order {
            SweepOrder::Spatial => false,
            SweepOrder::ShuffledPerStep => iterations == 0,
            SweepOrder::ShuffledPerIteration => true,
        };
        if shuffle {
            pairs.shuffle(&mut pair_rng);
            walls.shuffle(&mut wall_rng);
        }
        let mut norms = SweepNorms::default();
        sweep_pairs(pairs, bodies, &setup.pair_law, setup.dt, c2, &mut norms);
        for c in walls.iter_mut() {
            contact_sphere_wall(
                c,
                bodies,
                solver_walls,
                &setup.wall_law,
                setup.dt,
                &mut norms,
            );
        }
        iterations += 1;
        let v = setup.judge.judge(iterations, &norms);
        converged = v.converged;
        verdict = Some(v);
    }
    Solved {
        iterations,
        converged,
        verdict,
    }
}
