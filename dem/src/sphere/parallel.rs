//! Stage 3 of a 3D step on a split domain: the Gauss–Seidel sweeps on a team of threads, the
//! design of the 2D split step ([`crate::team`]): the box is cut into `strips` bands of whole
//! cell columns along x (contiguous solver bodies), and every sweep runs the same phases in the
//! same order — strip interiors (their sphere pairs, then their contacts with massless walls),
//! the boundaries `k | k+1` for even `k`, for odd `k`, the periodic wrap `S−1 | 0` when `S` is
//! odd, then the piston contacts on thread 0. Within a phase the jobs touch disjoint strips, so
//! the result depends on `strips` but never on the number of threads; the norms are merged in
//! job order.
//!
//! Each strip's bodies sit behind a mutex of their own: a job locks the strips it touches (one
//! for an interior, two for a boundary, each in turn for the pistons). The phases never let two
//! jobs want the same strip, so no lock is ever contended; they are what lets the threads hand
//! the blocks to one another without `unsafe`, and they cost a few per phase, not per contact.
//!
//! The contact lists and the warm start are built by the serial code and the lists are then
//! dealt to the strips, so a split step differs from the serial one only in the sweep order.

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
    INTERIOR, JobNorms, NormSlots, PISTONS, PoisonOnPanic, Schedule, SpinBarrier, TeamPolicy, deal,
    launch, sweep_until,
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
}

/// The buffers of the split step (reused from step to step; not saved).
#[derive(Debug, Default, Clone)]
pub(crate) struct Split {
    /// Cell-column bounds of the strips (`strips + 1`).
    pub columns: Vec<usize>,
    /// Solver-body bounds of the strips (`strips + 1`).
    pub bounds: Vec<usize>,
    pub lists: Vec<StripLists3>,
    /// Each strip's contacts with pistons (swept on thread 0, strip after strip).
    pub pistons: Vec<Vec<SphereWallContact>>,
    /// Strip of each solver body.
    strip_of: Vec<u32>,
    /// When the split step uses a team of threads.
    pub policy: TeamPolicy,
}

impl Split {
    /// Deal the contacts to the strips, keeping their order within each list.
    fn deal(&mut self, pairs: &[SpherePair], walls: &[SphereWallContact], w: &[SolverWall3]) {
        let s = self.bounds.len() - 1;
        self.strip_of.clear();
        for k in 0..s {
            let n = self.bounds[k + 1] - self.bounds[k];
            self.strip_of.extend(std::iter::repeat_n(k as u32, n));
        }
        self.lists.resize_with(s, StripLists3::default);
        self.pistons.resize_with(s, Vec::new);
        for l in &mut self.lists {
            l.interior.clear();
            l.boundary.clear();
            l.walls.clear();
        }
        self.pistons.iter_mut().for_each(Vec::clear);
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
            if w[c.wall as usize].inv_m > 0.0 {
                self.pistons[k].push(*c);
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
        for p in &self.pistons {
            walls.extend_from_slice(p);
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
    split.deal(pairs, walls, solver_walls);
    let s = split.lists.len();
    let threads = split.policy.threads(rayon::current_num_threads()).min(s);
    let has_pistons = split.pistons.iter().any(|p| !p.is_empty());
    let schedule = Schedule::new(s, periodic_x, has_pistons, setup.order);
    let mut rngs: Vec<ChaCha8Rng> = (0..schedule.jobs())
        .map(|g| sweep_rng(setup, 2 + g as u64))
        .collect();
    let (judge, max_iterations) = (setup.judge, setup.max_iterations);
    let done = |it: u32, n: &SweepNorms| judge.judge(it, n).converged || it >= max_iterations;
    let team = Team {
        blocks: blocks(bodies, &split.bounds),
        schedule,
        slots: NormSlots::new(schedule.jobs()),
        barrier: SpinBarrier::new(threads),
        done: &done,
        setup,
    };
    let (interior_rngs, rest) = rngs.split_at_mut(s);
    let (boundary_rngs, piston_rng) = rest.split_at_mut(s);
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
            // The massless walls never move (a contact subtracts a zero share), so a private
            // copy per strip serves every sweep, whichever thread runs it.
            walls: solver_walls.to_vec(),
        })
        .collect::<Vec<_>>();
    let mut pistons = Some(Pistons {
        lists: &mut split.pistons,
        walls: solver_walls,
        rng: &mut piston_rng[0],
    });
    let work: Vec<_> = deal(owned, s, threads)
        .into_iter()
        .map(|strips| (strips, pistons.take()))
        .collect();
    let (iterations, norms) = launch(work, |_, (strips, pistons)| team.run(strips, pistons));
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
    walls: Vec<SolverWall3>,
}

/// Thread 0's extra: the piston contacts of every strip and the walls they move.
struct Pistons<'a> {
    lists: &'a mut [Vec<SphereWallContact>],
    walls: &'a mut [SolverWall3],
    rng: &'a mut ChaCha8Rng,
}

