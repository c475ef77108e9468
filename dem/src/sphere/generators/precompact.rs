//! Lateral precompaction of a sphere packing (DEM.md sections 6 and 9): confine it between side
//! walls in x, in y or in both, and move them inward quasi-statically under a light lid to a
//! fraction of the extents (or of the volume), then fix them and let the packing come to rest.

use serde::{Deserialize, Serialize};

use super::{SphereConfiguration, sphere_mass};
use crate::error::{DemError, Result, positive};
use crate::generators::{PrecompactTarget, Sides};
use crate::measure::StaticCriteria;
use crate::params::SolverParams;
use crate::sphere::boundary::{Face, SphereWall};
use crate::sphere::law::{SphereLaw, SphereWallLaw};
use crate::sphere::world::SphereWorld;
use crate::wall::WallKind;

/// Which side walls squeeze.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Squeeze {
    /// The x walls.
    X,
    /// The y walls.
    Y,
    /// Both pairs at once, each to the same fraction of its extent.
    Both,
}

impl Squeeze {
    fn axes(self) -> &'static [usize] {
        match self {
            Squeeze::X => &[0],
            Squeeze::Y => &[1],
            Squeeze::Both => &[0, 1],
        }
    }
}

/// Parameters of a 3D lateral precompaction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpherePrecompaction {
    /// Which walls squeeze.
    pub squeeze: Squeeze,
    /// The target: [`PrecompactTarget::Width`] is the fraction of each squeezed extent,
    /// [`PrecompactTarget::Volume`] of the box volume (floor to highest sphere top).
    pub target: PrecompactTarget,
    /// Inward speed of each squeezing wall (velocity). Typical 0.01–0.1 √(F_C r / m).
    pub wall_speed: f64,
    /// Sphere law during the squeeze (the material's).
    pub law: SphereLaw,
    /// Solver parameters during the squeeze.
    pub solver: SolverParams,
    /// Stress of the light lid that keeps spheres from escaping upwards (force per area).
    /// Default 0.01 F_C / r², i.e. x₃ = 100: too weak to compact.
    pub lid_stress: f64,
    /// Mass of the lid per area, in sphere masses per r² (dimensionless). Default 0.25.
    pub lid_mass_per_area: f64,
    /// Sides of the squeezed axes afterwards: [`Sides::Walls`] (the walls stay, fixed) or
    /// [`Sides::Periodic`] (the box between the walls becomes the period).
    pub sides_after: Sides,
    /// Step budget of the squeeze plus the relaxation.
    pub max_steps: u64,
}

impl Default for SpherePrecompaction {
    fn default() -> Self {
        Self {
            squeeze: Squeeze::Both,
            target: PrecompactTarget::Width(0.75),
            wall_speed: 0.05,
            law: SphereLaw::default(),
            solver: SolverParams {
                time_step: 0.01,
                max_iterations: 100,
                ..Default::default()
            },
            lid_stress: 0.01,
            lid_mass_per_area: 0.25,
            sides_after: Sides::Walls,
            max_steps: 400_000,
        }
    }
}

/// What a precompaction did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpherePrecompactReport {
    /// Steps of the squeeze.
    pub squeeze_steps: u64,
    /// Steps of the relaxation after the walls stopped.
    pub relax_steps: u64,
    /// Whether the relaxed packing met the static criteria.
    pub reached_static: bool,
    /// Extents (x, y) before and after (length).
    pub extents: [[f64; 2]; 2],
}

const FACES: [[Face; 2]; 2] = [[Face::XMinus, Face::XPlus], [Face::YMinus, Face::YPlus]];

impl SpherePrecompaction {
    /// Check the parameters.
    pub fn validate(&self) -> Result<()> {
        positive("precompact.wall_speed", self.wall_speed)?;
        positive("precompact.lid_stress", self.lid_stress)?;
        positive("precompact.lid_mass_per_area", self.lid_mass_per_area)?;
        self.law.validate()?;
        self.solver.validate()?;
        let f = match self.target {
            PrecompactTarget::Width(f) | PrecompactTarget::Volume(f) => f,
        };
        if !(f > 0.0 && f < 1.0) {
            return Err(DemError::InvalidParameter {
                name: "precompact.target",
                value: f,
                requirement: "the fraction must lie in (0, 1)",
            });
        }
        Ok(())
    }

