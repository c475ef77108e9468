//! When a packing counts as static (DEM.md section 5): the criteria, the detector that applies
//! them step by step, and [`World::run_until_static`]. Kept out of `world` so the world does
//! not import the measurements (they read the world); re-exported from [`crate::measure`].

use std::collections::VecDeque;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result, positive};
use crate::stats::{RunReport, StepStats};
use crate::wall::WallKind;
use crate::world::World;

/// When a packing counts as static (DEM.md section 5). All three must hold.
///
/// The kinetic energy is that of the discs that touch a neighbour or a wall. A disc held only
/// by cohesion at a distance (a "rattler" in the flat well between neighbours that each pull
/// with F_C) carries no load and leaves the porosity unchanged wherever it is; perfectly
/// inelastic contacts dissipate only on impact, so a converged solver keeps its oscillation
/// going for ever (one such disc of 240 kept a compaction at x = 1 from ever counting as static;
/// an iteration cap had damped it numerically).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StaticCriteria {
    /// Kinetic energy per disc below this (energy).
    pub kinetic_energy_per_disc: f64,
    /// Every piston's speed below this (velocity).
    pub piston_speed: f64,
    /// Relative change of the box height H over the window below this (dimensionless).
    pub height_change: f64,
    /// Window length in steps (also the minimum number of steps).
    pub window_steps: u32,
}

impl StaticCriteria {
    /// Thresholds scaled to a force `force`, radius `radius` and disc mass `mass`, with
    /// `v = sqrt(F r / m)`: KE per disc < 1e-8 F r, piston speed < 1e-4 v, and a relative height
    /// change < 1e-5 over 200 steps.
    pub fn scaled(force: f64, radius: f64, mass: f64) -> Self {
        let v = (force * radius / mass).sqrt();
        Self {
            kinetic_energy_per_disc: 1e-8 * force * radius,
            piston_speed: 1e-4 * v,
            height_change: 1e-5,
            window_steps: 200,
        }
    }

    /// Check the thresholds.
    pub fn validate(&self) -> Result<()> {
        positive(
            "static.kinetic_energy_per_disc",
            self.kinetic_energy_per_disc,
        )?;
        positive("static.piston_speed", self.piston_speed)?;
        positive("static.height_change", self.height_change)?;
        if self.window_steps == 0 {
            return Err(DemError::InvalidParameter {
                name: "static.window_steps",
                value: 0.0,
                requirement: "must be >= 1",
            });
        }
        Ok(())
    }

    /// A detector that tracks the height history.
    pub fn detector(&self) -> StaticDetector {
        StaticDetector {
            criteria: *self,
            heights: VecDeque::new(),
        }
    }
}

/// Applies [`StaticCriteria`] step by step, to a 2D [`World`] or a 3D
/// [`SphereWorld`](crate::sphere::SphereWorld).
#[derive(Debug, Clone)]
pub struct StaticDetector {
    criteria: StaticCriteria,
    heights: VecDeque<f64>,
}

/// What the static detector reads of a world, and how a world steps towards rest: the one
/// interface of the 2D and the 3D worlds for [`StaticDetector`] and `run_until_static`.
pub trait Settling {
    /// The height the detector watches: top wall minus bottom wall, or the highest body top.
    fn watched_height(&self) -> f64;
    /// Kinetic energy per body, over all bodies (energy).
    fn kinetic_energy_per_body(&self) -> f64;
    /// Kinetic energy per body of the bodies that touch a neighbour or a wall (infinite without
    /// any: a packing in which nothing touches is not at rest).
    fn touching_kinetic_energy_per_body(&self) -> f64;
    /// The fastest piston's speed (0 without pistons).
    fn fastest_piston_speed(&self) -> f64;
    /// One time step.
    fn advance(&mut self) -> Result<StepStats>;
}

/// The height the detector watches: top wall minus bottom wall, or the highest disc top.
pub fn watched_height(world: &World) -> f64 {
    if let Some(h) = world.box_height() {
        return h;
    }
    let d = &world.discs;
    (0..d.len())
        .map(|i| d.y[i] + d.radius[i])
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The fastest of the pistons among `walls` (kind and velocity of each).
pub(crate) fn fastest_piston<'a>(walls: impl Iterator<Item = (&'a WallKind, f64)>) -> f64 {
    walls
        .filter(|(k, _)| matches!(k, WallKind::Piston { .. }))
        .map(|(_, v)| v.abs())
        .fold(0.0, f64::max)
}