/// What every thread of the team shares.
struct Team<'a> {
    blocks: Vec<Mutex<Block<'a>>>,
    schedule: Schedule,
    slots: NormSlots,
    barrier: SpinBarrier,
    done: &'a (dyn Fn(u32, &SweepNorms) -> bool + Sync),
    setup: &'a Setup,
}

fn lock<'m, 'a>(m: &'m Mutex<Block<'a>>) -> MutexGuard<'m, Block<'a>> {
    // A panic in another job would poison the block; the barrier stops the team anyway.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Team<'_> {
    /// One thread's sweeps; every thread returns the same sweep count and norms.
    fn run(
        &self,
        mut strips: Vec<Owned<'_>>,
        mut pistons: Option<Pistons<'_>>,
    ) -> (u32, SweepNorms) {
        let _poison = PoisonOnPanic(&self.barrier);
        let sc = &self.schedule;
        let s = sc.strips;
        let phase = |phase: usize, shuffle: bool, out: &JobNorms<'_>| {
            for o in strips.iter_mut() {
                if phase == INTERIOR {
                    out.put(o.k, self.interior(o, shuffle));
                } else if phase == sc.boundary_phase(o.k) {
                    out.put(s + o.k, self.boundary(o, shuffle));
                }
            }
            if phase == PISTONS
                && let Some(p) = pistons.as_mut()
            {
                out.put(2 * s, self.pistons(p, shuffle));
            }
        };
        sweep_until(sc, &self.slots, &self.barrier, self.done, phase)
    }

    fn interior(&self, o: &mut Owned<'_>, shuffle: bool) -> SweepNorms {
        let st = self.setup;
        let c2 = st.judge.velocity_norms();
        let mut norms = SweepNorms::default();
        let lists = &mut *o.lists;
        if shuffle {
            lists.interior.shuffle(o.interior_rng);
            lists.walls.shuffle(o.interior_rng);
        }
        let mut block = lock(&self.blocks[o.k]);
        let block = &mut *block;
        sweep_pairs(
            &mut lists.interior,
            block,
            &st.pair_law,
            st.dt,
            c2,
            &mut norms,
        );
        sweep_walls(
            &mut lists.walls,
            block,
            &mut o.walls,
            &st.wall_law,
            st.dt,
            &mut norms,
        );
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

    fn pistons(&self, p: &mut Pistons<'_>, shuffle: bool) -> SweepNorms {
        let st = self.setup;
        let mut norms = SweepNorms::default();
        for (k, list) in p.lists.iter_mut().enumerate() {
            if shuffle {
                list.shuffle(p.rng);
            }
            let mut block = lock(&self.blocks[k]);
            sweep_walls(list, &mut block, p.walls, &st.wall_law, st.dt, &mut norms);
        }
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
