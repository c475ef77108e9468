//! Initial configurations of spheres: ballistic deposition from above with a capture radius,
//! lateral precompaction in x, y or both, and a deterministic 3D hierarchical fractal. All
//! seeded and deterministic, as in 2D ([`crate::generators`]).
//!
//! A [`SphereConfiguration`] is the geometry only (centres, radii, the box); it becomes a
//! [`SphereWorld`] with [`SphereConfiguration::to_world`] once the laws and solver are chosen.

mod deposit;
mod fractal;
mod precompact;

pub use deposit::SphereDeposition;
pub use fractal::SphereFractal;
pub use precompact::{SpherePrecompactReport, SpherePrecompaction, Squeeze};

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result, finite, positive};
use crate::generators::Sides;
use crate::measure::SlabRules;
use crate::params::SolverParams;
use crate::sphere::boundary::{Face, Period, Periodicity, SphereWall};
use crate::sphere::law::{SphereLaw, SphereWallLaw};
use crate::sphere::world::SphereWorld;

/// Mass of a sphere of `radius` in the generators: a unit sphere has unit mass (mass).
pub fn sphere_mass(radius: f64) -> f64 {
    radius * radius * radius
}

/// A packing's geometry: spheres on a floor in a box `[x_min, x_min + lx) × [y_min, y_min + ly)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereConfiguration {
    /// What made it (free text, e.g. the generator and its parameters).
    pub description: String,
    /// Centres x (length).
    pub x: Vec<f64>,
    /// Centres y (length).
    pub y: Vec<f64>,
    /// Centres z (length; up, against gravity).
    pub z: Vec<f64>,
    /// Radii (length).
    pub radius: Vec<f64>,
    /// Lower x edge of the box (length).
    pub x_min: f64,
    /// Lower y edge of the box (length).
    pub y_min: f64,
    /// Extent of the box in x (length).
    pub lx: f64,
    /// Extent of the box in y (length).
    pub ly: f64,
    /// Periodic or walled in x.
    pub sides_x: Sides,
    /// Periodic or walled in y.
    pub sides_y: Sides,
    /// Height of the floor (length).
    pub floor: f64,
}

impl SphereConfiguration {
    /// Number of spheres.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no spheres.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Mean radius (length): the r of x₃ = F_C / (σ r²).
    pub fn mean_radius(&self) -> f64 {
        self.radius.iter().sum::<f64>() / self.len().max(1) as f64
    }

    /// Check sizes, finiteness, and that no sphere crosses the floor or a side wall.
    pub fn validate(&self) -> Result<()> {
        let n = self.x.len();
        if self.y.len() != n || self.z.len() != n || self.radius.len() != n {
            return Err(DemError::InvalidConfiguration(
                "x, y, z and radius differ in length".into(),
            ));
        }
        if n == 0 {
            return Err(DemError::InvalidConfiguration(
                "the configuration has no spheres".into(),
            ));
        }
        positive("configuration.lx", self.lx)?;
        positive("configuration.ly", self.ly)?;
        finite("configuration.x_min", self.x_min)?;
        finite("configuration.y_min", self.y_min)?;
        finite("configuration.floor", self.floor)?;
        for i in 0..n {
            finite("configuration.x", self.x[i])?;
            finite("configuration.y", self.y[i])?;
            finite("configuration.z", self.z[i])?;
            positive("configuration.radius", self.radius[i])?;
            let r = self.radius[i];
            if self.z[i] - r < self.floor - 1e-9 {
                return Err(DemError::InvalidConfiguration(format!(
                    "sphere {i} at z = {} crosses the floor at {}",
                    self.z[i], self.floor
                )));
            }
            for (axis, c, lo, l, sides) in [
                ("x", self.x[i], self.x_min, self.lx, self.sides_x),
                ("y", self.y[i], self.y_min, self.ly, self.sides_y),
            ] {
                let outside = match sides {
                    Sides::Periodic => c < lo || c >= lo + l,
                    Sides::Walls => c - r < lo - 1e-9 || c + r > lo + l + 1e-9,
                };
                if outside {
                    return Err(DemError::InvalidConfiguration(format!(
                        "sphere {i} at {axis} = {c} (radius {r}) is outside the box [{lo}, {}] in {axis}",
                        lo + l
                    )));
                }
            }
        }
        Ok(())
    }

