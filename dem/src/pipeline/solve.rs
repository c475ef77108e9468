//! Stage 3 of a step: the contact update, the warm start and the nonlinear Gauss–Seidel
//! sweeps. One strip runs them in line on the calling thread (every wall contact after the
//! discs); a split domain hands them to a team of threads (see [`crate::team`]). Either way
//! the result is a pure function of the state and the seed.

use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::candidates::ContactBuild;
use crate::candidates::StripContacts;
use crate::contact::{SolverWall, SweepNorms, WallContact, contact_disc_wall, sweep_pairs};
use crate::params::SweepOrder;
use crate::pipeline::convergence::{Judge, Verdict};
use crate::team::{self, TeamPolicy, TeamStep, warm_pairs, warm_walls};

/// How the sweeps run this step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Setup {
    pub judge: Judge,
    pub order: SweepOrder,
    pub max_iterations: u32,
    /// Seed of the sweep-order generators.
    pub seed: u64,
    /// Index of this step (each step draws from its own stream).
    pub step_index: u64,
    pub periodic: bool,
    /// When the contact update started (the team reports its duration, not its end).
    pub started: Instant,
}

/// The contact lists the solve fills and the walls it moves.
pub(crate) struct Lists<'a> {
    /// One per strip (their number is the number of strips).
    pub strips: &'a mut [StripContacts],
    /// Contacts with pistons when the domain is split (cleared with one strip).
    pub pistons: &'a mut Vec<WallContact>,
    pub solver_walls: &'a mut [SolverWall],
}

/// What the solve did.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Report {
    /// Candidate disc–disc contacts.
    pub pair_contacts: usize,
    /// Candidate disc–wall contacts.
    pub wall_contacts: usize,
    /// Gauss–Seidel sweeps.
    pub iterations: u32,
    /// Whether the criteria held (or there was nothing to solve).
    pub converged: bool,
    /// The criteria after the last sweep (None when no sweep ran).
    pub verdict: Option<Verdict>,
    /// Local solves (contacts × sweeps).
    pub contact_updates: u64,
    /// Threads the step ran on.
    pub threads: usize,
    /// When the contact update (with the warm start) ended and the sweeps began.
    pub sweeps_started: Instant,
}

/// Update, warm-start and solve the contacts of this step.
pub(crate) fn run(
    build: &ContactBuild<'_>,
    lists: Lists<'_>,
    setup: &Setup,
    policy: &mut TeamPolicy,
) -> Report {
    let Lists {
        strips,
        pistons,
        solver_walls,
    } = lists;
    let (iterations, last, threads, sweeps_started) = if strips.len() == 1 {
        // (left over from a split step)
        pistons.clear();
        let (iterations, last, t2) = serial(build, &mut strips[0], solver_walls, setup);
        (iterations, last, 1, t2)
    } else {
        split(build, strips, pistons, solver_walls, setup, policy)
    };
    let (mut pair_contacts, mut wall_contacts) = (0, pistons.len());
    for s in strips.iter() {
        pair_contacts += s.interior.len() + s.boundary.len();
        wall_contacts += s.walls.len();
    }
    let total_contacts = pair_contacts + wall_contacts;
    let verdict = (iterations > 0).then(|| setup.judge.judge(iterations, &last));
    Report {
        pair_contacts,
        wall_contacts,
        iterations,
        converged: total_contacts == 0 || verdict.is_some_and(|v| v.converged),
        verdict,
        contact_updates: iterations as u64 * total_contacts as u64,
        threads,
        sweeps_started,
    }
}

/// The generator of sweep order `g` for this step: one per strip interior (index k), per
/// boundary (strips + 1 + k) and one for the walls (strips + 1 with one strip, strips with
/// several).
fn sweep_rng(setup: &Setup, g: usize) -> ChaCha8Rng {
    let mut r =
        ChaCha8Rng::seed_from_u64(setup.seed ^ (g as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    r.set_stream(setup.step_index);
    r
}

/// One strip on the calling thread: the plain serial step, every wall contact after the discs.
/// Returns the sweeps, the last sweep's norms and when the sweeps began.
fn serial(
    build: &ContactBuild<'_>,
    lists: &mut StripContacts,
    solver_walls: &mut [SolverWall],
    setup: &Setup,
) -> (u32, SweepNorms, Instant) {
    let bodies = build.bodies;
    let dt = build.dt;
    build.init_bodies(0, build.discs.len());
    build.strip(0, lists);
    warm_pairs(&lists.interior, bodies);
    warm_walls(&lists.walls, bodies, Some(&mut *solver_walls));
    let t2 = Instant::now();

    let c2 = setup.judge.velocity_norms();
    let (mut pair_rng, mut wall_rng) = (sweep_rng(setup, 0), sweep_rng(setup, 2));
    let StripContacts {
        interior, walls, ..
    } = lists;
    let mut iterations = 0u32;
    let mut last = SweepNorms::default();
    let mut converged = interior.is_empty() && walls.is_empty();
    while !converged && iterations < setup.max_iterations {
        let shuffle = match setup.order {
            SweepOrder::Spatial => false,
            SweepOrder::ShuffledPerStep => iterations == 0,
            SweepOrder::ShuffledPerIteration => true,
        };
        if shuffle {
            interior.shuffle(&mut pair_rng);
            walls.shuffle(&mut wall_rng);
        }
        let mut norms = SweepNorms::default();
        sweep_pairs(interior, bodies, dt, c2, &mut norms);
        for c in walls.iter_mut() {
            contact_disc_wall(c, bodies, solver_walls, dt, &mut norms);
        }
        iterations += 1;
        converged = setup.judge.judge(iterations, &norms).converged;
        last = norms;
    }
    (iterations, last, t2)
}

/// Several strips: a team of threads does the bodies, the contacts, the warm start and the
/// sweeps. Returns the sweeps, the last sweep's norms, the threads and when the sweeps began.
fn split(
    build: &ContactBuild<'_>,
    strips: &mut [StripContacts],
    pistons: &mut Vec<WallContact>,
    solver_walls: &mut [SolverWall],
    setup: &Setup,
    policy: &mut TeamPolicy,
) -> (u32, SweepNorms, usize, Instant) {
    let n = strips.len();
    let mut rngs: Vec<ChaCha8Rng> = (0..n)
        .map(|k| sweep_rng(setup, k))
        .chain((0..n).map(|k| sweep_rng(setup, n + 1 + k)))
        .chain(std::iter::once(sweep_rng(setup, n)))
        .collect();
    let judge = setup.judge;
    let max_iterations = setup.max_iterations;
    let done =
        |it: u32, norms: &SweepNorms| judge.judge(it, norms).converged || it >= max_iterations;
    let threads = policy.threads(rayon::current_num_threads()).min(n);
    let report = team::run_step(
        TeamStep {
            build,
            strips,
            pistons,
            solver_walls,
            rngs: &mut rngs,
            periodic: setup.periodic,
            velocity_norms: judge.velocity_norms(),
            order: setup.order,
            threads,
        },
        &done,
    );
    let sweeps_started = setup.started + Duration::from_secs_f64(report.contact_update_s);
    (report.iterations, report.norms, threads, sweeps_started)
}
