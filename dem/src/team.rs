//! The parallel part of a step on a split domain: a team of threads that stays together from
//! the solver bodies through the contact update, the warm start and every Gauss–Seidel sweep,
//! with spin barriers between phases.
//!
//! Why a team and not rayon fork–joins: a step of the benchmark problem does ~90 sweeps of
//! ~0.1 ms each on two threads, and on a virtual machine a sleeping worker takes tens to
//! hundreds of microseconds to wake, so a fork–join per sweep (let alone per phase) costs as
//! much as the parallelism gains. The team's threads spin at the barriers instead (and yield if
//! a partner is descheduled, so an oversubscribed machine still makes progress). Each thread
//! owns a block of whole strips (strip `k` of `S` belongs to thread `k × threads / S`): it fills
//! their bodies, builds their contacts and then sweeps them, so no list changes hands; the
//! pistons belong to thread 0.
//!
//! Determinism: the domain is cut into `strips` vertical bands (contiguous solver bodies), and
//! every sweep runs the same phases in the same order:
//!
//! 1. inside each strip: its disc–disc contacts, then its contacts with fixed and kinematic walls;
//! 2. the contacts across boundaries `k | k+1` for even `k`, 3. for odd `k`, 4. the periodic wrap
//!    boundary when the number of strips is odd (it touches strips `S−1` and `0`, which phase 2
//!    also touches);
//! 5. the contacts with pistons (they share the piston's velocity), on one thread.
//!
//! The warm start applies the stored impulses in the same phases. Within a phase the jobs touch
//! disjoint bodies, so which thread runs which job cannot change a bit of the result; the
//! convergence norms are summed per job and merged in job order (interiors, boundaries,
//! pistons). The result therefore depends on `strips` but never on the number of threads.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use crossbeam_utils::Backoff;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::candidates::{ContactBuild, StripContacts};
use crate::contact::{
    PairContact, SolverBody, SolverWall, SweepNorms, WallContact, contact_disc_wall, sweep_pairs,
};
use crate::params::SweepOrder;

/// A reusable barrier whose waiters spin, then yield.
pub(crate) struct SpinBarrier {
    parties: usize,
    arrived: AtomicUsize,
    generation: AtomicUsize,
    /// Set when a party panicked: the others must not wait for it forever.
    poisoned: AtomicBool,
}

impl SpinBarrier {
    pub fn new(parties: usize) -> Self {
        Self {
            parties,
            arrived: AtomicUsize::new(0),
            generation: AtomicUsize::new(0),
            poisoned: AtomicBool::new(false),
        }
    }

    /// Wait until all parties have arrived. Everything a party wrote before arriving is visible
    /// to every party after it returns.
    pub fn wait(&self) {
        if self.parties <= 1 {
            return;
        }
        let generation = self.generation.load(Ordering::Acquire);
        if self.arrived.fetch_add(1, Ordering::AcqRel) + 1 == self.parties {
            // Last to arrive: reset for the next use, then release the others.
            self.arrived.store(0, Ordering::Relaxed);
            self.generation.fetch_add(1, Ordering::Release);
            return;
        }
        let backoff = Backoff::new();
        while self.generation.load(Ordering::Acquire) == generation {
            if self.poisoned.load(Ordering::Relaxed) {
                panic!("another thread of the DEM team panicked");
            }
            if backoff.is_completed() {
                std::thread::yield_now();
            } else {
                backoff.snooze();
            }
        }
    }
}

/// Poisons the barrier if its thread unwinds.
pub(crate) struct PoisonOnPanic<'a>(pub &'a SpinBarrier);

impl Drop for PoisonOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.poisoned.store(true, Ordering::Relaxed);
        }
    }
}

/// What the convergence test needs from one sweep.
pub(crate) type Norms = SweepNorms;

/// The phase of each kind of job.
pub(crate) const INTERIOR: usize = 0;
const WRAP: usize = 3;
pub(crate) const PISTONS: usize = 4;

