//! When a 3D packing counts as static, with the 2D core's [`StaticCriteria`] (DEM.md section
//! 5): the relative change of the box height over a window, every piston's speed, and the
//! kinetic energy per sphere of the spheres that touch something.
//!
//! A sphere held only by cohesion at a distance (a rattler in the flat well between neighbours
//! that each pull with F_C) carries no load and leaves the porosity unchanged wherever it is;
//! perfectly inelastic contacts dissipate only on impact, so it may oscillate for ever. It is
//! excluded, as the 2D detector does: only spheres with an active non-penetration constraint
//! (`P' > 0`) with a neighbour, or a force on a wall, count.

use std::collections::VecDeque;
use std::time::Instant;

use crate::error::Result;
use crate::measure::StaticCriteria;
use crate::sphere::world::SphereWorld;
use crate::stats::RunReport;
use crate::wall::WallKind;

/// The height the detector watches: top wall minus bottom wall, or the highest sphere top.
pub fn watched_height(world: &SphereWorld) -> f64 {
    if let Some(h) = world.box_height() {
        return h;
    }
    let s = &world.spheres;
    (0..s.len())
        .map(|i| s.z[i] + s.radius[i])
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Kinetic energy per sphere of the spheres that touch a neighbour or a wall (infinite without
/// any: a packing in which nothing touches is not at rest).
pub fn touching_kinetic_energy_per_sphere(world: &SphereWorld) -> f64 {
    let s = &world.spheres;
    let mut touching = vec![false; s.len()];
    for c in world.contacts().iter().filter(|c| c.touching) {
        touching[c.i as usize] = true;
        touching[c.j as usize] = true;
    }
    for c in world.wall_contact_forces() {
        if c.force != [0.0; 3] {
            touching[c.sphere] = true;
        }
    }
    let (energy, count) = (0..s.len())
        .filter(|&i| touching[i])
        .fold((0.0, 0usize), |(e, k), i| (e + s.kinetic_energy(i), k + 1));
    if count == 0 {
        f64::INFINITY
    } else {
        energy / count as f64
    }
}

/// Applies [`StaticCriteria`] to a 3D world step by step.
#[derive(Debug, Clone)]
pub struct SphereStaticDetector {
    criteria: StaticCriteria,
    heights: VecDeque<f64>,
}

impl SphereStaticDetector {
    /// A detector with an empty height history.
    pub fn new(criteria: StaticCriteria) -> Self {
        Self {
            criteria,
            heights: VecDeque::new(),
        }
    }

    /// Feed the state after a step; true when static.
    pub fn update(&mut self, world: &SphereWorld) -> bool {
        let c = &self.criteria;
        let h = watched_height(world);
        self.heights.push_back(h);
        if self.heights.len() > c.window_steps as usize + 1 {
            self.heights.pop_front();
        }
        if self.heights.len() <= c.window_steps as usize {
            return false;
        }
        for w in &world.walls {
            if matches!(w.kind, WallKind::Piston { .. }) && w.velocity.abs() >= c.piston_speed {
                return false;
            }
        }
        if (h - self.heights[0]).abs() >= c.height_change * h.abs().max(1e-300) {
            return false;
        }
        let n = world.spheres.len().max(1) as f64;
        // The cheap total first; the rattlers are looked for only when it fails.
        world.kinetic_energy() / n < c.kinetic_energy_per_disc
            || touching_kinetic_energy_per_sphere(world) < c.kinetic_energy_per_disc
    }
}

impl SphereWorld {
    /// Step until `criteria` say the packing is static (its `kinetic_energy_per_disc` read per
    /// sphere), or `max_steps` are done.
    pub fn run_until_static(
        &mut self,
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
        let mut detector = SphereStaticDetector::new(*criteria);
        while report.steps < max_steps {
            let s = self.step()?;
            report.steps += 1;
            report.iterations += s.iterations as u64;
            report.contact_updates += s.contact_updates;
            report.capped_steps += u64::from(!s.converged);
            if detector.update(self) {
                report.reached_static = true;
                break;
            }
        }
        report.wall_time_s = start.elapsed().as_secs_f64();
        Ok(report)
    }
}
