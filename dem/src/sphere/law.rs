//! The 3D contact laws: sphere–sphere ([`SphereLaw`]) and sphere–wall ([`SphereWallLaw`]).
//! Same units and conventions as the 2D [`crate::ContactLaw`]; the solver parameters are the
//! 2D [`crate::SolverParams`] (gravity acts along −z in 3D).

use serde::{Deserialize, Serialize};

use crate::error::{Result, non_negative};
use crate::params::{RollingLever, RollingLoad};
use crate::sphere::local::Coefficients;

/// The sphere–sphere contact law (DEM.md sections 3 and 9): Signorini with the cohesive shift of
/// LMGC90's `IQS_WET_DS_CLB`, Coulomb friction on the tangential disc, rolling friction on the
/// rolling disc and torsion (twisting) friction on an interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SphereLaw {
    /// Coulomb friction coefficient μ (dimensionless). Typical 0.3–0.5. Bound: `|P_t| ≤ μ P'`.
    pub friction: f64,
    /// Rolling-friction coefficient μ_r (dimensionless, × the lever arm). Typical 0.1; 0 lets
    /// spheres roll freely. Bound: `|M_r| ≤ μ_r r_roll P'`.
    pub rolling_friction: f64,
    /// Torsion-friction coefficient μ_t (dimensionless, × the lever arm). Typical 0–0.1; raises
    /// the porosity like rolling friction (Bartels et al. 2005). Bound: `|M_tor| ≤ μ_t r_roll P'`.
    pub torsion_friction: f64,
    /// Lever arm r_roll of the rolling and torsion bounds.
    pub rolling_lever: RollingLever,
    /// Load P' (N + F_C, default) or N alone in the rolling and torsion bounds.
    pub rolling_load: RollingLoad,
    /// Cohesion force F_C (force), a constant pull within [`Self::cohesion_range`]. Typical 1
    /// (the force unit); 0 switches cohesion off.
    pub cohesion_force: f64,
    /// Cohesion range d_c (length). Typical 1e-3–1e-2 r; opening a contact costs `F_C · d_c`.
    pub cohesion_range: f64,
}

impl Default for SphereLaw {
    fn default() -> Self {
        Self {
            friction: 0.3,
            rolling_friction: 0.1,
            torsion_friction: 0.1,
            rolling_lever: RollingLever::Radius,
            rolling_load: RollingLoad::Shifted,
            cohesion_force: 1.0,
            cohesion_range: 0.01,
        }
    }
}

impl SphereLaw {
    /// Check every field; the error names the field.
    pub fn validate(&self) -> Result<()> {
        non_negative("sphere_law.friction", self.friction)?;
        non_negative("sphere_law.rolling_friction", self.rolling_friction)?;
        non_negative("sphere_law.torsion_friction", self.torsion_friction)?;
        non_negative("sphere_law.cohesion_force", self.cohesion_force)?;
        non_negative("sphere_law.cohesion_range", self.cohesion_range)?;
        Ok(())
    }

    /// Lever arm of a pair of radii `ra`, `rb` (length).
    pub fn lever(&self, ra: f64, rb: f64) -> f64 {
        // The lever does not depend on the step length.
        self.coefficients(0.0).lever(ra, rb)
    }

    /// The coefficients of a step of length `dt` (time).
    pub(crate) fn coefficients(&self, dt: f64) -> Coefficients {
        Coefficients {
            mu: self.friction,
            roll: self.rolling_friction,
            twist: self.torsion_friction,
            normal_only: self.rolling_load == RollingLoad::NormalOnly,
            reduced_lever: self.rolling_lever == RollingLever::ReducedRadius,
            cohesion_impulse: self.cohesion_force * dt,
        }
    }
}

/// The sphere–wall contact law. Walls are frictionless and non-cohesive by default (greased
/// membranes) \[A\]; the lever arm is the sphere radius.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SphereWallLaw {
    /// Coulomb friction coefficient (dimensionless). Default 0.
    pub friction: f64,
    /// Rolling-friction coefficient (dimensionless, × radius). Default 0.
    pub rolling_friction: f64,
    /// Torsion-friction coefficient (dimensionless, × radius). Default 0.
    pub torsion_friction: f64,
    /// Whether walls pull spheres with the sphere law's F_C within its d_c. Default false.
    pub cohesive: bool,
}

impl Default for SphereWallLaw {
    fn default() -> Self {
        Self {
            friction: 0.0,
            rolling_friction: 0.0,
            torsion_friction: 0.0,
            cohesive: false,
        }
    }
}

impl SphereWallLaw {
    /// Check every field; the error names the field.
    pub fn validate(&self) -> Result<()> {
        non_negative("sphere_wall_law.friction", self.friction)?;
        non_negative("sphere_wall_law.rolling_friction", self.rolling_friction)?;
        non_negative("sphere_wall_law.torsion_friction", self.torsion_friction)?;
        Ok(())
    }

    /// The wall law's coefficients (the load convention is the sphere law's).
    pub(crate) fn coefficients(&self, law: &SphereLaw, dt: f64) -> Coefficients {
        Coefficients {
            mu: self.friction,
            roll: self.rolling_friction,
            twist: self.torsion_friction,
            normal_only: law.rolling_load == RollingLoad::NormalOnly,
            // A wall contact's lever is the sphere radius and its shift is its own.
            reduced_lever: false,
            cohesion_impulse: law.cohesion_force * dt,
        }
    }
}
