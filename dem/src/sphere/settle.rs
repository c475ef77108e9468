//! When a 3D packing counts as static, with the 2D core's [`StaticCriteria`] (DEM.md section
//! 5): the relative change of the box height over a window, every piston's speed, and the
//! kinetic energy per sphere of the spheres that touch something.
//!
//! A sphere held only by cohesion at a distance (a rattler in the flat well between neighbours
//! that each pull with F_C) carries no load and leaves the porosity unchanged wherever it is;
//! perfectly inelastic contacts dissipate only on impact, so it may oscillate for ever. It is
//! excluded, as the 2D detector does: only spheres with an active non-penetration constraint
//! (`P' > 0`) with a neighbour, or a force on a wall, count.

use crate::error::Result;
use crate::measure::StaticCriteria;
use crate::settle::{Settling, fastest_piston, mean_over_touching, run_until_static};
use crate::sphere::world::SphereWorld;
use crate::stats::{RunReport, StepStats};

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
    mean_over_touching(&touching, |i| s.kinetic_energy(i))
}

impl Settling for SphereWorld {
    fn watched_height(&self) -> f64 {
        watched_height(self)
    }
    fn kinetic_energy_per_body(&self) -> f64 {
        self.kinetic_energy() / self.spheres.len().max(1) as f64
    }
    fn touching_kinetic_energy_per_body(&self) -> f64 {
        touching_kinetic_energy_per_sphere(self)
    }
    fn fastest_piston_speed(&self) -> f64 {
        fastest_piston(self.walls.iter().map(|w| (&w.kind, w.velocity)))
    }
    fn advance(&mut self) -> Result<StepStats> {
        self.step()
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
        run_until_static(self, criteria, max_steps)
    }
}
