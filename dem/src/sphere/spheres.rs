//! The spheres' state as a structure of arrays: what every stage of a 3D step reads or writes.

use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result, finite, positive};
use crate::sphere::local::MAX_SPHERES;

/// The spheres, as a structure of arrays (one entry per sphere in every vector). No orientation
/// is kept: the laws do not need it (angular velocities are).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Spheres {
    /// Centre x (length).
    pub x: Vec<f64>,
    /// Centre y (length).
    pub y: Vec<f64>,
    /// Centre z (length; gravity, when on, acts along −z).
    pub z: Vec<f64>,
    /// Velocity `[vx, vy, vz]` (velocity).
    pub v: Vec<[f64; 3]>,
    /// Angular velocity `[ωx, ωy, ωz]` (radian per time).
    pub omega: Vec<[f64; 3]>,
    /// Radius (length).
    pub radius: Vec<f64>,
    /// Mass (mass); the moment of inertia is `2/5 m r²`.
    pub mass: Vec<f64>,
    /// External force applied every step (force), e.g. for unit tests. Usually 0.
    pub force: Vec<[f64; 3]>,
    /// External torque applied every step (force × length). Usually 0.
    pub torque: Vec<[f64; 3]>,
}

impl Spheres {
    /// Number of spheres.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no spheres.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Append a sphere at rest. Checks radius and mass (> 0) and position (finite).
    pub fn push(&mut self, centre: [f64; 3], radius: f64, mass: f64) -> Result<usize> {
        finite("sphere.x", centre[0])?;
        finite("sphere.y", centre[1])?;
        finite("sphere.z", centre[2])?;
        positive("sphere.radius", radius)?;
        positive("sphere.mass", mass)?;
        if self.x.len() >= MAX_SPHERES {
            return Err(too_many(self.x.len() + 1));
        }
        self.x.push(centre[0]);
        self.y.push(centre[1]);
        self.z.push(centre[2]);
        self.v.push([0.0; 3]);
        self.omega.push([0.0; 3]);
        self.radius.push(radius);
        self.mass.push(mass);
        self.force.push([0.0; 3]);
        self.torque.push([0.0; 3]);
        Ok(self.x.len() - 1)
    }

    /// Moment of inertia of sphere `i` (mass × length²): `2/5 m r²`.
    pub fn inertia(&self, i: usize) -> f64 {
        0.4 * self.mass[i] * self.radius[i] * self.radius[i]
    }

    /// Kinetic energy of sphere `i` (energy), translational plus rotational.
    pub fn kinetic_energy(&self, i: usize) -> f64 {
        let (v, w) = (self.v[i], self.omega[i]);
        0.5 * self.mass[i] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            + 0.5 * self.inertia(i) * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    }

    /// Centre of sphere `i`.
    pub fn centre(&self, i: usize) -> [f64; 3] {
        [self.x[i], self.y[i], self.z[i]]
    }

    /// Check every sphere (finite state, positive radius and mass).
    pub(crate) fn validate(&self) -> Result<()> {
        self.check_lengths()?;
        for i in 0..self.len() {
            positive("sphere.radius", self.radius[i])?;
            positive("sphere.mass", self.mass[i])?;
            for (name, v) in [
                ("sphere.x", self.x[i]),
                ("sphere.y", self.y[i]),
                ("sphere.z", self.z[i]),
            ] {
                finite(name, v)?;
            }
            for (name, v) in [
                ("sphere.v", self.v[i]),
                ("sphere.omega", self.omega[i]),
                ("sphere.force", self.force[i]),
                ("sphere.torque", self.torque[i]),
            ] {
                for c in v {
                    finite(name, c)?;
                }
            }
        }
        Ok(())
    }

    /// Check that all arrays have one entry per sphere (O(1)).
    pub(crate) fn check_lengths(&self) -> Result<()> {
        let n = self.x.len();
        let lens = [
            self.y.len(),
            self.z.len(),
            self.v.len(),
            self.omega.len(),
            self.radius.len(),
            self.mass.len(),
            self.force.len(),
            self.torque.len(),
        ];
        if lens.iter().any(|&l| l != n) {
            return Err(DemError::InvalidConfiguration(
                "sphere arrays have different lengths".into(),
            ));
        }
        if n > MAX_SPHERES {
            return Err(too_many(n));
        }
        Ok(())
    }
}

fn too_many(n: usize) -> DemError {
    DemError::InvalidConfiguration(format!(
        "{n} spheres: a world holds at most {MAX_SPHERES} (2³¹, the solver's contact index)"
    ))
}
