//! Lateral precompaction (DEM.md section 6): confine a deposit between side walls and move them
//! inward quasi-statically to a fraction of the width (or of the volume), then fix them.

use serde::{Deserialize, Serialize};

use super::{Configuration, Sides, disc_mass};
use crate::error::{DemError, Result, positive};
use crate::measure::StaticCriteria;
use crate::params::{ContactLaw, SolverParams, WallLaw};
use crate::wall::{Side, Wall, WallKind};

/// What "precompacted to a fraction f" means [A].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum PrecompactTarget {
    /// Stop when the width is `f` × the initial width (default, f = 0.75).
    Width(f64),
    /// Stop when width × height (floor to highest disc top) is `f` × its initial value.
    Volume(f64),
}

/// Parameters of a lateral precompaction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Precompaction {
    /// The target.
    pub target: PrecompactTarget,
    /// Inward speed of each side wall (velocity). Typical 0.01–0.1 √(F_C r / m); slower is more
    /// quasi-static.
    pub wall_speed: f64,
    /// Contact law during the squeeze (the material's).
    pub contact_law: ContactLaw,
    /// Solver parameters during the squeeze.
    pub solver: SolverParams,
    /// Stress of the light lid (a piston) that keeps discs from escaping upwards during the
    /// squeeze (force per length). Default 0.01 F_C / r, i.e. x = 100: too weak to compact.
    pub lid_stress: f64,
    /// Mass of the lid (mass). Default 10.
    pub lid_mass: f64,
    /// Sides of the result: [`Sides::Walls`] (default: the squeezing walls stay, fixed) or
    /// [`Sides::Periodic`] (the box between the walls becomes the period, which never overlaps:
    /// discs touching opposite walls are 2 r apart across the seam). Periodic removes the
    /// finite-width wall layer from a later vertical compaction [A].
    pub sides_after: Sides,
    /// Step budget of the squeeze plus the final relaxation.
    pub max_steps: u64,
}

impl Default for Precompaction {
    fn default() -> Self {
        Self {
            target: PrecompactTarget::Width(0.75),
            wall_speed: 0.05,
            contact_law: ContactLaw::default(),
            solver: SolverParams {
                time_step: 0.01,
                max_iterations: 100,
                ..Default::default()
            },
            lid_stress: 0.01,
            lid_mass: 10.0,
            sides_after: Sides::Walls,
            max_steps: 400_000,
        }
    }
}

/// What a precompaction did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PrecompactReport {
    /// Steps of the squeeze.
    pub squeeze_steps: u64,
    /// Steps of the relaxation after the walls stopped.
    pub relax_steps: u64,
    /// Whether the relaxed packing met the static criteria.
    pub reached_static: bool,
    /// Width before and after (length).
    pub widths: [f64; 2],
}

impl Precompaction {
    /// Check the parameters.
    pub fn validate(&self) -> Result<()> {
        positive("precompact.wall_speed", self.wall_speed)?;
        positive("precompact.lid_stress", self.lid_stress)?;
        positive("precompact.lid_mass", self.lid_mass)?;
        self.contact_law.validate()?;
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

    /// Squeeze `config` under a light lid. A periodic deposit gets side walls one radius outside its period, so no
    /// disc overlaps them; a walled one keeps its walls.
    pub fn run(&self, config: &Configuration) -> Result<(Configuration, PrecompactReport)> {
        self.validate()?;
        config.validate()?;
        let rmax = config.radius.iter().cloned().fold(0.0, f64::max);
        let mut c = config.clone();
        if c.sides == Sides::Periodic {
            c.x_min -= rmax;
            c.width += 2.0 * rmax;
            c.sides = Sides::Walls;
        }
        let w0 = c.width;
        let top = (0..c.len())
            .map(|i| c.y[i] + c.radius[i])
            .fold(c.floor, f64::max);
        let lid = Wall::piston(Side::Top, top, self.lid_mass, self.lid_stress);
        let height = |w: &crate::World| w.box_height().unwrap_or(top - c.floor);
        let mut world = c.to_world(self.contact_law, WallLaw::default(), self.solver, vec![lid])?;
        let (li, ri) = (world.wall_on(Side::Left), world.wall_on(Side::Right));
        let (Some(li), Some(ri)) = (li, ri) else {
            return Err(DemError::InvalidConfiguration("side walls missing".into()));
        };
        world.walls[li].kind = WallKind::Kinematic;
        world.walls[ri].kind = WallKind::Kinematic;
        world.walls[li].velocity = self.wall_speed;
        world.walls[ri].velocity = -self.wall_speed;
        let v0 = w0 * height(&world);
        let mut steps = 0u64;
        loop {
            let width = world.box_width().unwrap_or(w0);
            let done = match self.target {
                PrecompactTarget::Width(f) => width <= f * w0,
                PrecompactTarget::Volume(f) => width * height(&world) <= f * v0,
            };
            if done {
                break;
            }
            if steps >= self.max_steps {
                return Err(DemError::InvalidConfiguration(format!(
                    "precompaction did not reach its target within {} steps (width {width:.3} of {w0:.3})",
                    self.max_steps
                )));
            }
            // Do not overshoot the width target.
            if let PrecompactTarget::Width(f) = self.target {
                let rest = (width - f * w0) / 2.0;
                let v = self.wall_speed.min(rest / self.solver.time_step);
                world.walls[li].velocity = v;
                world.walls[ri].velocity = -v;
            }
            world.step()?;
            steps += 1;
        }
        for k in [li, ri] {
            world.walls[k].kind = WallKind::Fixed;
            world.walls[k].velocity = 0.0;
        }
        let fc = self.contact_law.cohesion_force.max(1e-12);
        let crit = StaticCriteria::scaled(fc, rmax, disc_mass(rmax));
        let rep = world.run_until_static(&crit, self.max_steps.saturating_sub(steps).max(1))?;
        if let Some(k) = world.wall_on(Side::Top) {
            world.walls.remove(k);
        }
        let mut out = Configuration::from_world(&world, String::new())?;
        out.description = format!(
            "{} | laterally precompacted ({:?}) at wall speed {}",
            config.description, self.target, self.wall_speed
        );
        out.sides = self.sides_after;
        let width = out.width;
        Ok((
            out,
            PrecompactReport {
                squeeze_steps: steps,
                relax_steps: rep.steps,
                reached_static: rep.reached_static,
                widths: [w0, width],
            },
        ))
    }
}
