//! A deterministic 3D hierarchical fractal (DEM.md sections 6 and 9): the "3D cross". A grain
//! of level k is seven grains of level k − 1, one at the centre and six on the ±x, ±y, ±z axes,
//! spaced so that neighbouring sub-grains touch; level 1 is seven touching spheres.
//!
//! With sphere radius r, the sub-grain spacing of level k is `2 r 3^(k−1)`, and a grain of
//! level k reaches `3^k r` from its centre along each axis: the motif scales by 3, as the 2D
//! hexaflake does. A grain of H hierarchies has `7^H` spheres (fractal dimension
//! ln 7 / ln 3 ≈ 1.77). The grains are tiled on a simple cubic lattice of spacing `2 r 3^H`, so
//! neighbouring grains touch along the axes exactly as the sub-grains of the next level would;
//! the solid fraction of the tiling is `(π/6) (7/27)^H` (H = 0 is the simple cubic packing).

use serde::{Deserialize, Serialize};

use super::SphereConfiguration;
use crate::error::{DemError, Result, positive};
use crate::generators::Sides;

/// The six axis directions and the centre: the motif of the 3D cross.
const MOTIF: [[f64; 3]; 7] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, -1.0],
];

/// A tiled 3D-cross fractal packing, periodic in x and y, on a floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SphereFractal {
    /// Number of hierarchies H (1..=6): each grain has 7^H spheres.
    pub hierarchies: u32,
    /// Sphere radius (length).
    pub radius: f64,
    /// Grains along x and along y in one layer (the periods are this × `2 r 3^H`).
    pub grains_per_side: u32,
    /// Layers of grains along z.
    pub layers: u32,
}

impl Default for SphereFractal {
    fn default() -> Self {
        Self {
            hierarchies: 2,
            radius: 1.0,
            grains_per_side: 2,
            layers: 2,
        }
    }
}

impl SphereFractal {
    /// Check the parameters.
    pub fn validate(&self) -> Result<()> {
        positive("fractal.radius", self.radius)?;
        if self.hierarchies == 0 || self.hierarchies > 6 {
            return Err(DemError::InvalidParameter {
                name: "fractal.hierarchies",
                value: self.hierarchies as f64,
                requirement: "must be 1..=6 (7^6 = 117649 spheres a grain)",
            });
        }
        if self.grains_per_side == 0 || self.layers == 0 {
            return Err(DemError::InvalidParameter {
                name: "fractal.grains_per_side/layers",
                value: 0.0,
                requirement: "must be >= 1 (an empty box)",
            });
        }
        Ok(())
    }

    /// Spheres in one grain: 7^H.
    pub fn spheres_per_grain(&self) -> usize {
        7usize.pow(self.hierarchies)
    }

    /// Sphere centres of one grain about its centre (length).
    pub fn grain(&self) -> Vec<[f64; 3]> {
        let mut pts = vec![[0.0; 3]];
        let mut spacing = 2.0 * self.radius;
        for _ in 0..self.hierarchies {
            let mut next = Vec::with_capacity(pts.len() * MOTIF.len());
            for o in &MOTIF {
                for p in &pts {
                    next.push([0, 1, 2].map(|k| p[k] + o[k] * spacing));
                }
            }
            pts = next;
            spacing *= 3.0;
        }
        pts
    }

    /// Spacing of the tiling lattice (length): `2 r 3^H`.
    pub fn lattice_spacing(&self) -> f64 {
        2.0 * self.radius * 3f64.powi(self.hierarchies as i32)
    }

    /// Solid fraction of the tiling (dimensionless), analytically: `(π/6) (7/27)^H`.
    pub fn analytic_solid_fraction(&self) -> f64 {
        std::f64::consts::PI / 6.0 * (7.0f64 / 27.0).powi(self.hierarchies as i32)
    }

    /// Tile the grains into a box periodic in x and y on a floor at z = 0 (the lowest spheres
    /// touch it). The box up to the highest sphere top holds whole lattice cells, so its solid
    /// fraction is the analytic one.
    pub fn generate(&self) -> Result<SphereConfiguration> {
        self.validate()?;
        let grain = self.grain();
        let a = self.lattice_spacing();
        let half = 0.5 * a;
        let l = self.grains_per_side as f64 * a;
        let mut c: Vec<[f64; 3]> = Vec::with_capacity(grain.len() * self.grain_count());
        for k in 0..self.layers {
            for j in 0..self.grains_per_side {
                for i in 0..self.grains_per_side {
                    let centre = [i, j, k].map(|n| half + n as f64 * a);
                    for p in &grain {
                        c.push([0, 1, 2].map(|d| centre[d] + p[d]));
                    }
                }
            }
        }
        let n = c.len();
        Ok(SphereConfiguration {
            description: format!(
                "3D-cross fractal: H = {}, {} x {} x {} grains of {} spheres, radius {}",
                self.hierarchies,
                self.grains_per_side,
                self.grains_per_side,
                self.layers,
                self.spheres_per_grain(),
                self.radius
            ),
            x: c.iter().map(|p| p[0]).collect(),
            y: c.iter().map(|p| p[1]).collect(),
            z: c.iter().map(|p| p[2]).collect(),
            radius: vec![self.radius; n],
            x_min: 0.0,
            y_min: 0.0,
            lx: l,
            ly: l,
            sides_x: Sides::Periodic,
            sides_y: Sides::Periodic,
            floor: 0.0,
        })
    }

    fn grain_count(&self) -> usize {
        (self.grains_per_side * self.grains_per_side * self.layers) as usize
    }
}