/// Mean of `energy(i)` over the bodies marked in `touching` (infinite when none is).
pub(crate) fn mean_over_touching(touching: &[bool], energy: impl Fn(usize) -> f64) -> f64 {
    let (sum, count) = (0..touching.len())
        .filter(|&i| touching[i])
        .fold((0.0, 0usize), |(e, k), i| (e + energy(i), k + 1));
    if count == 0 {
        f64::INFINITY
    } else {
        sum / count as f64
    }
}

impl StaticDetector {
    /// Feed the state after a step; true when static.
    pub fn update<W: Settling + ?Sized>(&mut self, world: &W) -> bool {
        let c = &self.criteria;
        let h = world.watched_height();
        self.heights.push_back(h);
        if self.heights.len() > c.window_steps as usize + 1 {
            self.heights.pop_front();
        }
        if self.heights.len() <= c.window_steps as usize {
            return false;
        }
        if world.fastest_piston_speed() >= c.piston_speed {
            return false;
        }
        let h0 = self.heights[0];
        if (h - h0).abs() >= c.height_change * h.abs().max(1e-300) {
            return false;
        }
        // The cheap total first; the rattlers are looked for only when it fails.
        world.kinetic_energy_per_body() < c.kinetic_energy_per_disc
            || world.touching_kinetic_energy_per_body() < c.kinetic_energy_per_disc
    }
}

/// Kinetic energy per disc of the discs that touch a neighbour or a wall (infinite without
/// any: a packing in which nothing touches is not at rest).
pub fn touching_kinetic_energy_per_disc(world: &World) -> f64 {
    let d = &world.discs;
    let mut touching = vec![false; d.len()];
    for c in world.contacts().iter().filter(|c| c.touching) {
        touching[c.i as usize] = true;
        touching[c.j as usize] = true;
    }
    for c in world.wall_contact_forces() {
        if c.force != [0.0, 0.0] {
            touching[c.disc] = true;
        }
    }
    mean_over_touching(&touching, |i| d.kinetic_energy(i))
}

impl Settling for World {
    fn watched_height(&self) -> f64 {
        watched_height(self)
    }
    fn kinetic_energy_per_body(&self) -> f64 {
        self.kinetic_energy() / self.discs.len().max(1) as f64
    }
    fn touching_kinetic_energy_per_body(&self) -> f64 {
        touching_kinetic_energy_per_disc(self)
    }
    fn fastest_piston_speed(&self) -> f64 {
        fastest_piston(self.walls.iter().map(|w| (&w.kind, w.velocity)))
    }
    fn advance(&mut self) -> Result<StepStats> {
        self.step()
    }
}

/// Step `world` until `criteria` say it is static, or `max_steps` are done.
pub(crate) fn run_until_static<W: Settling>(
    world: &mut W,
    criteria: &StaticCriteria,
    max_steps: u64,
) -> Result<RunReport> {
    criteria.validate()?;
    let start = Instant::now();
    let mut report = RunReport {
        steps: 0,
        reached_static: false,
        iterations: 0,
        contact_updates: 0,
        capped_steps: 0,
        wall_time_s: 0.0,
    };
    let mut detector = criteria.detector();
    while report.steps < max_steps {
        let s = world.advance()?;
        report.steps += 1;
        report.iterations += s.iterations as u64;
        report.contact_updates += s.contact_updates;
        report.capped_steps += u64::from(!s.converged);
        if detector.update(world) {
            report.reached_static = true;
            break;
        }
    }
    report.wall_time_s = start.elapsed().as_secs_f64();
    Ok(report)
}

impl World {
    /// Step until `criteria` say the packing is static, or `max_steps` are done.
    pub fn run_until_static(
        &mut self,
        criteria: &StaticCriteria,
        max_steps: u64,
    ) -> Result<RunReport> {
        run_until_static(self, criteria, max_steps)
    }
}
