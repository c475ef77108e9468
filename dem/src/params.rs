//! Material (contact law) and solver parameters.
//!
//! DEM units throughout: lengths in units of the disc radius scale `r`, forces in units of the
//! cohesion-force scale, masses in units of the disc mass. A 2D "stress" `σ` is a force per
//! length. Dimensionless quantities say so in their docs. Every default below is tagged
//! **[A]** (our interpretation, see `docs/DEM.md`) unless the spec fixes it.

use serde::{Deserialize, Serialize};

use crate::error::{Result, finite, non_negative, positive};

/// Lever arm of the rolling-friction torque bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum RollingLever {
    /// The radius of the disc (mean of the two radii for a disc pair) [A, default].
    #[default]
    Radius,
    /// The reduced radius `ri rj / (ri + rj)` (half the radius for identical discs).
    ReducedRadius,
}

/// Which load bounds rolling friction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum RollingLoad {
    /// The shifted normal impulse `P' = N + F_C Δt` [A, default].
    #[default]
    Shifted,
    /// The normal impulse `N` alone (clamped at 0).
    NormalOnly,
}

/// The disc–disc contact law (DEM.md section 3; LMGC90's `IQS_WET_DS_CLB` plus rolling friction).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactLaw {
    /// Coulomb friction coefficient μ (dimensionless). Typical 0.3–0.5; larger gives looser
    /// packings. Bound: `|P_t| ≤ μ P'`.
    pub friction: f64,
    /// Rolling-friction coefficient μ_r (dimensionless, multiplies the lever arm). Typical 0.1;
    /// 0 lets discs roll freely (pores collapse more easily).
    pub rolling_friction: f64,
    /// Lever arm convention for rolling friction.
    pub rolling_lever: RollingLever,
    /// Load convention for rolling friction.
    pub rolling_load: RollingLoad,
    /// Cohesion force F_C (force). Acts as a constant pull within [`Self::cohesion_range`].
    /// Typical 1 (the force unit); 0 switches cohesion off.
    pub cohesion_force: f64,
    /// Cohesion range d_c (length, gap at which the pull stops). Typical 1e-3–1e-2 r; opening a
    /// contact costs `F_C · d_c`.
    pub cohesion_range: f64,
}

impl Default for ContactLaw {
    fn default() -> Self {
        Self {
            friction: 0.3,
            rolling_friction: 0.1,
            rolling_lever: RollingLever::Radius,
            rolling_load: RollingLoad::Shifted,
            cohesion_force: 1.0,
            cohesion_range: 0.01,
        }
    }
}

impl ContactLaw {
    /// Check every field; the error names the field.
    pub fn validate(&self) -> Result<()> {
        non_negative("contact.friction", self.friction)?;
        non_negative("contact.rolling_friction", self.rolling_friction)?;
        non_negative("contact.cohesion_force", self.cohesion_force)?;
        non_negative("contact.cohesion_range", self.cohesion_range)?;
        Ok(())
    }
}

/// The disc–wall contact law. Walls are frictionless and non-cohesive by default (greased
/// membranes) [A].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WallLaw {
    /// Coulomb friction coefficient of disc–wall contacts (dimensionless). Default 0.
    pub friction: f64,
    /// Rolling-friction coefficient of disc–wall contacts (dimensionless, × disc radius). Default 0.
    pub rolling_friction: f64,
    /// Whether walls attract discs with the disc–disc cohesion force and range. Default false.
    pub cohesive: bool,
}

impl Default for WallLaw {
    fn default() -> Self {
        Self {
            friction: 0.0,
            rolling_friction: 0.0,
            cohesive: false,
        }
    }
}

impl WallLaw {
    /// Check every field.
    pub fn validate(&self) -> Result<()> {
        non_negative("wall_law.friction", self.friction)?;
        non_negative("wall_law.rolling_friction", self.rolling_friction)?;
        Ok(())
    }
}

/// Order of the contacts within one Gauss–Seidel sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum SweepOrder {
    /// A fresh seeded shuffle at the start of every step [default: unbiased].
    #[default]
    ShuffledPerStep,
    /// A fresh seeded shuffle before every iteration (slowest, least biased).
    ShuffledPerIteration,
    /// Cell-list (spatial) order: fastest, slightly biased.
    Spatial,
}

