//! Deterministic hierarchical fractals (DEM.md section 6): a grain of level k is a motif of
//! level-(k−1) grains, scaled; the default motif is the hexaflake (7 touching discs).

use serde::{Deserialize, Serialize};

use super::{Configuration, Sides};
use crate::error::{DemError, Result, positive};

/// The motif: where the sub-grains sit, and how much each level is scaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motif {
    /// Offsets of the sub-grains, in units of the level spacing (level 1: one diameter).
    pub offsets: Vec<[f64; 2]>,
    /// Scale factor between levels (dimensionless): level k spacing = 2 r × scale^(k−1).
    pub scale: f64,
    /// Lattice vectors of the tiling of grains, in units of the spacing of level H+1. The first
    /// must be horizontal: it sets the period of the box.
    pub tiling: [[f64; 2]; 2],
}

impl Motif {
    /// The hexaflake: a centre and six neighbours at 60°, scale 3, tiled on a triangular lattice
    /// (so neighbouring grains touch like the sub-grains of the next level).
    pub fn hexaflake() -> Self {
        let mut offsets = vec![[0.0, 0.0]];
        for k in 0..6 {
            let a = std::f64::consts::PI / 3.0 * k as f64;
            offsets.push([a.cos(), a.sin()]);
        }
        Self {
            offsets,
            scale: 3.0,
            tiling: [[1.0, 0.0], [0.5, 3f64.sqrt() / 2.0]],
        }
    }
}

impl Default for Motif {
    fn default() -> Self {
        Self::hexaflake()
    }
}

/// A tiled fractal packing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Fractal {
    /// The motif.
    pub motif: Motif,
    /// Number of hierarchies H (≥ 1): each grain has `offsets.len()^H` discs.
    pub hierarchies: u32,
    /// Disc radius (length).
    pub radius: f64,
    /// Grains per row (the period of the box is this × the first tiling vector).
    pub grains_per_row: u32,
    /// Rows of grains.
    pub rows: u32,
}

impl Default for Fractal {
    fn default() -> Self {
        Self {
            motif: Motif::hexaflake(),
            hierarchies: 4,
            radius: 1.0,
            grains_per_row: 1,
            rows: 2,
        }
    }
}

impl Fractal {
    /// Check the parameters.
    pub fn validate(&self) -> Result<()> {
        positive("fractal.radius", self.radius)?;
        positive("fractal.motif.scale", self.motif.scale)?;
        let bad = |name, v: f64, req| {
            Err(DemError::InvalidParameter {
                name,
                value: v,
                requirement: req,
            })
        };
        if self.hierarchies == 0 || self.hierarchies > 8 {
            return bad(
                "fractal.hierarchies",
                self.hierarchies as f64,
                "must be 1..=8",
            );
        }
        if self.grains_per_row == 0 || self.rows == 0 {
            return bad(
                "fractal.grains_per_row/rows",
                0.0,
                "must be >= 1 (an empty box)",
            );
        }
        if self.motif.offsets.is_empty() {
            return bad("fractal.motif.offsets", 0.0, "needs at least one offset");
        }
        if self.motif.tiling[0][1] != 0.0 || self.motif.tiling[0][0] <= 0.0 {
            return bad(
                "fractal.motif.tiling[0]",
                self.motif.tiling[0][1],
                "must be horizontal, pointing +x",
            );
        }
        Ok(())
    }

    /// Discs in one grain.
    pub fn discs_per_grain(&self) -> usize {
        self.motif.offsets.len().pow(self.hierarchies)
    }

    /// Disc centres of one grain about its centre (length).
    pub fn grain(&self) -> Vec<[f64; 2]> {
        let mut pts = vec![[0.0, 0.0]];
        let mut spacing = 2.0 * self.radius;
        for _ in 0..self.hierarchies {
            let mut next = Vec::with_capacity(pts.len() * self.motif.offsets.len());
            for o in &self.motif.offsets {
                for p in &pts {
                    next.push([p[0] + o[0] * spacing, p[1] + o[1] * spacing]);
                }
            }
            pts = next;
            spacing *= self.motif.scale;
        }
        pts
    }

    /// Spacing of the tiling lattice (length): `2 r scale^H`.
    pub fn lattice_spacing(&self) -> f64 {
        2.0 * self.radius * self.motif.scale.powi(self.hierarchies as i32)
    }

    /// Solid fraction of the infinite tiling (dimensionless), analytically:
    /// `n^H π r² / (|det T| a²)`, for the hexaflake `(π / 2√3) (7/9)^H`.
    pub fn analytic_solid_fraction(&self) -> f64 {
        let t = self.motif.tiling;
        let det = (t[0][0] * t[1][1] - t[0][1] * t[1][0]).abs();
        let a = self.lattice_spacing();
        self.discs_per_grain() as f64 * std::f64::consts::PI * self.radius.powi(2) / (det * a * a)
    }

    /// Row spacing of the tiling (length).
    pub fn row_spacing(&self) -> f64 {
        self.motif.tiling[1][1] * self.lattice_spacing()
    }

    /// Tile the grains into a periodic box on a floor at y = 0 (the lowest disc touches it).
    /// Returns the configuration and the y of the first row's grain centres.
    pub fn generate_with_rows(&self) -> Result<(Configuration, f64)> {
        self.validate()?;
        let grain = self.grain();
        let a = self.lattice_spacing();
        let t = self.motif.tiling;
        let width = self.grains_per_row as f64 * t[0][0] * a;
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        for row in 0..self.rows {
            for g in 0..self.grains_per_row {
                let cx = g as f64 * t[0][0] * a + row as f64 * t[1][0] * a;
                let cy = row as f64 * t[1][1] * a;
                for p in &grain {
                    xs.push((cx + p[0]).rem_euclid(width));
                    ys.push(cy + p[1]);
                }
            }
        }
        let low = ys.iter().cloned().fold(f64::INFINITY, f64::min) - self.radius;
        for y in ys.iter_mut() {
            *y -= low;
        }
        let n = xs.len();
        Ok((
            Configuration {
                description: format!(
                    "fractal: H = {}, {} offsets, scale {}, {} x {} grains, radius {}",
                    self.hierarchies,
                    self.motif.offsets.len(),
                    self.motif.scale,
                    self.grains_per_row,
                    self.rows,
                    self.radius
                ),
                x: xs,
                y: ys,
                radius: vec![self.radius; n],
                x_min: 0.0,
                width,
                sides: Sides::Periodic,
                floor: 0.0,
            },
            -low,
        ))
    }

    /// Tile the grains into a periodic box on a floor at y = 0.
    pub fn generate(&self) -> Result<Configuration> {
        Ok(self.generate_with_rows()?.0)
    }
}
