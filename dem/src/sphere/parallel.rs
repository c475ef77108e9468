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
//! The contact lists and the warm start are built by the serial code and the lists are then
//! dealt to the strips, so a split step differs from the serial one only in the sweeps.

use std::sync::{Mutex, MutexGuard};

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::contact::SweepNorms;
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
    /// Strip of each solver body.
    strip_of: Vec<u32>,
    /// When the split step uses a team of threads.
    pub policy: TeamPolicy,
}

impl Split {
    /// Deal the contacts to the strips, keeping their order within each list.
    fn deal(
        &mut self,
        pairs: &[SpherePair],
        walls: &[SphereWallContact],
        w: &[SolverWall3],
        bodies: &[Body3],
    ) {
        let s = self.bounds.len() - 1;
        self.strip_of.clear();
        for k in 0..s {
            let n = self.bounds[k + 1] - self.bounds[k];
            self.strip_of.extend(std::iter::repeat_n(k as u32, n));
        }
        self.lists.resize_with(s, StripLists3::default);
        for l in &mut self.lists {
            l.interior.clear();
            l.boundary.clear();
            l.walls.clear();
            l.pistons.clear();
        }
        for c in pairs {
            let (ka, kb) = (
                self.strip_of[c.a as usize] as usize,
                self.strip_of[c.b as usize] as usize,
            );
            let (lo, hi) = (ka.min(kb), ka.max(kb));
            if lo == hi {
                self.lists[lo].interior.push(*c);
            } else if hi == lo + 1 {
                // (with two strips, a pair across the wrap lands here too: both boundaries
                // join the same two strips)
                self.lists[lo].boundary.push(*c);
            } else {
                // Across the periodic wrap: the cell columns only reach their neighbours.
                debug_assert!(lo == 0 && hi == s - 1, "pair across strips {lo} and {hi}");
                self.lists[hi].boundary.push(*c);
            }
        }
        for c in walls {
            let k = self.strip_of[c.sphere as usize] as usize;
            let inv_m = w[c.wall as usize].inv_m;
            if inv_m > 0.0 {
                // The strip's copy of the piston has mass M / S (only the solve reads wnn).
                let wnn = bodies[c.sphere as usize].inv_m + s as f64 * inv_m;
                self.lists[k].pistons.push(SphereWallContact { wnn, ..*c });
            } else {
                self.lists[k].walls.push(*c);
            }
        }
    }

    /// Put the solved contacts back into the flat lists the later stages read.
    fn gather(&self, pairs: &mut Vec<SpherePair>, walls: &mut Vec<SphereWallContact>) {
        pairs.clear();
        walls.clear();
        for l in &self.lists {
            pairs.extend_from_slice(&l.interior);
            pairs.extend_from_slice(&l.boundary);
            walls.extend_from_slice(&l.walls);
        }
        for l in &self.lists {
            walls.extend_from_slice(&l.pistons);
        }
    }
}

/// The contacts and bodies the split sweeps work on.
pub(crate) struct Lists<'a> {
    pub pairs: &'a mut Vec<SpherePair>,
    pub walls: &'a mut Vec<SphereWallContact>,
    pub bodies: &'a mut [Body3],
    pub solver_walls: &'a mut [SolverWall3],
}

/// Sweep the split domain until converged or capped (`split.bounds` set, at least two strips).
/// Returns what the sweeps did and the threads they ran on.
pub(crate) fn run(
    setup: &Setup,
    split: &mut Split,
    lists: Lists<'_>,
    periodic_x: bool,
) -> (Solved, usize) {
    let Lists {
        pairs,
        walls,
        bodies,
        solver_walls,
    } = lists;
    if pairs.is_empty() && walls.is_empty() {
        let none = Solved {
            iterations: 0,
            converged: true,
            verdict: None,
        };
        return (none, 1);
    }
    split.deal(pairs, walls, solver_walls, bodies);
    let s = split.lists.len();
    let threads = split.policy.threads(rayon::current_num_threads()).min(s);
    // No piston phase: the strips sweep their piston contacts themselves (mass splitting).
    let schedule = Schedule::new(s, periodic_x, false, setup.order);
    let mut rngs: Vec<ChaCha8Rng> = (0..2 * s).map(|g| sweep_rng(setup, 2 + g as u64)).collect();
    let (judge, max_iterations) = (setup.judge, setup.max_iterations);
    let done = |it: u32, n: &SweepNorms| judge.judge(it, n).converged || it >= max_iterations;
    let team = Team {
        blocks: blocks(bodies, &split.bounds),
        schedule,
        slots: NormSlots::new(schedule.jobs()),
        velocities: (0..2 * s).map(|_| Mutex::new(Vec::new())).collect(),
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
    let (iterations, norms) = launch(work, |_, strips| team.run(strips));
    // The piston moves with the copies' mean after the last sweep.
    team.merge_pistons(iterations - 1, solver_walls);
    split.gather(pairs, walls);
    let verdict = judge.judge(iterations, &norms);
    let solved = Solved {
        iterations,
        converged: verdict.converged,
        verdict: Some(verdict),
    };
    (solved, threads)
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
    schedule: Schedule,
    slots: NormSlots,
    /// Each strip's wall velocities after its interior job, two sets by sweep parity (as the
    /// norms: a fast thread writes sweep n+1 while a slow one still reads sweep n).
    velocities: Vec<Mutex<Vec<f64>>>,
    barrier: SpinBarrier,
    done: &'a (dyn Fn(u32, &SweepNorms) -> bool + Sync),
    setup: &'a Setup,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic in another job would poison the lock; the barrier stops the team anyway.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Team<'_> {
    /// One thread's sweeps; every thread returns the same sweep count and norms.
    fn run(&self, mut strips: Vec<Owned<'_>>) -> (u32, SweepNorms) {
        let _poison = PoisonOnPanic(&self.barrier);
        let sc = &self.schedule;
        let s = sc.strips;
        let phase = |phase: usize, shuffle: bool, out: &JobNorms<'_>| {
            for o in strips.iter_mut() {
                if phase == INTERIOR {
                    out.put(o.k, self.interior(o, shuffle, out.iteration()));
                } else if phase == sc.boundary_phase(o.k) {
                    out.put(s + o.k, self.boundary(o, shuffle));
                }
            }
        };
        sweep_until(sc, &self.slots, &self.barrier, self.done, phase)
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
        let lists = &mut *o.lists;
        if shuffle {
            lists.interior.shuffle(o.interior_rng);
            lists.walls.shuffle(o.interior_rng);
            lists.pistons.shuffle(o.interior_rng);
        }
        if iteration > 0 {
            self.merge_pistons(iteration - 1, &mut o.walls);
        }
        let mut block = lock(&self.blocks[o.k]);
        let block = &mut *block;
        let k = &st.wall_law;
        sweep_pairs(
            &mut lists.interior,
            block,
            &st.pair_law,
            st.dt,
            c2,
            &mut norms,
        );
        sweep_walls(&mut lists.walls, block, &mut o.walls, k, st.dt, &mut norms);
        sweep_walls(
            &mut lists.pistons,
            block,
            &mut o.walls,
            k,
            st.dt,
            &mut norms,
        );
        let set = (iteration % 2) as usize * self.schedule.strips;
        let mut mine = lock(&self.velocities[set + o.k]);
        mine.clear();
        mine.extend(o.walls.iter().map(|w| w.velocity));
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
