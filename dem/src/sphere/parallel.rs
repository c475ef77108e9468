//! Stage 3 of a 3D step on a split domain: the Gauss–Seidel sweeps on a team of threads, the
//! design of the 2D split step ([`crate::team`]): the box is cut into `strips` bands of whole
//! cell columns along x (contiguous solver bodies), and every sweep runs the same phases in the
//! same order — strip interiors (their sphere pairs, then their wall contacts), the boundaries
//! `k | k+1` for even `k`, for odd `k`, and the periodic wrap `S−1 | 0` when `S` is odd.
//! Within a phase the jobs touch disjoint strips, so the result depends on `strips` but never
//! on the number of threads; the norms are merged in job order.
//!
//! Each strip's bodies sit behind a mutex of their own: a job locks the strips it touches (one
//! for an interior, two for a boundary). The phases never let two jobs want the same strip, so
//! no lock is ever contended; they are what lets the threads hand the blocks to one another
//! without `unsafe`, and they cost a few per phase, not per contact.
//!
//! **Pistons: mass splitting.** A piston touches every strip, and the 2D step sweeps its
//! contacts in a last phase on one thread: here that phase was a seventh of the work, serial,
//! and capped two threads well below 2×. Instead each strip sweeps its own piston contacts in
//! its interior job against a private copy of the piston of mass `M / S`, and before the next
//! sweep the copies' velocities are averaged (in strip order, so on every thread the same):
//! the average moves the piston by the sum of all the impulses over `M`, as one body, and once
//! the impulses stop changing the copies agree, so the fixed point is the serial solve's
//! (Tonge, Benevolenski & Voroshilov, "Mass splitting for jitter-free parallel rigid body
//! simulation", 2012). Massless walls need no splitting: their velocity never changes.
//!
//! The team stays together for the whole contact update too: each thread fills its strips'
//! bodies, builds their contacts from their cell columns (a strip finds the pairs with itself
//! and with the next strip) and warm-starts them in the sweep's phases, so no list changes
//! hands.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::contact::SweepNorms;
use crate::sphere::boundary::SphereWall;
use crate::sphere::build::{Build, warm};
use crate::sphere::capacity::{clear_for_refill, trim_after_refill};
use crate::sphere::local::{
    Block, Body3, Coefficients, SolverWall3, SpherePair, SphereWallContact, TwoBlocks,
    contact_sphere_wall, sweep_pairs,
};
use crate::sphere::solve::{Setup, Solved, sweep_rng};
use crate::team::{
    INTERIOR, JobNorms, NormSlots, PoisonOnPanic, Schedule, SpinBarrier, TeamPolicy, deal, launch,
    sweep_until,
};

/// The contacts of one strip.
#[derive(Debug, Default, Clone)]
pub(crate) struct StripLists3 {
    /// Pairs with both spheres in the strip.
    pub interior: Vec<SpherePair>,
    /// Pairs with the next strip (`k+1`, or strip 0 across the periodic wrap).
    pub boundary: Vec<SpherePair>,
    /// Contacts of the strip's spheres with massless (fixed, kinematic) walls.
    pub walls: Vec<SphereWallContact>,
    /// Contacts of the strip's spheres with pistons (their `wnn` with the split mass).
    pub pistons: Vec<SphereWallContact>,
}

/// The buffers of the split step (reused from step to step; not saved).
#[derive(Debug, Default, Clone)]
pub(crate) struct Split {
    /// Cell-column bounds of the strips (`strips + 1`).
    pub columns: Vec<usize>,
    /// Solver-body bounds of the strips (`strips + 1`).
    pub bounds: Vec<usize>,
    pub lists: Vec<StripLists3>,
    /// When the split step uses a team of threads.
    pub policy: TeamPolicy,
}

/// What the split step reads and fills.
pub(crate) struct Lists<'a> {
    pub build: &'a Build<'a>,
    pub walls: &'a [SphereWall],
    pub bodies: &'a mut Vec<Body3>,
    /// The walls as the solver sees them (set up; the pistons move).
    pub solver_walls: &'a mut [SolverWall3],
}