/// The phase plan of a split step, the same for discs and spheres: which phases run, which
/// phase each boundary belongs to, and when the lists are shuffled. Job ids (the merge order of
/// the norms): interior `k` → `k`, boundary `k` → `strips + k`, pistons → `2 × strips`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Schedule {
    pub strips: usize,
    /// The periodic wrap boundary `S−1 | 0` needs a phase of its own (odd strip count).
    pub odd_wrap: bool,
    pub has_pistons: bool,
    pub shuffle_first: bool,
    pub shuffle_every_iteration: bool,
}

impl Schedule {
    pub fn new(strips: usize, periodic: bool, has_pistons: bool, order: SweepOrder) -> Self {
        Self {
            strips,
            odd_wrap: periodic && strips % 2 == 1 && strips > 1,
            has_pistons,
            shuffle_first: order != SweepOrder::Spatial,
            shuffle_every_iteration: order == SweepOrder::ShuffledPerIteration,
        }
    }

    /// The phase of boundary `k` (`k = strips − 1` is the periodic wrap).
    pub fn boundary_phase(&self, k: usize) -> usize {
        if self.odd_wrap && k == self.strips - 1 {
            WRAP
        } else {
            1 + k % 2
        }
    }

    /// Phases that run (the same on every thread).
    pub fn phases(&self) -> impl Iterator<Item = usize> + '_ {
        (0..=PISTONS)
            .filter(|&p| (p != WRAP || self.odd_wrap) && (p != PISTONS || self.has_pistons))
    }

    /// Jobs per sweep: one per strip interior, per boundary, and the pistons.
    pub fn jobs(&self) -> usize {
        2 * self.strips + 1
    }

    /// Whether sweep `iteration` (0-based) shuffles its lists.
    fn shuffle(&self, iteration: u32) -> bool {
        if iteration == 0 {
            self.shuffle_first
        } else {
            self.shuffle_every_iteration
        }
    }
}

/// The norms of every job of a sweep, kept in two sets by sweep parity: a fast thread writes
/// sweep n+1 while a slow one is still reading sweep n.
pub(crate) struct NormSlots {
    slots: Vec<Mutex<Norms>>,
    jobs: usize,
}

impl NormSlots {
    pub fn new(jobs: usize) -> Self {
        Self {
            slots: (0..2 * jobs)
                .map(|_| Mutex::new(Norms::default()))
                .collect(),
            jobs,
        }
    }

    fn put(&self, iteration: u32, job: usize, norms: Norms) {
        *lock(&self.slots[(iteration % 2) as usize * self.jobs + job]) = norms;
    }

    /// The norms of sweep `iteration`, merged in job order.
    fn merged(&self, iteration: u32) -> Norms {
        let parity = (iteration % 2) as usize * self.jobs;
        let mut merged = Norms::default();
        for slot in &self.slots[parity..parity + self.jobs] {
            merged.merge(&lock(slot));
        }
        merged
    }
}

/// Where a phase's jobs leave their norms.
pub(crate) struct JobNorms<'a> {
    slots: &'a NormSlots,
    iteration: u32,
}

impl JobNorms<'_> {
    pub fn put(&self, job: usize, norms: Norms) {
        self.slots.put(self.iteration, job, norms);
    }

    /// The sweep these norms belong to (0-based).
    pub fn iteration(&self) -> u32 {
        self.iteration
    }
}

