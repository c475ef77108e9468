//! The standard benchmark problem (`biax dem bench`): a plain ballistic deposit compacted at
//! x = 1 to static, timed on a given number of threads.

use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result};
use crate::experiment::{CompactionParams, compact_world, compaction_world, mean_radius};
use crate::generators::BallisticDeposition;
use crate::params::Convergence;

/// The benchmark problem.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BenchProblem {
    /// The deposit (default: 10⁴ discs, width 200, r_capt = 2).
    pub deposit: BallisticDeposition,
    /// x = F_C / (σ r) of the compaction (dimensionless). Default 1.
    pub x: f64,
    /// Compaction parameters (strips = 4 so the parallel split is used on any thread count;
    /// it_max 100, C1 alone at 1e-5, the benchmark's fixed workload).
    pub params: CompactionParams,
}

impl Default for BenchProblem {
    fn default() -> Self {
        let mut params = CompactionParams::default();
        params.solver.strips = 4;
        // A fixed workload, so its figures compare across versions: the compaction's
        // settings before they became converged ones (it_max 100, C1 1e-5, no C2).
        params.solver.max_iterations = 100;
        params.solver.convergence = Convergence::default();
        Self {
            deposit: BallisticDeposition {
                count: 10_000,
                width: 200.0,
                radius: 1.0,
                capture_radius: 2.0,
                seed: 1,
            },
            x: 1.0,
            params,
        }
    }
}

/// Figures of one benchmark run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// Threads used.
    pub threads: usize,
    /// Wall time of the compaction (s).
    pub wall_time_s: f64,
    /// Steps to static (or to the budget).
    pub steps: u64,
    /// Whether static was reached.
    pub reached_static: bool,
    /// Mean Gauss–Seidel sweeps per step.
    pub mean_iterations: f64,
    /// Share of the steps that stopped at the iteration cap unconverged (dimensionless).
    pub capped_fraction: f64,
    /// Local contact solves.
    pub contact_updates: u64,
    /// Local contact solves per second of solver time.
    pub updates_per_s_solver: f64,
    /// Local contact solves per second of total wall time.
    pub updates_per_s_total: f64,
    /// Final porosity (dimensionless).
    pub porosity: f64,
    /// Golden hash of the final state.
    pub state_hash: String,
    /// Estimated heap memory per disc (bytes).
    pub bytes_per_disc: f64,
    /// Wall time per stage over the run (s): neighbour search, contact update, solve, integrate.
    pub stage_times_s: [f64; 4],
    /// Steps that ran on the team of threads (the rest alone: calibration, or the team did
    /// not pay off on a loaded machine).
    pub team_steps: u64,
}

/// Run the benchmark on `threads` threads (a fresh rayon pool).
pub fn run(problem: &BenchProblem, threads: usize) -> Result<BenchReport> {
    let config = problem.deposit.generate()?;
    let r = mean_radius(&config);
    let stress = problem.params.contact_law.cohesion_force / (problem.x * r);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| DemError::InvalidConfiguration(format!("thread pool: {e}")))?;
    pool.install(|| {
        let mut w = compaction_world(&config, stress, &problem.params)?;
        let start = std::time::Instant::now();
        let res = compact_world(&mut w, stress, &problem.params)?;
        let total = start.elapsed().as_secs_f64();
        let t = w.totals();
        Ok(BenchReport {
            threads,
            wall_time_s: total,
            steps: res.steps,
            reached_static: res.reached_static,
            mean_iterations: res.mean_iterations,
            capped_fraction: res.capped_fraction,
            contact_updates: res.contact_updates,
            updates_per_s_solver: t.contact_updates as f64 / t.time_solve_s.max(1e-12),
            updates_per_s_total: res.contact_updates as f64 / total,
            porosity: res.porosity,
            state_hash: w.state_hash(),
            bytes_per_disc: w.memory_bytes() as f64 / w.discs.len().max(1) as f64,
            stage_times_s: [
                t.time_neighbour_s,
                t.time_contacts_s,
                t.time_solve_s,
                t.time_integrate_s,
            ],
            team_steps: t.team_steps,
        })
    })
}

/// User plus system CPU time of this process so far (s), from `/proc/self/stat` (clock ticks
/// of 1/100 s, the Linux default); NaN where that file does not exist.
pub fn process_cpu_time_s() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the command name (which may hold spaces, hence the last ')'): utime and
    // stime are the 12th and 13th.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest
        .split_whitespace()
        .skip(11)
        .take(2)
        .filter_map(|v| v.parse().ok())
        .collect();
    if f.len() == 2 {
        (f[0] + f[1]) / 100.0
    } else {
        f64::NAN
    }
}
