//! A benchmark of the 3D core: a jittered lattice of a few thousand spheres compacted under a
//! piston for a fixed number of steps, timed on one core or, with `solver.strips` > 1, on a
//! pool of threads. Prints nothing itself; see `examples/sphere_bench.rs`.

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::bench::process_cpu_time_s;
use crate::error::{DemError, Result, positive};
use crate::measure::Packing;
use crate::params::SolverParams;
use crate::sphere::boundary::{Face, Periodicity, SphereWall};
use crate::sphere::law::{SphereLaw, SphereWallLaw};
use crate::sphere::measure::box_packing;
use crate::sphere::world::SphereWorld;

/// The benchmark problem.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphereBench {
    /// Spheres per side of each layer (the box is periodic in x and y). Default 16.
    pub per_side: usize,
    /// Layers (default 12: 3072 spheres).
    pub layers: usize,
    /// Piston stress σ (force per area); x = F_C / (σ r²). Default 1.
    pub stress: f64,
    /// Steps timed. Default 1000 (the packing is then mostly compacted).
    pub steps: u64,
    /// Sphere law.
    pub law: SphereLaw,
    /// Solver (Δt 0.01, it_max 200 by default).
    pub solver: SolverParams,
    /// Seed of the lattice jitter.
    pub seed: u64,
}

impl Default for SphereBench {
    fn default() -> Self {
        Self {
            per_side: 16,
            layers: 12,
            stress: 1.0,
            steps: 1000,
            law: SphereLaw::default(),
            solver: SolverParams {
                time_step: 0.01,
                max_iterations: 200,
                ..Default::default()
            },
            seed: 1,
        }
    }
}

/// Figures of one benchmark run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SphereBenchReport {
    /// Spheres.
    pub spheres: usize,
    /// Steps done.
    pub steps: u64,
    /// Mean candidate contacts per step (pairs and walls).
    pub mean_contacts: f64,
    /// Mean Gauss–Seidel sweeps per step.
    pub mean_iterations: f64,
    /// Steps stopped at the iteration cap.
    pub capped_steps: u64,
    /// Local contact solves.
    pub contact_updates: u64,
    /// Local solves per second of solver (sweep) time.
    pub updates_per_s_solver: f64,
    /// Local solves per second of the whole step.
    pub updates_per_s_total: f64,
    /// Wall time of the steps (s).
    pub wall_time_s: f64,
    /// Wall time per stage (s): neighbour search, contact update, solve, integrate.
    pub stage_times_s: [f64; 4],
    /// Candidate contacts per sphere in the last step (what the memory figure holds).
    pub final_contacts_per_sphere: f64,
    /// Estimated heap memory per sphere (bytes), world and scratch.
    pub bytes_per_sphere: f64,
    /// Solid fraction of the box at the end.
    pub packing: Packing,
    /// Golden hash of the final state.
    pub state_hash: String,
    /// Threads the run was allowed (the size of its rayon pool).
    pub threads: usize,
    /// Steps that swept on a team of threads (a split domain, `solver.strips` > 1).
    pub team_steps: u64,
    /// CPU time of the whole process during the steps (s; every thread's, the other threads
    /// of the process included), where the platform tells it (Linux), else NaN.
    pub cpu_time_s: f64,
}

impl SphereBench {
    /// The initial world: spheres of radius 1 and mass 1 on a cubic lattice of spacing 2.3,
    /// each jittered by up to ±0.15 per axis (no overlaps), under a piston of one layer's mass.
    pub fn world(&self) -> Result<SphereWorld> {
        positive("bench.per_side", self.per_side as f64)?;
        positive("bench.layers", self.layers as f64)?;
        let a = 2.3;
        let l = a * self.per_side as f64;
        let top = a * self.layers as f64 + 0.2;
        let mass = (self.per_side * self.per_side) as f64;
        let mut w = SphereWorld::new(
            Periodicity::xy(l, l),
            vec![
                SphereWall::fixed(Face::Bottom, 0.0),
                SphereWall::piston(Face::Top, top, mass, self.stress),
            ],
            self.law,
            SphereWallLaw::default(),
            self.solver,
        )?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let mut jitter = || 0.3 * (rng.random::<f64>() - 0.5);
        for k in 0..self.layers {
            for i in 0..self.per_side {
                for j in 0..self.per_side {
                    let c = [
                        a * (i as f64 + 0.5) + jitter(),
                        a * (j as f64 + 0.5) + jitter(),
                        a * (k as f64 + 0.5) + 0.1 + jitter(),
                    ];
                    w.add_sphere(c, 1.0, 1.0)?;
                }
            }
        }
        Ok(w)
    }

    /// Build the world and time `steps` steps of its compaction on the current rayon pool
    /// (a split domain steps on a team while it pays off, see [`SphereWorld::set_always_team`]).
    pub fn run(&self) -> Result<SphereBenchReport> {
        self.run_steps(false)
    }

    /// The same on a fresh pool of `threads` threads; `always_team`: every split step on the
    /// team of all of them, even where the machine is loaded (a measurement of the team).
    pub fn run_on(&self, threads: usize, always_team: bool) -> Result<SphereBenchReport> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| DemError::InvalidConfiguration(format!("thread pool: {e}")))?;
        pool.install(|| self.run_steps(always_team))
    }

    fn run_steps(&self, always_team: bool) -> Result<SphereBenchReport> {
        let mut w = self.world()?;
        w.set_always_team(always_team);
        let cpu = process_cpu_time_s();
        let start = std::time::Instant::now();
        let mut contacts = 0usize;
        for _ in 0..self.steps {
            let s = w.step()?;
            contacts += s.pair_contacts + s.wall_contacts;
        }
        let wall = start.elapsed().as_secs_f64();
        let t = *w.totals();
        let n = w.spheres.len();
        Ok(SphereBenchReport {
            spheres: n,
            steps: t.steps,
            mean_contacts: contacts as f64 / t.steps.max(1) as f64,
            mean_iterations: t.iterations as f64 / t.steps.max(1) as f64,
            capped_steps: t.capped_steps,
            contact_updates: t.contact_updates,
            updates_per_s_solver: t.contact_updates as f64 / t.time_solve_s.max(1e-12),
            updates_per_s_total: t.contact_updates as f64 / wall.max(1e-12),
            wall_time_s: wall,
            stage_times_s: [
                t.time_neighbour_s,
                t.time_contacts_s,
                t.time_solve_s,
                t.time_integrate_s,
            ],
            final_contacts_per_sphere: (w.last_stats().pair_contacts + w.last_stats().wall_contacts)
                as f64
                / n.max(1) as f64,
            bytes_per_sphere: w.memory_bytes() as f64 / n.max(1) as f64,
            packing: box_packing(&w)?,
            state_hash: w.state_hash(),
            threads: rayon::current_num_threads(),
            team_steps: t.team_steps,
            cpu_time_s: process_cpu_time_s() - cpu,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_small_benchmark_runs_and_counts() {
        let b = SphereBench {
            per_side: 4,
            layers: 3,
            steps: 60,
            ..Default::default()
        };
        let r = b.run().unwrap();
        assert_eq!(r.spheres, 48);
        assert_eq!(r.steps, 60);
        assert!(r.contact_updates > 0 && r.updates_per_s_solver > 0.0);
        // At least the spheres' own arrays and solver bodies.
        assert!(r.bytes_per_sphere > 136.0 + 64.0, "{}", r.bytes_per_sphere);
        assert!(r.packing.solid_fraction > 0.2, "{:?}", r.packing);
    }
}