/// The sweeps of one thread: every phase of the schedule (`phase(phase, shuffle, norms)` runs
/// this thread's jobs of it), a barrier after each, until `done(sweeps, merged norms)`.
/// Returns the sweeps and the last sweep's norms (the same on every thread).
pub(crate) fn sweep_until(
    schedule: &Schedule,
    slots: &NormSlots,
    barrier: &SpinBarrier,
    done: &(dyn Fn(u32, &Norms) -> bool + Sync),
    mut phase: impl FnMut(usize, bool, &JobNorms<'_>),
) -> (u32, Norms) {
    let mut iteration = 0u32;
    loop {
        let shuffle = schedule.shuffle(iteration);
        let norms = JobNorms { slots, iteration };
        for p in schedule.phases() {
            phase(p, shuffle, &norms);
            barrier.wait();
        }
        let merged = slots.merged(iteration);
        iteration += 1;
        if done(iteration, &merged) {
            return (iteration, merged);
        }
    }
}

/// Deal strips to threads: strip `k` of `strips` goes to thread `k × threads / strips`, so each
/// thread owns a block of neighbouring strips.
pub(crate) fn deal<T>(
    strips: impl IntoIterator<Item = T>,
    count: usize,
    threads: usize,
) -> Vec<Vec<T>> {
    let mut mine: Vec<Vec<T>> = (0..threads).map(|_| Vec::new()).collect();
    for (k, item) in strips.into_iter().enumerate() {
        mine[k * threads / count.max(1)].push(item);
    }
    mine
}

/// Run `work[t]` on thread `t`: thread 0 is the caller, the others scoped threads. Returns
/// thread 0's result.
pub(crate) fn launch<W: Send, R>(work: Vec<W>, run: impl Fn(usize, W) -> R + Sync) -> R {
    let mut work = work.into_iter();
    let first = work.next().expect("a team has at least one thread");
    if work.len() == 0 {
        return run(0, first);
    }
    std::thread::scope(|scope| {
        for (t, w) in work.enumerate() {
            let run = &run;
            scope.spawn(move || {
                run(t + 1, w);
            });
        }
        run(0, first)
    })
}

/// The inputs of one parallel step.
pub(crate) struct TeamStep<'a> {
    pub build: &'a ContactBuild<'a>,
    pub strips: &'a mut [StripContacts],
    pub pistons: &'a mut Vec<WallContact>,
    pub solver_walls: &'a mut [SolverWall],
    /// One generator per strip interior, per boundary and one for the pistons:
    /// `2 × strips + 1` in all.
    pub rngs: &'a mut [ChaCha8Rng],
    pub periodic: bool,
    pub velocity_norms: bool,
    pub order: SweepOrder,
    pub threads: usize,
}

/// What the team did.
pub(crate) struct TeamReport {
    /// Gauss–Seidel sweeps.
    pub iterations: u32,
    /// Norms of the last sweep (default when no sweep ran).
    pub norms: Norms,
    /// Time the contact update took (bodies, candidates, warm start), s.
    pub contact_update_s: f64,
}

/// One strip as its owner thread holds it.
struct Owned<'a> {
    k: usize,
    lists: &'a mut StripContacts,
    interior_rng: &'a mut ChaCha8Rng,
    boundary_rng: &'a mut ChaCha8Rng,
}

/// Thread 0's extra: the pistons.
struct PistonJob<'a> {
    contacts: &'a mut Vec<WallContact>,
    walls: &'a mut [SolverWall],
    rng: &'a mut ChaCha8Rng,
}

/// Fill the bodies, build the contacts, warm-start them and run Gauss–Seidel sweeps until
/// `done(iteration, norms)` says stop (called after every sweep with the 1-based sweep count
/// and the merged norms; every thread evaluates it, so it must be a pure function of them).
/// With no contacts at all, no sweep runs.
pub(crate) fn run_step(t: TeamStep<'_>, done: &(dyn Fn(u32, &Norms) -> bool + Sync)) -> TeamReport {
    let start = std::time::Instant::now();
    let s = t.strips.len();
    let threads = t.threads.clamp(1, s.max(1));
    let has_pistons = t.build.solver_walls.iter().any(|w| w.inv_m > 0.0);
    let (interior_rngs, rest) = t.rngs.split_at_mut(s);
    let (boundary_rngs, piston_rng) = rest.split_at_mut(s);
    let owned = t
        .strips
        .iter_mut()
        .enumerate()
        .zip(interior_rngs.iter_mut().zip(boundary_rngs.iter_mut()))
        .map(|((k, lists), (interior_rng, boundary_rng))| Owned {
            k,
            lists,
            interior_rng,
            boundary_rng,
        });
    let mut pistons = Some(PistonJob {
        contacts: t.pistons,
        walls: t.solver_walls,
        rng: &mut piston_rng[0],
    });
    let work: Vec<_> = deal(owned, s, threads)
        .into_iter()
        .map(|strips| (strips, pistons.take()))
        .collect();
    let schedule = Schedule::new(s, t.periodic, has_pistons, t.order);
    let slots = NormSlots::new(schedule.jobs());
    let counts: Vec<AtomicUsize> = (0..threads).map(|_| AtomicUsize::new(0)).collect();
    let barrier = SpinBarrier::new(threads);
    let ctx = Ctx {
        build: t.build,
        walls: t.build.solver_walls,
        schedule,
        velocity_norms: t.velocity_norms,
        slots: &slots,
        counts: &counts,
        barrier: &barrier,
        done,
        start,
    };
    launch(work, |thread, (strips, pistons)| {
        ctx.run(thread, strips, pistons)
    })
}