/// What the split step did.
pub(crate) struct Report {
    pub solved: Solved,
    /// Threads it ran on.
    pub threads: usize,
    /// When the contact update (with the warm start) ended and the sweeps began.
    pub sweeps_started: Instant,
}

/// Fill the bodies, build and warm-start the contacts and sweep the split domain until
/// converged or capped (`split.bounds` set, at least two strips).
pub(crate) fn run(setup: &Setup, split: &mut Split, lists: Lists<'_>, periodic_x: bool) -> Report {
    let Lists {
        build,
        walls,
        bodies,
        solver_walls,
    } = lists;
    let s = split.bounds.len() - 1;
    bodies.resize(build.cells.order.len(), Body3::default());
    split.lists.resize_with(s, StripLists3::default);
    let threads = split.policy.threads(rayon::current_num_threads()).min(s);
    // No piston phase: the strips sweep their piston contacts themselves (mass splitting).
    let schedule = Schedule::new(s, periodic_x, false, setup.order);
    let mut rngs: Vec<ChaCha8Rng> = (0..2 * s).map(|g| sweep_rng(setup, 2 + g as u64)).collect();
    let (judge, max_iterations) = (setup.judge, setup.max_iterations);
    let done = |it: u32, n: &SweepNorms| judge.judge(it, n).converged || it >= max_iterations;
    let team = Team {
        blocks: blocks(bodies, &split.bounds),
        columns: &split.columns,
        build,
        walls,
        periodic_x,
        schedule,
        slots: NormSlots::new(schedule.jobs()),
        velocities: (0..2 * s).map(|_| Mutex::new(Vec::new())).collect(),
        counts: (0..threads).map(|_| AtomicUsize::new(0)).collect(),
        barrier: SpinBarrier::new(threads),
        done: &done,
        setup,
    };
    // Each strip's copy of the walls: a piston with the split mass M / S. The massless walls
    // never move (a contact subtracts a zero share), so the copy serves every sweep.
    let split_walls: Vec<SolverWall3> = solver_walls
        .iter()
        .map(|w| SolverWall3 {
            inv_m: s as f64 * w.inv_m,
            ..*w
        })
        .collect();
    let (interior_rngs, boundary_rngs) = rngs.split_at_mut(s);
    let owned = split
        .lists
        .iter_mut()
        .zip(interior_rngs.iter_mut().zip(boundary_rngs))
        .enumerate()
        .map(|(k, (lists, (interior_rng, boundary_rng)))| Owned {
            k,
            lists,
            interior_rng,
            boundary_rng,
            walls: split_walls.clone(),
        });
    let work = deal(owned, s, threads);
    let (iterations, norms, sweeps_started) =
        launch(work, |thread, strips| team.run(thread, strips));
    let solved = if iterations == 0 {
        Solved {
            iterations: 0,
            converged: true,
            verdict: None,
        }
    } else {
        // The piston moves with the copies' mean after the last sweep.
        team.merge_pistons(iterations - 1, solver_walls);
        let verdict = judge.judge(iterations, &norms);
        Solved {
            iterations,
            converged: verdict.converged,
            verdict: Some(verdict),
        }
    };
    Report {
        solved,
        threads,
        sweeps_started,
    }
}

/// Cut the bodies into one locked block per strip.
fn blocks<'a>(mut bodies: &'a mut [Body3], bounds: &[usize]) -> Vec<Mutex<Block<'a>>> {
    bounds
        .windows(2)
        .map(|w| {
            let (mine, rest) = std::mem::take(&mut bodies).split_at_mut(w[1] - w[0]);
            bodies = rest;
            Mutex::new(Block {
                base: w[0],
                bodies: mine,
            })
        })
        .collect()
}

/// One strip as its owner thread holds it.
struct Owned<'a> {
    k: usize,
    lists: &'a mut StripLists3,
    interior_rng: &'a mut ChaCha8Rng,
    boundary_rng: &'a mut ChaCha8Rng,
    /// The strip's copy of the walls (pistons split).
    walls: Vec<SolverWall3>,
}