    /// The periodicity of the box (its periodic axes).
    pub fn periodicity(&self) -> Periodicity {
        let period =
            |sides, min, length| (sides == Sides::Periodic).then_some(Period { min, length });
        Periodicity {
            x: period(self.sides_x, self.x_min, self.lx),
            y: period(self.sides_y, self.y_min, self.ly),
        }
    }

    /// Build a world: spheres at rest, a fixed floor, fixed side walls on the walled axes, plus
    /// the `extra` walls (e.g. a top piston).
    pub fn to_world(
        &self,
        law: SphereLaw,
        wall_law: SphereWallLaw,
        solver: SolverParams,
        extra: Vec<SphereWall>,
    ) -> Result<SphereWorld> {
        self.validate()?;
        let mut walls = vec![SphereWall::fixed(Face::Bottom, self.floor)];
        if self.sides_x == Sides::Walls {
            walls.push(SphereWall::fixed(Face::XMinus, self.x_min));
            walls.push(SphereWall::fixed(Face::XPlus, self.x_min + self.lx));
        }
        if self.sides_y == Sides::Walls {
            walls.push(SphereWall::fixed(Face::YMinus, self.y_min));
            walls.push(SphereWall::fixed(Face::YPlus, self.y_min + self.ly));
        }
        walls.extend(extra);
        let mut w = SphereWorld::new(self.periodicity(), walls, law, wall_law, solver)?;
        for i in 0..self.len() {
            let r = self.radius[i];
            w.add_sphere([self.x[i], self.y[i], self.z[i]], r, sphere_mass(r))?;
        }
        Ok(w)
    }

    /// The geometry of a world's spheres; the box is read from its periods and side walls.
    pub fn from_world(world: &SphereWorld, description: String) -> Result<Self> {
        let floor = world
            .wall_on(Face::Bottom)
            .map(|k| world.walls[k].position)
            .ok_or_else(|| DemError::InvalidConfiguration("the world has no bottom wall".into()))?;
        let axis = |a: usize, lo: Face| -> Result<(f64, f64, Sides)> {
            if let Some(p) = world.periodic.axis(a) {
                return Ok((p.min, p.length, Sides::Periodic));
            }
            match (world.wall_on(lo), world.extent(a)) {
                (Some(k), Some(l)) => Ok((world.walls[k].position, l, Sides::Walls)),
                _ => Err(DemError::InvalidConfiguration(format!(
                    "the world is neither periodic nor between walls along axis {a}"
                ))),
            }
        };
        let (x_min, lx, sides_x) = axis(0, Face::XMinus)?;
        let (y_min, ly, sides_y) = axis(1, Face::YMinus)?;
        let s = &world.spheres;
        Ok(Self {
            description,
            x: s.x.clone(),
            y: s.y.clone(),
            z: s.z.clone(),
            radius: s.radius.clone(),
            x_min,
            y_min,
            lx,
            ly,
            sides_x,
            sides_y,
            floor,
        })
    }

    /// Height of the highest sphere top above the floor (length).
    pub fn top(&self) -> f64 {
        (0..self.len())
            .map(|i| self.z[i] + self.radius[i])
            .fold(self.floor, f64::max)
    }

    /// Solid fraction of the whole box up to the highest sphere top (dimensionless).
    pub fn box_solid_fraction(&self) -> f64 {
        let volume: f64 = self.radius.iter().map(|r| 4.0 / 3.0 * PI * r * r * r).sum();
        volume / (self.lx * self.ly * (self.top() - self.floor))
    }