struct Ctx<'a> {
    build: &'a ContactBuild<'a>,
    /// The walls' solver state after the warm start's setup; massless walls never change.
    walls: &'a [SolverWall],
    schedule: Schedule,
    velocity_norms: bool,
    slots: &'a NormSlots,
    /// Contacts built per thread (to tell "no contacts at all").
    counts: &'a [AtomicUsize],
    barrier: &'a SpinBarrier,
    done: &'a (dyn Fn(u32, &Norms) -> bool + Sync),
    start: std::time::Instant,
}

impl Ctx<'_> {
    /// One thread's share of the step; every thread returns the same sweep count and norms.
    fn run(
        &self,
        thread: usize,
        mut strips: Vec<Owned<'_>>,
        mut pistons: Option<PistonJob<'_>>,
    ) -> TeamReport {
        let _poison = PoisonOnPanic(self.barrier);
        let b = self.build;
        let sc = &self.schedule;
        // Bodies first: a strip's boundary contacts read the next strip's bodies.
        for o in &strips {
            b.init_bodies(b.strip_bodies[o.k], b.strip_bodies[o.k + 1]);
        }
        self.barrier.wait();
        let mut built = 0;
        for o in strips.iter_mut() {
            b.strip(o.k, o.lists);
            built += o.lists.interior.len() + o.lists.boundary.len() + o.lists.walls.len();
        }
        if let Some(p) = pistons.as_mut() {
            b.pistons(p.contacts);
            built += p.contacts.len();
        }
        self.counts[thread].store(built, Ordering::Relaxed);
        self.barrier.wait();
        let total: usize = self.counts.iter().map(|c| c.load(Ordering::Relaxed)).sum();

        // Warm start, phase by phase.
        for phase in sc.phases() {
            for o in strips.iter() {
                if phase == INTERIOR {
                    warm_pairs(&o.lists.interior, b.bodies);
                    warm_walls(&o.lists.walls, b.bodies, None);
                } else if phase == sc.boundary_phase(o.k) {
                    warm_pairs(&o.lists.boundary, b.bodies);
                }
            }
            if phase == PISTONS
                && let Some(p) = pistons.as_mut()
            {
                warm_walls(p.contacts, b.bodies, Some(p.walls));
            }
            self.barrier.wait();
        }
        let contact_update_s = self.start.elapsed().as_secs_f64();
        if total == 0 {
            return TeamReport {
                iterations: 0,
                norms: Norms::default(),
                contact_update_s,
            };
        }

        // The massless walls, as the interior sweeps see them: they never move (a contact
        // subtracts a zero share from their velocity), so one private copy serves every sweep.
        let mut fixed_walls = self.walls.to_vec();
        let s = sc.strips;
        let (iterations, norms) = sweep_until(
            sc,
            self.slots,
            self.barrier,
            self.done,
            |phase, shuffle, out| {
                for o in strips.iter_mut() {
                    if phase == INTERIOR {
                        out.put(o.k, self.sweep_interior(o, &mut fixed_walls, shuffle));
                    } else if phase == sc.boundary_phase(o.k) {
                        let mut norms = Norms::default();
                        if shuffle {
                            o.lists.boundary.shuffle(o.boundary_rng);
                        }
                        sweep_pairs(
                            &mut o.lists.boundary,
                            b.bodies,
                            b.dt,
                            self.velocity_norms,
                            &mut norms,
                        );
                        out.put(s + o.k, norms);
                    }
                }
                if phase == PISTONS
                    && let Some(p) = pistons.as_mut()
                {
                    let mut norms = Norms::default();
                    if shuffle {
                        p.contacts.shuffle(p.rng);
                    }
                    for c in p.contacts.iter_mut() {
                        contact_disc_wall(c, b.bodies, p.walls, b.dt, &mut norms);
                    }
                    out.put(2 * s, norms);
                }
            },
        );
        TeamReport {
            iterations,
            norms,
            contact_update_s,
        }
    }

    fn sweep_interior(
        &self,
        o: &mut Owned<'_>,
        fixed_walls: &mut [SolverWall],
        shuffle: bool,
    ) -> Norms {
        let b = self.build;
        let mut norms = Norms::default();
        let lists = &mut *o.lists;
        if shuffle {
            lists.interior.shuffle(o.interior_rng);
            lists.walls.shuffle(o.interior_rng);
        }
        sweep_pairs(
            &mut lists.interior,
            b.bodies,
            b.dt,
            self.velocity_norms,
            &mut norms,
        );
        for c in lists.walls.iter_mut() {
            contact_disc_wall(c, b.bodies, fixed_walls, b.dt, &mut norms);
        }
        norms
    }
}