    /// Squeeze `config` under a light lid. A periodic axis that squeezes gets walls one radius
    /// outside its period (no sphere overlaps them); a walled one keeps its walls.
    pub fn run(
        &self,
        config: &SphereConfiguration,
    ) -> Result<(SphereConfiguration, SpherePrecompactReport)> {
        self.validate()?;
        config.validate()?;
        let rmax = config.radius.iter().cloned().fold(0.0, f64::max);
        let mut c = config.clone();
        for &a in self.squeeze.axes() {
            let (min, l, sides) = match a {
                0 => (&mut c.x_min, &mut c.lx, &mut c.sides_x),
                _ => (&mut c.y_min, &mut c.ly, &mut c.sides_y),
            };
            if *sides == Sides::Periodic {
                *min -= rmax;
                *l += 2.0 * rmax;
                *sides = Sides::Walls;
            }
        }
        let before = [c.lx, c.ly];
        let top = c.top();
        let r = c.mean_radius();
        let lid_mass = self.lid_mass_per_area * c.lx * c.ly * sphere_mass(r) / (r * r);
        let lid = SphereWall::piston(Face::Top, top, lid_mass, self.lid_stress);
        let mut world = c.to_world(self.law, SphereWallLaw::default(), self.solver, vec![lid])?;
        let squeezing: Vec<(usize, [usize; 2])> = self
            .squeeze
            .axes()
            .iter()
            .map(|&a| {
                let lo = world.wall_on(FACES[a][0]);
                let hi = world.wall_on(FACES[a][1]);
                match (lo, hi) {
                    (Some(lo), Some(hi)) => Ok((a, [lo, hi])),
                    _ => Err(DemError::InvalidConfiguration(format!(
                        "side walls missing on axis {a}"
                    ))),
                }
            })
            .collect::<Result<_>>()?;
        for (_, pair) in &squeezing {
            for &k in pair {
                world.walls[k].kind = WallKind::Kinematic;
            }
        }
        let volume = |w: &SphereWorld| {
            let h = w.box_height().unwrap_or(top - c.floor);
            w.extent(0).unwrap_or(before[0]) * w.extent(1).unwrap_or(before[1]) * h
        };
        let v0 = volume(&world);
        let dt = self.solver.time_step;
        let mut steps = 0u64;
        loop {
            let done = match self.target {
                PrecompactTarget::Width(f) => squeezing
                    .iter()
                    .all(|(a, _)| world.extent(*a).unwrap_or(0.0) <= f * before[*a]),
                PrecompactTarget::Volume(f) => volume(&world) <= f * v0,
            };
            if done {
                break;
            }
            if steps >= self.max_steps {
                return Err(DemError::InvalidConfiguration(format!(
                    "precompaction did not reach its target within {} steps (extents {:.3} x {:.3} of {:.3} x {:.3})",
                    self.max_steps,
                    world.extent(0).unwrap_or(0.0),
                    world.extent(1).unwrap_or(0.0),
                    before[0],
                    before[1]
                )));
            }
            for (a, [lo, hi]) in &squeezing {
                // Each pair stops at its own width target, without overshooting it.
                let v = match self.target {
                    PrecompactTarget::Width(f) => {
                        let rest = 0.5 * (world.extent(*a).unwrap_or(0.0) - f * before[*a]);
                        self.wall_speed.min(rest.max(0.0) / dt)
                    }
                    PrecompactTarget::Volume(_) => self.wall_speed,
                };
                world.walls[*lo].velocity = v;
                world.walls[*hi].velocity = -v;
            }
            world.step()?;
            steps += 1;
        }
        for (_, pair) in &squeezing {
            for &k in pair {
                world.walls[k].kind = WallKind::Fixed;
                world.walls[k].velocity = 0.0;
            }
        }
        let fc = self.law.cohesion_force.max(1e-12);
        let crit = StaticCriteria::scaled(fc, rmax, sphere_mass(rmax));
        let rep = world.run_until_static(&crit, self.max_steps.saturating_sub(steps).max(1))?;
        if let Some(k) = world.wall_on(Face::Top) {
            world.walls.remove(k);
        }
        let mut out = SphereConfiguration::from_world(&world, String::new())?;
        out.description = format!(
            "{} | laterally precompacted ({:?}, {:?}) at wall speed {}",
            config.description, self.squeeze, self.target, self.wall_speed
        );
        for &a in self.squeeze.axes() {
            match a {
                0 => out.sides_x = self.sides_after,
                _ => out.sides_y = self.sides_after,
            }
        }
        wrap_into_periods(&mut out);
        let after = [out.lx, out.ly];
        Ok((
            out,
            SpherePrecompactReport {
                squeeze_steps: steps,
                relax_steps: rep.steps,
                reached_static: rep.reached_static,
                extents: [before, after],
            },
        ))
    }
}

/// Map centres into the cell of each periodic axis (a sphere touching the upper wall of a
/// period-to-be sits exactly on its edge).
fn wrap_into_periods(c: &mut SphereConfiguration) {
    let wrap = |v: &mut Vec<f64>, min: f64, l: f64| {
        for p in v.iter_mut() {
            let u = (*p - min).rem_euclid(l);
            *p = min + if u >= l { 0.0 } else { u };
        }
    };
    if c.sides_x == Sides::Periodic {
        wrap(&mut c.x, c.x_min, c.lx);
    }
    if c.sides_y == Sides::Periodic {
        wrap(&mut c.y, c.y_min, c.ly);
    }
}