/// What every thread of the team shares.
struct Team<'a> {
    blocks: Vec<Mutex<Block<'a>>>,
    /// Cell-column bounds of the strips.
    columns: &'a [usize],
    build: &'a Build<'a>,
    walls: &'a [SphereWall],
    periodic_x: bool,
    schedule: Schedule,
    slots: NormSlots,
    /// Each strip's wall velocities after its interior job, two sets by sweep parity (as the
    /// norms: a fast thread writes sweep n+1 while a slow one still reads sweep n). The warm
    /// start writes the set of sweep −1 (odd).
    velocities: Vec<Mutex<Vec<f64>>>,
    /// Contacts built per thread (to tell "no contacts at all").
    counts: Vec<AtomicUsize>,
    barrier: SpinBarrier,
    done: &'a (dyn Fn(u32, &SweepNorms) -> bool + Sync),
    setup: &'a Setup,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic in another job would poison the lock; the barrier stops the team anyway.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Team<'_> {
    /// One thread's share of the step: bodies, contacts, warm start, sweeps. Every thread
    /// returns the same sweep count and norms (no sweep without contacts), and when its
    /// sweeps began.
    fn run(&self, thread: usize, mut strips: Vec<Owned<'_>>) -> (u32, SweepNorms, Instant) {
        let _poison = PoisonOnPanic(&self.barrier);
        let sc = &self.schedule;
        let s = sc.strips;
        // Bodies first: a strip's contacts read the next strip's spheres.
        for o in &strips {
            let mut block = lock(&self.blocks[o.k]);
            let base = block.base;
            self.build.fill_bodies(base, block.bodies);
        }
        self.barrier.wait();
        let built: usize = strips.iter_mut().map(|o| self.contacts(o)).sum();
        self.counts[thread].store(built, Ordering::Relaxed);
        self.barrier.wait();
        let total: usize = self.counts.iter().map(|c| c.load(Ordering::Relaxed)).sum();
        for phase in sc.phases() {
            for o in strips.iter_mut() {
                if phase == INTERIOR {
                    self.warm_interior(o);
                } else if phase == sc.boundary_phase(o.k) {
                    let next = (o.k + 1) % s;
                    let (mut a, mut b) = (lock(&self.blocks[o.k]), lock(&self.blocks[next]));
                    warm(
                        &o.lists.boundary,
                        &[],
                        &mut TwoBlocks(&mut a, &mut b),
                        &mut o.walls,
                        &self.setup.pair_law,
                    );
                }
            }
            self.barrier.wait();
        }
        let sweeps_started = Instant::now();
        if total == 0 {
            return (0, SweepNorms::default(), sweeps_started);
        }
        let phase = |phase: usize, shuffle: bool, out: &JobNorms<'_>| {
            for o in strips.iter_mut() {
                if phase == INTERIOR {
                    out.put(o.k, self.interior(o, shuffle, out.iteration()));
                } else if phase == sc.boundary_phase(o.k) {
                    out.put(s + o.k, self.boundary(o, shuffle));
                }
            }
        };
        let (iterations, norms) = sweep_until(sc, &self.slots, &self.barrier, self.done, phase);
        (iterations, norms, sweeps_started)
    }

    /// Build strip `o`'s contacts from its cell columns; returns how many.
    fn contacts(&self, o: &mut Owned<'_>) -> usize {
        let b = self.build;
        let l = &mut *o.lists;
        clear_for_refill(&mut l.interior);
        clear_for_refill(&mut l.boundary);
        clear_for_refill(&mut l.walls);
        clear_for_refill(&mut l.pistons);
        let block = lock(&self.blocks[o.k]);
        let (b0, b1) = (block.base, block.base + block.bodies.len());
        let s = b.spheres;
        let pos = [&s.x[..], &s.y[..], &s.z[..]];
        let columns = self.columns[o.k]..self.columns[o.k + 1];
        b.cells
            .pairs_from_columns(pos, b.reach, &b.period, columns, self.periodic_x, |cand| {
                if let Some(c) = b.pair(cand, |sb| b.inverse_inertia(sb)) {
                    let inside = |i: u32| (b0..b1).contains(&(i as usize));
                    if inside(c.a) && inside(c.b()) {
                        l.interior.push(c);
                    } else {
                        l.boundary.push(c);
                    }
                }
            });
        for kw in 0..self.walls.len() {
            // A piston's contacts get wnn with the split mass (the copy's inverse mass).
            let list = if o.walls[kw].inv_m > 0.0 {
                &mut l.pistons
            } else {
                &mut l.walls
            };
            b.wall_contacts(self.walls, &o.walls, kw, b0, block.bodies, list);
        }
        trim_after_refill(&mut l.interior);
        trim_after_refill(&mut l.boundary);
        trim_after_refill(&mut l.walls);
        trim_after_refill(&mut l.pistons);
        l.interior.len() + l.boundary.len() + l.walls.len() + l.pistons.len()
    }

    /// Warm-start a strip interior and its wall contacts; the pistons' copies take their
    /// share, to be merged before the first sweep.
    fn warm_interior(&self, o: &mut Owned<'_>) {
        let l = &*o.lists;
        let mut block = lock(&self.blocks[o.k]);
        let k = &self.setup.pair_law;
        warm(&l.interior, &l.walls, &mut *block, &mut o.walls, k);
        warm(&[], &l.pistons, &mut *block, &mut o.walls, k);
        self.publish(u32::MAX, o);
    }

    /// Leave strip `o`'s wall velocities after sweep `iteration` for the merge.
    fn publish(&self, iteration: u32, o: &Owned<'_>) {
        let set = (iteration % 2) as usize * self.schedule.strips;
        let mut mine = lock(&self.velocities[set + o.k]);
        mine.clear();
        mine.extend(o.walls.iter().map(|w| w.velocity));
    }

    /// Set the pistons of `walls` to the mean of the strips' copies after sweep `iteration`,
    /// summed in strip order.
    fn merge_pistons(&self, iteration: u32, walls: &mut [SolverWall3]) {
        let s = self.schedule.strips;
        let set = (iteration % 2) as usize * s;
        for (w, wall) in walls.iter_mut().enumerate() {
            if wall.inv_m > 0.0 {
                let sum: f64 = (0..s).map(|k| lock(&self.velocities[set + k])[w]).sum();
                wall.velocity = sum / s as f64;
            }
        }
    }

    fn interior(&self, o: &mut Owned<'_>, shuffle: bool, iteration: u32) -> SweepNorms {
        let st = self.setup;
        let c2 = st.judge.velocity_norms();
        let mut norms = SweepNorms::default();
        if shuffle {
            let l = &mut *o.lists;
            l.interior.shuffle(o.interior_rng);
            l.walls.shuffle(o.interior_rng);
            l.pistons.shuffle(o.interior_rng);
        }
        // The last sweep's (or the warm start's) piston copies, merged.
        self.merge_pistons(iteration.wrapping_sub(1), &mut o.walls);
        let l = &mut *o.lists;
        let mut block = lock(&self.blocks[o.k]);
        let block = &mut *block;
        let k = &st.wall_law;
        sweep_pairs(&mut l.interior, block, &st.pair_law, st.dt, c2, &mut norms);
        sweep_walls(&mut l.walls, block, &mut o.walls, k, st.dt, &mut norms);
        sweep_walls(&mut l.pistons, block, &mut o.walls, k, st.dt, &mut norms);
        self.publish(iteration, o);
        norms
    }

    fn boundary(&self, o: &mut Owned<'_>, shuffle: bool) -> SweepNorms {
        let st = self.setup;
        let mut norms = SweepNorms::default();
        if o.lists.boundary.is_empty() {
            return norms;
        }
        if shuffle {
            o.lists.boundary.shuffle(o.boundary_rng);
        }
        let next = (o.k + 1) % self.schedule.strips;
        let (mut a, mut b) = (lock(&self.blocks[o.k]), lock(&self.blocks[next]));
        let mut two = TwoBlocks(&mut a, &mut b);
        let c2 = st.judge.velocity_norms();
        sweep_pairs(
            &mut o.lists.boundary,
            &mut two,
            &st.pair_law,
            st.dt,
            c2,
            &mut norms,
        );
        norms
    }
}

fn sweep_walls(
    list: &mut [SphereWallContact],
    block: &mut Block<'_>,
    walls: &mut [SolverWall3],
    k: &Coefficients,
    dt: f64,
    norms: &mut SweepNorms,
) {
    for c in list.iter_mut() {
        contact_sphere_wall(c, block, walls, k, dt, norms);
    }
}