/// Apply the starting impulses of disc–disc contacts (cohesive pull included).
pub(crate) fn warm_pairs(list: &[PairContact], bodies: &[SolverBody]) {
    for c in list {
        let pn = c.pn - c.shift;
        let jx = pn * c.nx - c.pt * c.ny;
        let jy = pn * c.ny + c.pt * c.nx;
        bodies[c.a as usize].apply(-jx, -jy, -c.ra * c.pt - c.mr);
        bodies[c.b as usize].apply(jx, jy, -c.rb * c.pt + c.mr);
    }
}

/// Apply the starting impulses of disc–wall contacts; a piston's velocity takes its share when
/// the walls are given (massless walls are left alone).
pub(crate) fn warm_walls(
    list: &[WallContact],
    bodies: &[SolverBody],
    mut walls: Option<&mut [SolverWall]>,
) {
    for c in list {
        let pn = c.pn - c.shift;
        let jx = pn * c.nx - c.pt * c.ny;
        let jy = pn * c.ny + c.pt * c.nx;
        bodies[c.disc as usize].apply(jx, jy, -c.r * c.pt + c.mr);
        if let Some(walls) = walls.as_deref_mut() {
            let sw = &mut walls[c.wall as usize];
            sw.velocity -= pn * c.n_axis * sw.inv_m;
        }
    }
}

fn lock(m: &Mutex<Norms>) -> std::sync::MutexGuard<'_, Norms> {
    // A panic inside a sweep would poison the slot; the norms are plain numbers, keep going.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// How many threads the next split step uses: all that are allowed while the team pays off,
/// one while it does not.
///
/// A team synchronises ~5 times per sweep, so it only pays when every thread has a core: with
/// another process on one of two cores, two threads ran the benchmark at a third of one
/// thread's speed. The result does not depend on the thread count, so the policy may change it
/// at any step: it times the step per contact update with the team and alone (one calibration
/// step first, and one every [`REFRESH_STEPS`] to follow the load), and when the team is not at
/// least [`MIN_SPEEDUP`] × faster it steps alone for a while (16 steps, doubling on each
/// consecutive failure up to 1024) before it tries again.
#[derive(Debug, Clone, Default)]
pub(crate) struct TeamPolicy {
    /// Always the team (tests, and callers who know their cores are free).
    pub always: bool,
    /// Seconds per contact update, moving averages: alone, and with the team.
    alone_s: Option<f64>,
    team_s: Option<f64>,
    /// Team steps since the team was last (re)tried.
    team_steps: u32,
    /// Steps left alone before the team is tried again.
    alone_left: u32,
    /// Consecutive failed tries.
    failures: u32,
    /// Team steps since the last calibration step alone.
    since_refresh: u32,
}

