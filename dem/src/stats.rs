//! What a step reports: its counters and timings ([`StepStats`]), their sums over a world's
//! life ([`StepTotals`]), the outcome of a run to a static packing ([`RunReport`]) and the
//! contacts of the last step as measurements see them ([`ContactRecord`]).

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::pipeline::solve;

/// One disc–disc contact of the last step, as measurements see it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactRecord {
    /// First disc (lower index).
    pub i: u32,
    /// Second disc.
    pub j: u32,
    /// Gap at the start of the step (length; negative = overlap).
    pub gap: f64,
    /// Branch vector from i to j (minimal image; length).
    pub branch: [f64; 2],
    /// Force on j along the normal (force; negative = cohesive tension).
    pub normal_force: f64,
    /// Force on j along `t = (−n_y, n_x)` (force).
    pub tangential_force: f64,
    /// Rolling torque on j (force × length).
    pub rolling_torque: f64,
    /// Whether the tangential impulse sits at the Coulomb bound `μ P'` (and `P' > 0`).
    pub sliding: bool,
    /// Whether the rolling impulse sits at its bound (and the bound is > 0).
    pub rolling: bool,
    /// Whether cohesion was active (gap ≤ d_c at the step start).
    pub cohesive: bool,
    /// Whether the contact was closed: it carried a normal impulse beyond cohesion's pull
    /// (P' > 0). A pair within the cohesive range but apart only pulls with F_C.
    pub touching: bool,
}

/// Counters of one step (names carry units where they have one).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    /// Candidate disc–disc contacts (gap below the alert distance).
    pub pair_contacts: usize,
    /// Candidate disc–wall contacts.
    pub wall_contacts: usize,
    /// Gauss–Seidel sweeps done.
    pub iterations: u32,
    /// Whether the convergence criteria were met before the cap.
    pub converged: bool,
    /// Local solves done (contacts × sweeps).
    pub contact_updates: u64,
    /// C1 relative impulse change of the last sweep (dimensionless).
    pub impulse_change: f64,
    /// C1 mean newly predicted overlap of the last sweep, over the mean radius (dimensionless).
    pub mean_overlap: f64,
    /// C2 Quad norm of the last sweep (dimensionless).
    pub quad_norm: f64,
    /// C2 Maxm norm of the last sweep (dimensionless).
    pub max_norm: f64,
    /// Alert distance used (length).
    pub alert_distance: f64,
    /// Wall time of the neighbour search (s).
    pub time_neighbour_s: f64,
    /// Wall time of the contact update and warm start (s).
    pub time_contacts_s: f64,
    /// Wall time of the Gauss–Seidel solve (s).
    pub time_solve_s: f64,
    /// Wall time of the integration and bookkeeping (s).
    pub time_integrate_s: f64,
    /// Threads the step ran on (a split domain uses a team while it pays off; the result does
    /// not depend on it).
    #[serde(default)]
    pub threads: usize,
}

impl StepStats {
    /// The counters of a step from its solve, its alert distance and the instants at which
    /// its stages began: neighbours, contacts, sweeps, bookkeeping, and when it ended.
    pub(crate) fn of(solved: &solve::Report, alert_distance: f64, t: [Instant; 5]) -> Self {
        let mut stats = StepStats {
            pair_contacts: solved.pair_contacts,
            wall_contacts: solved.wall_contacts,
            iterations: solved.iterations,
            converged: solved.converged,
            contact_updates: solved.contact_updates,
            alert_distance,
            time_neighbour_s: (t[1] - t[0]).as_secs_f64(),
            time_contacts_s: (t[2] - t[1]).as_secs_f64(),
            time_solve_s: (t[3] - t[2]).as_secs_f64(),
            time_integrate_s: (t[4] - t[3]).as_secs_f64(),
            threads: solved.threads,
            ..Default::default()
        };
        if let Some(v) = solved.verdict {
            stats.impulse_change = v.impulse_change;
            stats.mean_overlap = v.mean_overlap;
            stats.quad_norm = v.quad_norm;
            stats.max_norm = v.max_norm;
        }
        stats
    }
}

/// Counters summed over all steps since the world was built or loaded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepTotals {
    /// Steps.
    pub steps: u64,
    /// Gauss–Seidel sweeps.
    pub iterations: u64,
    /// Local contact solves.
    pub contact_updates: u64,
    /// Neighbour search time (s).
    pub time_neighbour_s: f64,
    /// Contact update time (s).
    pub time_contacts_s: f64,
    /// Solver time (s).
    pub time_solve_s: f64,
    /// Integration time (s).
    pub time_integrate_s: f64,
    /// Steps that ran on more than one thread.
    #[serde(default)]
    pub team_steps: u64,
    /// Steps whose sweeps stopped at the iteration cap without meeting the convergence
    /// criteria (the cap is a safety net: a converged run has few or none).
    #[serde(default)]
    pub capped_steps: u64,
}

impl StepTotals {
    /// Add one step's counters.
    pub(crate) fn add(&mut self, stats: &StepStats) {
        self.steps += 1;
        self.iterations += stats.iterations as u64;
        self.contact_updates += stats.contact_updates;
        self.time_neighbour_s += stats.time_neighbour_s;
        self.time_contacts_s += stats.time_contacts_s;
        self.time_solve_s += stats.time_solve_s;
        self.time_integrate_s += stats.time_integrate_s;
        self.team_steps += u64::from(stats.threads > 1);
        self.capped_steps += u64::from(!stats.converged);
    }
}

/// Outcome of [`World::run_until_static`](crate::World::run_until_static).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// Steps done.
    pub steps: u64,
    /// Whether the static criteria were met (else the step budget ran out).
    pub reached_static: bool,
    /// Total Gauss–Seidel sweeps.
    pub iterations: u64,
    /// Total local solves.
    pub contact_updates: u64,
    /// Steps that stopped at the iteration cap unconverged.
    pub capped_steps: u64,
    /// Wall time (s).
    pub wall_time_s: f64,
}
