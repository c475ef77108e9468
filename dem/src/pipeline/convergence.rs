//! The convergence test of the Gauss–Seidel sweeps (`docs/DEM.md`): C1 on the relative impulse
//! change and the mean predicted overlap, C2 (optional) on a velocity norm.

use crate::contact::SweepNorms;
use crate::params::{Convergence, VelocityNorm};

/// The criteria of one step, with the length scale of the overlap criterion.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Judge {
    pub convergence: Convergence,
    /// Mean disc radius (length).
    pub mean_radius: f64,
}

/// The criteria's values after a sweep.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Verdict {
    /// C1 relative impulse change (dimensionless).
    pub impulse_change: f64,
    /// C1 mean predicted overlap over the mean radius (dimensionless).
    pub mean_overlap: f64,
    /// C2 Quad norm (dimensionless).
    pub quad_norm: f64,
    /// C2 Maxm norm (dimensionless).
    pub max_norm: f64,
    /// Whether the sweeps may stop.
    pub converged: bool,
}

impl Judge {
    /// Whether the C2 sweeps must gather velocity norms.
    pub fn velocity_norms(&self) -> bool {
        self.convergence.velocity_norm != VelocityNorm::Off
    }

    /// The criteria after `iterations` sweeps, the last of which gave `norms`.
    pub fn judge(&self, iterations: u32, norms: &SweepNorms) -> Verdict {
        let conv = &self.convergence;
        let cnt = norms.count.max(1) as f64;
        let impulse_change = if norms.sum_p > 0.0 {
            norms.sum_dp / norms.sum_p
        } else {
            0.0
        };
        let mean_overlap = norms.sum_overlap / cnt / self.mean_radius;
        let vf2 = conv.velocity_floor * conv.velocity_floor;
        let quad_norm = (norms.sum_du2 / (norms.sum_u2 + cnt * vf2)).sqrt();
        let max_norm = (norms.max_du2 / (norms.sum_u2 / cnt + vf2)).sqrt();
        let c1 = impulse_change < conv.impulse_tolerance && mean_overlap < conv.overlap_tolerance;
        let c2 = match conv.velocity_norm {
            VelocityNorm::Off => true,
            VelocityNorm::Quad => quad_norm < conv.velocity_tolerance,
            VelocityNorm::Maxm => max_norm < conv.velocity_tolerance,
        };
        Verdict {
            impulse_change,
            mean_overlap,
            quad_norm,
            max_norm,
            converged: iterations >= conv.min_iterations && c1 && c2,
        }
    }
}