const MIN_SPEEDUP: f64 = 1.25;
const REFRESH_STEPS: u32 = 256;
/// Weight of the newest step in the moving averages.
const EMA: f64 = 0.2;

impl TeamPolicy {
    /// Threads for the next step, given how many are allowed.
    pub fn threads(&mut self, allowed: usize) -> usize {
        if self.always {
            return allowed.max(1);
        }
        if allowed <= 1
            || self.alone_s.is_none()
            || self.alone_left > 0
            || self.since_refresh >= REFRESH_STEPS
        {
            1
        } else {
            allowed
        }
    }

    /// Record a step's time per contact update with `threads` threads.
    pub fn record(&mut self, threads: usize, seconds_per_update: f64) {
        if !seconds_per_update.is_finite() || seconds_per_update <= 0.0 {
            return;
        }
        let ema = |old: Option<f64>| {
            Some(old.map_or(seconds_per_update, |o| o + EMA * (seconds_per_update - o)))
        };
        if threads <= 1 {
            self.alone_s = ema(self.alone_s);
            self.alone_left = self.alone_left.saturating_sub(1);
            if self.since_refresh >= REFRESH_STEPS {
                self.since_refresh = 0;
            }
            return;
        }
        self.team_s = ema(self.team_s);
        self.team_steps += 1;
        self.since_refresh += 1;
        if let (Some(alone), Some(team)) = (self.alone_s, self.team_s)
            && self.team_steps >= 4
        {
            if team * MIN_SPEEDUP > alone {
                self.failures = (self.failures + 1).min(6);
                self.alone_left = 16 << self.failures.saturating_sub(1);
                self.team_s = None;
                self.team_steps = 0;
            } else {
                self.failures = 0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Drive the policy for `steps` steps where one thread costs `alone` and the team `team`
    /// seconds per update; returns the thread counts it chose.
    fn drive(p: &mut TeamPolicy, steps: usize, alone: f64, team: f64) -> Vec<usize> {
        (0..steps)
            .map(|_| {
                let t = p.threads(2);
                p.record(t, if t == 1 { alone } else { team });
                t
            })
            .collect()
    }

    #[test]
    fn policy_keeps_a_team_that_pays_and_drops_one_that_does_not() {
        let mut p = TeamPolicy::default();
        // Calibration step alone, then the team (2× faster) for good, but for one refresh step
        // alone every 256 team steps.
        let t = drive(&mut p, 600, 1e-8, 0.5e-8);
        assert_eq!(t[0], 1);
        assert!(t[1..257].iter().all(|&n| n == 2));
        assert_eq!(t[257], 1);
        assert_eq!(t.iter().filter(|&&n| n == 1).count(), 3);
        // A loaded machine: the team is slower than one thread. After four team steps it steps
        // alone for 16, then 32, 64 … steps between tries.
        let t = drive(&mut p, 400, 1e-8, 3e-8);
        let team = t.iter().filter(|&&n| n == 2).count();
        assert!(team <= 4 * 5, "{team} team steps out of 400");
        // The load goes away: within a few hundred steps the team is back.
        let t = drive(&mut p, 1200, 1e-8, 0.5e-8);
        assert!(t[1000..].iter().filter(|&&n| n == 2).count() > 190);
        // One thread allowed: always alone.
        let mut q = TeamPolicy::default();
        assert!(drive(&mut q, 10, 1e-8, 0.5e-8).contains(&1));
        assert_eq!(q.threads(1), 1);
    }
}