    /// The bulk slab `(z0, z1)` with the slab `rules` (DEM.md section 6, as in 2D): the floor
    /// margin above the floor, and below the mean surface (the highest sphere top of each
    /// square column of `column_width`) the top margin plus `roughness_factor ×` its rms.
    pub fn bulk_slab(&self, rules: &SlabRules) -> Result<(f64, f64)> {
        positive("slab.column_width", rules.column_width)?;
        let nx = ((self.lx / rules.column_width).floor() as usize).max(1);
        let ny = ((self.ly / rules.column_width).floor() as usize).max(1);
        let mut top = vec![self.floor; nx * ny];
        let column = |c: f64, lo: f64, l: f64, n: usize| {
            let u = (c - lo).rem_euclid(l) / l;
            ((u * n as f64) as usize).min(n - 1)
        };
        for i in 0..self.len() {
            let cx = column(self.x[i], self.x_min, self.lx, nx);
            let cy = column(self.y[i], self.y_min, self.ly, ny);
            let t = &mut top[cy * nx + cx];
            *t = t.max(self.z[i] + self.radius[i]);
        }
        let n = top.len() as f64;
        let mean = top.iter().sum::<f64>() / n;
        let rms = (top.iter().map(|h| (h - mean).powi(2)).sum::<f64>() / n).sqrt();
        let z0 = self.floor + rules.bottom_margin;
        let z1 = mean - rules.top_margin - rules.roughness_factor * rms;
        if z1 <= z0 + 1.0 {
            return Err(DemError::InvalidConfiguration(format!(
                "deposit too thin for a bulk slab: slab would be [{z0:.2}, {z1:.2}] (mean surface {mean:.2}, roughness {rms:.2})"
            )));
        }
        Ok((z0, z1))
    }

    /// Solid fraction of the horizontal slab `[z0, z1]` (exact volumes of the sphere slices).
    pub fn slab_solid_fraction(&self, z0: f64, z1: f64) -> Result<f64> {
        positive("slab.height", z1 - z0)?;
        let volume: f64 = (0..self.len())
            .map(|i| sphere_volume_in_slab(self.z[i], self.radius[i], z0, z1))
            .sum();
        Ok(volume / (self.lx * self.ly * (z1 - z0)))
    }

    /// Bulk solid fraction (dimensionless) with the slab `rules`; also returns the slab.
    pub fn bulk_solid_fraction(&self, rules: &SlabRules) -> Result<(f64, (f64, f64))> {
        let slab = self.bulk_slab(rules)?;
        Ok((self.slab_solid_fraction(slab.0, slab.1)?, slab))
    }

    /// Read from JSON text.
    pub fn from_json(text: &str) -> Result<Self> {
        let c: Self = serde_json::from_str(text)?;
        c.validate()?;
        Ok(c)
    }

    /// Write as JSON text.
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }
}

/// Volume of the part of a sphere (centre height `zc`, radius `r`) between heights `z0 < z1`.
pub fn sphere_volume_in_slab(zc: f64, r: f64, z0: f64, z1: f64) -> f64 {
    // ∫ π (r² − t²) dt over the part of [z0 − zc, z1 − zc] inside [−r, r].
    let lo = (z0 - zc).clamp(-r, r);
    let hi = (z1 - zc).clamp(-r, r);
    let primitive = |t: f64| PI * (r * r * t - t * t * t / 3.0);
    (primitive(hi) - primitive(lo)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_slices_add_up_to_the_sphere() {
        let whole = sphere_volume_in_slab(0.3, 2.0, -5.0, 5.0);
        assert!((whole - 4.0 / 3.0 * PI * 8.0).abs() < 1e-12);
        let halves =
            sphere_volume_in_slab(0.3, 2.0, -5.0, 0.3) + sphere_volume_in_slab(0.3, 2.0, 0.3, 5.0);
        assert!((halves - whole).abs() < 1e-12);
        assert_eq!(sphere_volume_in_slab(0.0, 1.0, 2.0, 3.0), 0.0);
    }
}
