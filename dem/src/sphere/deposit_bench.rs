//! The 3D benchmark problem (`biax dem bench --dim 3`): a plain ballistic deposit of
//! 10⁴ spheres compacted at x₃ = 1 to static, with the 2D benchmark's pinned solver settings
//! (it_max 100, C1 1e-5, no C2) so the figures compare across dimensions and versions, on a
//! fresh pool of a given number of threads. Prints nothing itself.

use serde::{Deserialize, Serialize};

use crate::bench::process_cpu_time_s;
use crate::error::{DemError, Result};
use crate::params::Convergence;
use crate::sphere::experiment::{
    SphereCompactionParams, SphereCompactionResult, compact_world, compaction_world, stress_of,
};
use crate::sphere::generators::SphereDeposition;

/// The problem.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphereDepositBench {
    /// The deposit (default 10⁴ spheres, 30 r × 30 r, r_capt 2, seed 1).
    pub deposit: SphereDeposition,
    /// x₃ = F_C / (σ r²) of the compaction (default 1).
    pub x: f64,
    /// The compaction (default: it_max 100, C1 1e-5 without C2, 4 strips along x).
    pub params: SphereCompactionParams,
}

impl Default for SphereDepositBench {
    fn default() -> Self {
        let mut params = SphereCompactionParams::default();
        params.solver.max_iterations = 100;
        params.solver.convergence = Convergence::default();
        params.solver.strips = 4;
        Self {
            deposit: SphereDeposition {
                count: 10_000,
                lx: 30.0,
                ly: 30.0,
                capture_radius: 2.0,
                ..Default::default()
            },
            x: 1.0,
            params,
        }
    }
}

/// Figures of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SphereDepositBenchReport {
    /// Threads of the pool.
    pub threads: usize,
    /// Steps on which the team of all threads swept (the rest ran alone).
    pub team_steps: u64,
    /// Box solid fraction of the deposit as built.
    pub as_built_solid_fraction: f64,
    /// The compaction's result (steps, sweeps, capped share, ε, static).
    pub result: SphereCompactionResult,
    /// Wall time of the compaction (s).
    pub wall_time_s: f64,
    /// Process CPU time of the compaction (s; NaN without `/proc`).
    pub cpu_time_s: f64,
    /// Local solves per second of sweep time.
    pub updates_per_s_solver: f64,
    /// Local solves per wall-clock second of the whole compaction.
    pub updates_per_s_total: f64,
    /// Wall time per stage (s): neighbour search, contact update, solve, integrate.
    pub stage_times_s: [f64; 4],
    /// Estimated heap memory per sphere at the end (bytes).
    pub bytes_per_sphere: f64,
    /// The most estimated heap memory per sphere after any step (bytes).
    pub peak_bytes_per_sphere: f64,
    /// Golden hash of the final state (the same on any thread count).
    pub state_hash: String,
}

impl SphereDepositBench {
    /// Build the deposit and compact it on a fresh pool of `threads` threads; with more than
    /// one, every step of the split domain runs on the team (a measurement of the team, not
    /// of the adaptive choice).
    pub fn run(&self, threads: usize) -> Result<SphereDepositBenchReport> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| DemError::InvalidConfiguration(format!("thread pool: {e}")))?;
        pool.install(|| self.run_here(threads > 1))
    }

    fn run_here(&self, always_team: bool) -> Result<SphereDepositBenchReport> {
        let c = self.deposit.generate()?;
        let stress = stress_of(&c, self.x, &self.params);
        let mut w = compaction_world(&c, stress, &self.params)?;
        w.set_always_team(always_team);
        let cpu = process_cpu_time_s();
        let start = std::time::Instant::now();
        let result = compact_world(&mut w, stress, &self.params)?;
        let wall = start.elapsed().as_secs_f64();
        let t = *w.totals();
        Ok(SphereDepositBenchReport {
            threads: rayon::current_num_threads(),
            team_steps: t.team_steps,
            as_built_solid_fraction: c.box_solid_fraction(),
            result,
            wall_time_s: wall,
            cpu_time_s: process_cpu_time_s() - cpu,
            updates_per_s_solver: t.contact_updates as f64 / t.time_solve_s.max(1e-12),
            updates_per_s_total: t.contact_updates as f64 / wall.max(1e-12),
            stage_times_s: [
                t.time_neighbour_s,
                t.time_contacts_s,
                t.time_solve_s,
                t.time_integrate_s,
            ],
            bytes_per_sphere: w.memory_bytes() as f64 / w.spheres.len().max(1) as f64,
            peak_bytes_per_sphere: w.peak_memory_bytes() as f64 / w.spheres.len().max(1) as f64,
            state_hash: w.state_hash(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small problem gives the same state on one and on two threads.
    #[test]
    fn the_same_state_on_one_and_two_threads() {
        let mut b = SphereDepositBench::default();
        b.deposit.count = 150;
        b.deposit.lx = 8.0;
        b.deposit.ly = 8.0;
        b.x = 10.0;
        b.params.max_steps = 300;
        let one = b.run(1).unwrap();
        let two = b.run(2).unwrap();
        assert_eq!(one.state_hash, two.state_hash);
        assert_eq!(one.result.steps, two.result.steps);
        assert!(one.result.contact_updates > 0);
        assert_eq!(two.threads, 2);
        assert!(two.team_steps > 0 && one.team_steps == 0);
    }
}
