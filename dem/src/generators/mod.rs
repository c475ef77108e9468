//! Initial configurations: ballistic deposition with a capture radius, lateral precompaction,
//! and deterministic hierarchical fractals. All seeded and deterministic.
//!
//! A [`Configuration`] is the geometry only (disc centres and radii, the box); it becomes a
//! [`World`] with [`Configuration::to_world`] once a contact law and solver are chosen.

mod deposit;
mod fractal;
mod precompact;

pub use deposit::BallisticDeposition;
pub use fractal::{Fractal, Motif};
pub use precompact::{PrecompactTarget, Precompaction};

use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result, finite, positive};
use crate::measure::{SlabRules, bulk_slab, slab_solid_fraction};
use crate::params::{ContactLaw, SolverParams, WallLaw};
use crate::wall::{Side, Wall};
use crate::world::{PeriodicX, World};

/// How the box is closed in x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Sides {
    /// Periodic with period `width`.
    Periodic,
    /// Fixed walls at `x_min` and `x_min + width`.
    Walls,
}

/// A packing's geometry: discs on a floor in a box `[x_min, x_min + width)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Configuration {
    /// What made it (free text, e.g. the generator and its parameters).
    pub description: String,
    /// Disc centres x (length).
    pub x: Vec<f64>,
    /// Disc centres y (length).
    pub y: Vec<f64>,
    /// Disc radii (length).
    pub radius: Vec<f64>,
    /// Left edge of the box (length).
    pub x_min: f64,
    /// Width of the box (length).
    pub width: f64,
    /// Periodic sides or side walls.
    pub sides: Sides,
    /// Height of the floor (length).
    pub floor: f64,
}

/// Mass of a disc of `radius` in the generators: density 1/π per area, so a unit disc has
/// unit mass (mass).
pub fn disc_mass(radius: f64) -> f64 {
    radius * radius
}

impl Configuration {
    /// Number of discs.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no discs.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Check sizes, finiteness and that no disc crosses the floor.
    pub fn validate(&self) -> Result<()> {
        if self.x.len() != self.y.len() || self.x.len() != self.radius.len() {
            return Err(DemError::InvalidConfiguration(
                "x, y and radius differ in length".into(),
            ));
        }
        if self.is_empty() {
            return Err(DemError::InvalidConfiguration(
                "the configuration has no discs".into(),
            ));
        }
        positive("configuration.width", self.width)?;
        finite("configuration.x_min", self.x_min)?;
        finite("configuration.floor", self.floor)?;
        for i in 0..self.len() {
            finite("configuration.x", self.x[i])?;
            finite("configuration.y", self.y[i])?;
            positive("configuration.radius", self.radius[i])?;
            if self.y[i] - self.radius[i] < self.floor - 1e-9 {
                return Err(DemError::InvalidConfiguration(format!(
                    "disc {i} at y = {} crosses the floor at {}",
                    self.y[i], self.floor
                )));
            }
        }
        Ok(())
    }

    /// Build a world: discs at rest, a fixed floor, periodic sides or fixed side walls, plus the
    /// `extra` walls (e.g. a top piston).
    pub fn to_world(
        &self,
        contact_law: ContactLaw,
        wall_law: WallLaw,
        solver: SolverParams,
        extra: Vec<Wall>,
    ) -> Result<World> {
        self.validate()?;
        let mut walls = vec![Wall::fixed(Side::Bottom, self.floor)];
        let periodic = match self.sides {
            Sides::Periodic => Some(PeriodicX {
                x_min: self.x_min,
                length: self.width,
            }),
            Sides::Walls => {
                walls.push(Wall::fixed(Side::Left, self.x_min));
                walls.push(Wall::fixed(Side::Right, self.x_min + self.width));
                None
            }
        };
        walls.extend(extra);
        let mut w = World::new(periodic, walls, contact_law, wall_law, solver)?;
        for i in 0..self.len() {
            w.add_disc(
                self.x[i],
                self.y[i],
                self.radius[i],
                disc_mass(self.radius[i]),
            )?;
        }
        Ok(w)
    }

    /// The geometry of a world's discs with this configuration's box (side walls are read from
    /// the world when it has them).
    pub fn from_world(world: &World, description: String) -> Result<Self> {
        let floor = world
            .wall_on(Side::Bottom)
            .map(|k| world.walls[k].position)
            .ok_or_else(|| DemError::InvalidConfiguration("the world has no bottom wall".into()))?;
        let (x_min, width, sides) = match world.periodic {
            Some(p) => (p.x_min, p.length, Sides::Periodic),
            None => {
                let l = world.wall_on(Side::Left).map(|k| world.walls[k].position);
                let r = world.wall_on(Side::Right).map(|k| world.walls[k].position);
                match (l, r) {
                    (Some(l), Some(r)) => (l, r - l, Sides::Walls),
                    _ => {
                        return Err(DemError::InvalidConfiguration(
                            "the world is neither periodic nor between side walls".into(),
                        ));
                    }
                }
            }
        };
        Ok(Self {
            description,
            x: world.discs.x.clone(),
            y: world.discs.y.clone(),
            radius: world.discs.radius.clone(),
            x_min,
            width,
            sides,
            floor,
        })
    }

    /// Bulk solid fraction (dimensionless) with the slab `rules`; also returns the slab.
    pub fn bulk_solid_fraction(&self, rules: &SlabRules) -> Result<(f64, (f64, f64))> {
        let discs = self.discs();
        let slab = bulk_slab(&discs, self.x_min, self.width, self.floor, rules)?;
        Ok((
            slab_solid_fraction(&discs, self.width, slab.0, slab.1)?,
            slab,
        ))
    }

    /// Solid fraction of the whole box up to the highest disc top (dimensionless).
    pub fn box_solid_fraction(&self) -> f64 {
        let top = (0..self.len())
            .map(|i| self.y[i] + self.radius[i])
            .fold(self.floor, f64::max);
        let area: f64 = self
            .radius
            .iter()
            .map(|r| std::f64::consts::PI * r * r)
            .sum();
        area / (self.width * (top - self.floor))
    }

    fn discs(&self) -> crate::discs::Discs {
        let mut d = crate::discs::Discs::default();
        for i in 0..self.len() {
            // Validated geometry: push cannot fail on it; skip silently otherwise.
            let _ = d.push(
                self.x[i],
                self.y[i],
                self.radius[i],
                disc_mass(self.radius[i]),
            );
        }
        d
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
