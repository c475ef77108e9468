//! The discs' state, as a structure of arrays: what every stage of a step reads or writes, kept
//! apart from the [`World`](crate::World) so the stages and measurements need not import it.

use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result, finite, positive};

/// The discs, as a structure of arrays (one entry per disc in every vector).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Discs {
    /// Centre x (length).
    pub x: Vec<f64>,
    /// Centre y (length).
    pub y: Vec<f64>,
    /// Velocity x (velocity).
    pub vx: Vec<f64>,
    /// Velocity y (velocity).
    pub vy: Vec<f64>,
    /// Rotation angle (radian).
    pub angle: Vec<f64>,
    /// Angular velocity (radian per time).
    pub omega: Vec<f64>,
    /// Radius (length).
    pub radius: Vec<f64>,
    /// Mass (mass); the moment of inertia is `m r² / 2`.
    pub mass: Vec<f64>,
    /// External force x applied every step (force), e.g. for unit tests. Usually 0.
    pub force_x: Vec<f64>,
    /// External force y applied every step (force).
    pub force_y: Vec<f64>,
    /// External torque applied every step (force × length).
    pub torque: Vec<f64>,
}

impl Discs {
    /// Number of discs.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no discs.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Append a disc at rest. Checks radius and mass (> 0) and position (finite).
    pub fn push(&mut self, x: f64, y: f64, radius: f64, mass: f64) -> Result<usize> {
        finite("disc.x", x)?;
        finite("disc.y", y)?;
        positive("disc.radius", radius)?;
        positive("disc.mass", mass)?;
        self.x.push(x);
        self.y.push(y);
        self.vx.push(0.0);
        self.vy.push(0.0);
        self.angle.push(0.0);
        self.omega.push(0.0);
        self.radius.push(radius);
        self.mass.push(mass);
        self.force_x.push(0.0);
        self.force_y.push(0.0);
        self.torque.push(0.0);
        Ok(self.x.len() - 1)
    }

    /// Moment of inertia of disc `i` (mass × length²).
    pub fn inertia(&self, i: usize) -> f64 {
        0.5 * self.mass[i] * self.radius[i] * self.radius[i]
    }

    /// Kinetic energy of disc `i`, translational plus rotational (energy).
    pub fn kinetic_energy(&self, i: usize) -> f64 {
        0.5 * self.mass[i] * (self.vx[i] * self.vx[i] + self.vy[i] * self.vy[i])
            + 0.5 * self.inertia(i) * self.omega[i] * self.omega[i]
    }

    pub(crate) fn validate(&self) -> Result<()> {
        self.check_lengths()?;
        let n = self.x.len();
        for i in 0..n {
            positive("disc.radius", self.radius[i])?;
            positive("disc.mass", self.mass[i])?;
            for (name, v) in [
                ("disc.x", self.x[i]),
                ("disc.y", self.y[i]),
                ("disc.vx", self.vx[i]),
                ("disc.vy", self.vy[i]),
                ("disc.omega", self.omega[i]),
                ("disc.force_x", self.force_x[i]),
                ("disc.force_y", self.force_y[i]),
                ("disc.torque", self.torque[i]),
            ] {
                finite(name, v)?;
            }
        }
        Ok(())
    }

    /// Check that all arrays have one entry per disc (O(1)).
    pub(crate) fn check_lengths(&self) -> Result<()> {
        let n = self.x.len();
        let lens = [
            self.y.len(),
            self.vx.len(),
            self.vy.len(),
            self.angle.len(),
            self.omega.len(),
            self.radius.len(),
            self.mass.len(),
            self.force_x.len(),
            self.force_y.len(),
            self.torque.len(),
        ];
        if lens.iter().any(|&l| l != n) {
            return Err(DemError::InvalidConfiguration(
                "disc arrays have different lengths".into(),
            ));
        }
        Ok(())
    }
}