/// Which velocity norm C2 uses (LMGC90's names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum VelocityNorm {
    /// C2 off.
    #[default]
    Off,
    /// Quadratic: `sqrt(Σ|Δu|²) / sqrt(Σ|u|² + n v_floor²)` (may stop early when one new
    /// contact appears).
    Quad,
    /// Maximum: `max|Δu| / sqrt(⟨|u|²⟩ + v_floor²)`.
    Maxm,
}

/// Convergence criteria of the Gauss–Seidel loop (DEM.md section 4). A step converges when all
/// enabled criteria hold after one full sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Convergence {
    /// C1: relative impulse change `Σ|ΔP| / Σ|P|` of one sweep (dimensionless). Typical 1e-4–1e-6;
    /// smaller is more accurate and costs iterations.
    pub impulse_tolerance: f64,
    /// C1: mean newly predicted overlap per contact, in units of the mean radius (dimensionless).
    /// Default 1e-6.
    pub overlap_tolerance: f64,
    /// C2 variant.
    pub velocity_norm: VelocityNorm,
    /// C2 tolerance (dimensionless). Typical 1e-4.
    pub velocity_tolerance: f64,
    /// Velocity floor of C2 (velocity) so a resting packing does not divide by zero. Default 1e-9.
    pub velocity_floor: f64,
    /// Minimum number of sweeps before a convergence test can succeed. Default 2.
    pub min_iterations: u32,
}

impl Default for Convergence {
    fn default() -> Self {
        Self {
            impulse_tolerance: 1e-5,
            overlap_tolerance: 1e-6,
            velocity_norm: VelocityNorm::Off,
            velocity_tolerance: 1e-4,
            velocity_floor: 1e-9,
            min_iterations: 2,
        }
    }
}

/// Time stepping and solver parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// Time step Δt (time). Typical 1e-3–1e-2 in units of `sqrt(m r / F)`; halving it must not
    /// change quasi-static results (S5).
    pub time_step: f64,
    /// Iteration cap it_max per step. Typical 50–500; a finite cap acts like a finite sound speed.
    pub max_iterations: u32,
    /// Sweep order.
    pub sweep_order: SweepOrder,
    /// Convergence criteria.
    pub convergence: Convergence,
    /// Minimum alert distance (length): pairs with a gap below it become candidate contacts. The
    /// solver always uses at least `d_c + 2 v_max Δt` (times a safety factor 2 on the motion).
    pub alert_distance: f64,
    /// Gravity (acceleration, along −y). Default 0: compaction runs are gravity-free [A].
    pub gravity: f64,
    /// Number of vertical strips of the domain split used for the parallel sweep (≥ 1). Results
    /// depend on it but not on the number of threads; 1 disables the split.
    pub strips: u32,
    /// Seed of the sweep shuffles.
    pub seed: u64,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            time_step: 5e-3,
            max_iterations: 200,
            sweep_order: SweepOrder::ShuffledPerStep,
            convergence: Convergence::default(),
            alert_distance: 0.0,
            gravity: 0.0,
            strips: 1,
            seed: 1,
        }
    }
}

impl SolverParams {
    /// Check every field.
    pub fn validate(&self) -> Result<()> {
        positive("solver.time_step", self.time_step)?;
        if self.max_iterations == 0 {
            return Err(crate::DemError::InvalidParameter {
                name: "solver.max_iterations",
                value: 0.0,
                requirement: "must be >= 1",
            });
        }
        if self.strips == 0 {
            return Err(crate::DemError::InvalidParameter {
                name: "solver.strips",
                value: 0.0,
                requirement: "must be >= 1",
            });
        }
        positive(
            "solver.convergence.impulse_tolerance",
            self.convergence.impulse_tolerance,
        )?;
        positive(
            "solver.convergence.overlap_tolerance",
            self.convergence.overlap_tolerance,
        )?;
        positive(
            "solver.convergence.velocity_tolerance",
            self.convergence.velocity_tolerance,
        )?;
        positive(
            "solver.convergence.velocity_floor",
            self.convergence.velocity_floor,
        )?;
        non_negative("solver.alert_distance", self.alert_distance)?;
        finite("solver.gravity", self.gravity)?;
        Ok(())
    }
}
