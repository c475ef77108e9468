//! Preparing a twin specimen: the DEM slice a protocol's specimen history describes.
//!
//! 1. **Fill**: a ballistic deposit with a capture radius, grown deeper than needed and cut
//!    flat — the powder is filled in to overflowing and levelled. Or a fractal. The deposit grows
//!    along x (the compaction direction) from the x− plate, as the paper's simulations compact
//!    along the deposition direction. This is an idealisation: the rig's powder is sieved in
//!    from above. A ballistic deposit on frictionless walls is strongly anisotropic — its
//!    branches topple sideways at almost no load — so growing it along z would make the x
//!    compaction a toppling of trees, not the paper's pore collapse.
//! 2. **Close the box**: the walls across the deposit's period one radius outside it (no disc
//!    overlaps them), the others on the floor and the levelled surface.
//! 3. **Precompact in z** when the preparation says so: the lid becomes a piston pushed by the
//!    precompaction stress (in DEM units, through σ0) until static, or moves down by the
//!    precompaction displacement; then it is fixed where it stopped. The box is then taken as
//!    topped up and levelled at that height: the denser slice fills the rig's Lz.
//!
//! The slice's aspect ratio is the box's Lx / Lz at filling, so the slice sees the specimen's
//! shape; its size is set by the disc count. The powder's mass in the box is an outcome of the
//! preparation, as in the lab: the slice's solid fraction times the box volume times the
//! particle density.

use std::time::Instant;

use biax_dem::experiment::{CompactionParams, compact_world};
use biax_dem::generators::{BallisticDeposition, Fractal, Sides, disc_mass};
use biax_dem::params::{ContactLaw, SolverParams, WallLaw};
use biax_dem::wall::{Side, Wall, WallKind};
use biax_dem::world::World;
use serde::{Deserialize, Serialize};

use crate::config::{TwinConfig, TwinConfiguration};
use crate::units::TwinUnits;

/// Bulk solid fractions of plain deposits against their capture radius, measured with
/// `biax dem deposit` (dem/figure/initial_solid_fractions.md; two seeds agree within 0.006).
const DEPOSIT_SOLID_FRACTION: [(f64, f64); 4] =
    [(2.0, 0.372), (2.5, 0.312), (3.0, 0.268), (4.0, 0.211)];

/// The z precompaction of the preparation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum TwinPrecompaction {
    /// None.
    None,
    /// A stress on the top (Pa).
    Stress {
        /// Stress (Pa).
        stress_pa: f64,
    },
    /// The top moved down (m).
    Displacement {
        /// Displacement (m).
        displacement_m: f64,
    },
}

/// What the twin needs to know of a specimen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwinRecipe {
    /// Median particle diameter (m).
    pub median_diameter_m: f64,
    /// Density of the particles' solid (kg/m³).
    pub particle_density_kg_per_m3: f64,
    /// The mass the operator states for the box (kg): sets the capture radius when it is not
    /// configured.
    pub stated_mass_kg: Option<f64>,
    /// The z precompaction.
    pub precompaction: TwinPrecompaction,
    /// The box at filling (m): Lx, Ly, Lz.
    pub box_m: [f64; 3],
}

/// What the preparation did, for the run's record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreparationReport {
    /// The generator and its parameters.
    pub configuration: String,
    /// Capture radius used (radii), for deposits.
    pub capture_radius: Option<f64>,
    /// Seed.
    pub seed: u64,
    /// 2 (the slice of discs) or 3 (the cell of spheres).
    #[serde(default = "slice_dim")]
    pub dim: u8,
    /// Particles in the slice (discs) or the cell (spheres).
    pub discs: usize,
    /// The 3D cell's extent after the preparation, x, y and z (radii).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell_radii: Option<[f64; 3]>,
    /// The unit conversion.
    pub units: TwinUnits,
    /// Slice width and height after the preparation (radii).
    pub slice_radii: [f64; 2],
    /// Solid fraction of the slice as filled, before any precompaction.
    pub solid_fraction_filled: f64,
    /// Solid fraction when the test starts.
    pub solid_fraction: f64,
    /// Void ratio when the test starts.
    pub void_ratio: f64,
    /// Mass of powder the box holds at that solid fraction (kg).
    pub mass_kg: f64,
    /// The mass the operator stated (kg).
    pub stated_mass_kg: Option<f64>,
    /// DEM steps of the precompaction (0 without one).
    pub precompaction_steps: u64,
    /// Whether the precompaction ended static (true without one).
    pub precompaction_static: bool,
    /// Wall time of the preparation (s).
    pub wall_time_s: f64,
    /// Things the operator should know (clamped capture radius, a mass that differs…).
    pub warnings: Vec<String>,
}

impl PreparationReport {
    /// What fills the box, for the operator: the model, its particles, and whether σy is
    /// simulated.
    pub fn specimen_text(&self) -> String {
        if self.dim == 3 {
            format!(
                "3D cell of {} spheres (σx, σy and σz from the walls' reactions)",
                self.discs
            )
        } else {
            format!(
                "2D slice of {} discs (σy modelled by plane strain, not simulated)",
                self.discs
            )
        }
    }
}

/// Records written before the 3D cell were slices.
fn slice_dim() -> u8 {
    2
}

/// A prepared slice: the world ready for the test and what was done.
#[derive(Debug, Clone)]
pub struct PreparedSlice {
    /// The slice: side walls are pistons at rest, bottom and top fixed.
    pub world: World,
    /// The record.
    pub report: PreparationReport,
}

/// The capture radius whose deposit has solid fraction `phi` (interpolated, clamped to 2–4).
pub fn capture_radius_for(phi: f64) -> (f64, Option<String>) {
    capture_radius_in(&DEPOSIT_SOLID_FRACTION, phi)
}

/// The capture radius whose deposit has solid fraction `phi` in a table of
/// (r_capt, φ) for r_capt 2, 2.5, 3, 4 (interpolated, clamped to 2–4).
pub(crate) fn capture_radius_in(t: &[(f64, f64); 4], phi: f64) -> (f64, Option<String>) {
    if phi >= t[0].1 {
        return (
            t[0].0,
            (phi > t[0].1 + 0.005).then(|| {
                format!(
                    "the stated solid fraction {phi:.3} is denser than plain ballistic deposition ({:.3}): the twin fills with r_capt = 2 (use a precompaction to go denser)",
                    t[0].1
                )
            }),
        );
    }
    if phi <= t[3].1 {
        return (
            t[3].0,
            (phi < t[3].1 - 0.005).then(|| {
                format!(
                    "the stated solid fraction {phi:.3} is looser than the loosest deposit the twin builds ({:.3}, r_capt = 4)",
                    t[3].1
                )
            }),
        );
    }
    for w in t.windows(2) {
        let ((r0, p0), (r1, p1)) = (w[0], w[1]);
        if phi <= p0 && phi >= p1 {
            return (r0 + (p0 - phi) / (p0 - p1) * (r1 - r0), None);
        }
    }
    (2.5, None)
}

pub(crate) fn dem_error(what: &str) -> impl Fn(biax_dem::error::DemError) -> String + '_ {
    move |e| format!("twin preparation ({what}): {e}")
}

/// The DEM laws of the twin's slice, in DEM units (r = 1, F_C = 1, disc mass 1).
pub fn dem_laws(config: &TwinConfig) -> (ContactLaw, WallLaw, SolverParams) {
    let contact = ContactLaw {
        friction: config.friction,
        rolling_friction: config.rolling_friction,
        cohesion_force: 1.0,
        cohesion_range: config.cohesion_range_radii,
        ..ContactLaw::default()
    };
    (contact, WallLaw::default(), solver_params(config))
}

/// The DEM solver of the twin, slice or cell (one strip: the twin's result must not depend on
/// the machine).
pub(crate) fn solver_params(config: &TwinConfig) -> SolverParams {
    SolverParams {
        time_step: config.time_step_factor,
        max_iterations: config.max_iterations,
        seed: config.seed,
        strips: 1,
        ..SolverParams::default()
    }
}

/// What a preparation checks before it builds anything: the settings, the particle size (the
/// units), the box and the density. Returns the units, the box volume (m³) and the solid
/// fraction the protocol's stated mass asks for, if it states one.
pub(crate) fn checked_recipe(
    config: &TwinConfig,
    recipe: &TwinRecipe,
) -> Result<(TwinUnits, f64, Option<f64>), String> {
    if let Some(p) = config.problems().first() {
        return Err(format!("twin settings: {}: {}", p.key, p.message));
    }
    let units = TwinUnits::new(config, recipe.median_diameter_m)?;
    let [lx, ly, lz] = recipe.box_m;
    if !(lx > 0.0 && ly > 0.0 && lz > 0.0) {
        return Err(format!(
            "twin preparation: the box at filling {lx} × {ly} × {lz} m is not a box"
        ));
    }
    let density = recipe.particle_density_kg_per_m3;
    if !(density.is_finite() && density > 0.0) {
        return Err(format!(
            "twin preparation: particle density {density} kg/m³ must be positive"
        ));
    }
    let box_volume = lx * ly * lz;
    let stated_phi = recipe
        .stated_mass_kg
        .filter(|m| m.is_finite() && *m > 0.0)
        .map(|m| m / density / box_volume);
    Ok((units, box_volume, stated_phi))
}

/// The precompaction stress in DEM units, or why it is no stress.
pub(crate) fn precompaction_stress(units: &TwinUnits, stress_pa: f64) -> Result<f64, String> {
    if !(stress_pa.is_finite() && stress_pa > 0.0) {
        return Err(format!(
            "twin preparation: precompaction stress {stress_pa} Pa must be positive"
        ));
    }
    Ok(units.to_dem_stress(stress_pa))
}

/// The precompaction displacement as a fraction of Lz, or why it is not one.
pub(crate) fn precompaction_fraction(displacement_m: f64, lz: f64) -> Result<f64, String> {
    if !(displacement_m.is_finite() && displacement_m > 0.0 && displacement_m < lz * 0.9) {
        return Err(format!(
            "twin preparation: precompaction displacement {displacement_m} m must be positive and below 90 % of Lz = {lz} m"
        ));
    }
    Ok(displacement_m / lz)
}

/// The note when the box holds another mass than the protocol states (more than 2 % off).
pub(crate) fn mass_warning(recipe: &TwinRecipe, mass_kg: f64, phi: f64) -> Option<String> {
    recipe
        .stated_mass_kg
        .filter(|m| *m > 0.0 && (mass_kg / m - 1.0).abs() > 0.02)
        .map(|m| format!(
            "the twin's box holds {mass_kg:.4} kg at its solid fraction {phi:.3} (the protocol states {m:.4} kg); void ratios follow the twin's packing"
        ))
}

/// The filled, closed slice (no precompaction yet) and what made it. The lid is a fixed wall
/// on the levelled surface; the side walls are fixed until the test starts.
fn fill(
    config: &TwinConfig,
    aspect: f64,
    phi_est: f64,
    rc: f64,
) -> Result<(World, String), String> {
    let n = config.disc_count as f64;
    let (contact, wall_law, solver) = dem_laws(config);
    match config.configuration {
        TwinConfiguration::Deposit => {
            // Slice height H (rig z) and width W = aspect · H (rig x) holding n discs at phi_est.
            let height = (n * std::f64::consts::PI / (phi_est * aspect)).sqrt();
            let width = aspect * height;
            // The deposit grows along the compaction direction, as in the paper's simulations
            // (Fig. 4 compacts along the deposition direction): its floor is the x− plate, its
            // period runs along z between the fixed plates. Grown 30 % (and some) deeper than W
            // so the rough surface zone lies beyond the cut at the x+ plate.
            let dep = BallisticDeposition {
                count: (n * 1.3) as usize + 200,
                width: height - 2.0,
                radius: 1.0,
                capture_radius: rc,
                seed: config.seed,
            };
            let c = dep.generate().map_err(dem_error("deposit"))?;
            // Bottom and top one radius outside the period: no disc overlaps them.
            let walls = vec![
                Wall::fixed(Side::Left, c.floor),
                Wall::fixed(Side::Right, c.floor + width),
                Wall::fixed(Side::Bottom, c.x_min - 1.0),
                Wall::fixed(Side::Top, c.x_min + dep.width + 1.0),
            ];
            let mut world = World::new(None, walls, contact, wall_law, solver)
                .map_err(dem_error("building the slice"))?;
            for i in 0..c.len() {
                if c.y[i] + c.radius[i] <= c.floor + width {
                    world
                        .add_disc(c.y[i], c.x[i], c.radius[i], disc_mass(c.radius[i]))
                        .map_err(dem_error("building the slice"))?;
                }
            }
            let description = format!(
                "ballistic deposit grown along x from the x− plate: r_capt = {rc:.3}, period {:.2} along z, seed {}, cut flat at x = {width:.2}",
                dep.width, config.seed
            );
            Ok((world, description))
        }
        TwinConfiguration::Fractal => {
            let h = config.fractal_hierarchies;
            let per_grain = 7f64.powi(h as i32);
            let grains = (n / per_grain).round().max(1.0);
            // Rows are √3/2 lattice spacings apart: rows/gpr = (√3/2)/aspect for the shape.
            let rows = (grains * 3f64.sqrt() / 2.0 / aspect)
                .sqrt()
                .round()
                .max(1.0);
            let per_row = (grains / rows).round().max(1.0);
            let f = Fractal {
                hierarchies: h,
                grains_per_row: per_row as u32,
                rows: rows as u32,
                ..Fractal::default()
            };
            let mut c = f.generate().map_err(dem_error("fractal"))?;
            // Close the box: walls one radius outside the period, so no disc overlaps them.
            c.x_min -= 1.0;
            c.width += 2.0;
            c.sides = Sides::Walls;
            let top = (0..c.len())
                .map(|i| c.y[i] + c.radius[i])
                .fold(c.floor, f64::max);
            let world = c
                .to_world(contact, wall_law, solver, vec![Wall::fixed(Side::Top, top)])
                .map_err(dem_error("building the slice"))?;
            Ok((world, c.description))
        }
    }
}

/// Build the slice for `recipe`.
pub fn prepare(config: &TwinConfig, recipe: &TwinRecipe) -> Result<PreparedSlice, String> {
    let start = Instant::now();
    let (units, box_volume, stated_phi) = checked_recipe(config, recipe)?;
    let [lx, _, lz] = recipe.box_m;
    let mut warnings = Vec::new();
    let (rc, phi_est) = match (config.configuration, config.capture_radius, stated_phi) {
        (TwinConfiguration::Fractal, ..) => (f64::NAN, 0.3),
        (_, Some(rc), _) => (rc, interpolate_phi(rc)),
        (_, None, Some(phi)) => {
            let (rc, w) = capture_radius_for(phi);
            warnings.extend(w);
            (rc, interpolate_phi(rc))
        }
        (_, None, None) => (2.5, interpolate_phi(2.5)),
    };
    let (mut world, description) = fill(config, lx / lz, phi_est, rc)?;
    let (_, _, solver) = dem_laws(config);
    let area = |w: &World| {
        let a: f64 = w
            .discs
            .radius
            .iter()
            .map(|r| std::f64::consts::PI * r * r)
            .sum();
        a / (w.box_width().unwrap_or(1.0) * w.box_height().unwrap_or(1.0))
    };
    let solid_fraction_filled = area(&world);
    let top_index = world
        .wall_on(Side::Top)
        .ok_or("twin preparation: no lid on the slice")?;
    let (precompaction_steps, precompaction_static) =
        precompact(config, recipe, &units, &mut world, top_index, &mut warnings)?;
    walls_become_plates(&mut world, top_index)?;
    // Precompaction ran with its own time step; the test runs with the twin's.
    world.solver = solver;
    let phi = area(&world);
    let mass_kg = phi * box_volume * recipe.particle_density_kg_per_m3;
    warnings.extend(mass_warning(recipe, mass_kg, phi));
    let report = PreparationReport {
        configuration: description,
        capture_radius: rc.is_finite().then_some(rc),
        seed: config.seed,
        dim: 2,
        discs: world.discs.len(),
        cell_radii: None,
        units,
        slice_radii: [
            world.box_width().unwrap_or(0.0),
            world.box_height().unwrap_or(0.0),
        ],
        solid_fraction_filled,
        solid_fraction: phi,
        void_ratio: 1.0 / phi - 1.0,
        mass_kg,
        stated_mass_kg: recipe.stated_mass_kg,
        precompaction_steps,
        precompaction_static,
        wall_time_s: start.elapsed().as_secs_f64(),
        warnings,
    };
    Ok(PreparedSlice { world, report })
}

/// The z precompaction the recipe names, with the lid as a piston (a stress) or moved
/// (a displacement): the DEM steps it took and whether it came to rest.
fn precompact(
    config: &TwinConfig,
    recipe: &TwinRecipe,
    units: &TwinUnits,
    world: &mut World,
    top_index: usize,
    warnings: &mut Vec<String>,
) -> Result<(u64, bool), String> {
    let (contact, wall_law, solver) = dem_laws(config);
    let lz = recipe.box_m[2];
    let mut steps_taken = 0;
    let mut reached_static = true;
    match recipe.precompaction {
        TwinPrecompaction::None => {}
        TwinPrecompaction::Stress { stress_pa } => {
            let stress = precompaction_stress(units, stress_pa)?;
            let mass = 0.5 * world.box_width().unwrap_or(1.0);
            world.walls[top_index].kind = WallKind::Piston { mass, stress };
            let params = CompactionParams {
                contact_law: contact,
                wall_law,
                solver,
                time_step_factor: config.time_step_factor,
                max_steps: config.precompaction_max_steps,
                ..CompactionParams::default()
            };
            let res =
                compact_world(world, stress, &params).map_err(dem_error("z precompaction"))?;
            steps_taken = res.steps;
            reached_static = res.reached_static;
            if !res.reached_static {
                warnings.push(format!(
                    "the z precompaction did not reach a static state within {} DEM steps",
                    config.precompaction_max_steps
                ));
            }
        }
        TwinPrecompaction::Displacement { displacement_m } => {
            let h = world.box_height().unwrap_or(1.0);
            let travel = precompaction_fraction(displacement_m, lz)? * h;
            world.walls[top_index].kind = WallKind::Kinematic;
            let steps = (travel / config.wall_step_radii).ceil().max(1.0) as u64;
            let v = -travel / (steps as f64 * world.solver.time_step);
            world
                .set_wall_velocity(top_index, v)
                .map_err(dem_error("z precompaction"))?;
            for _ in 0..steps {
                world.step().map_err(dem_error("z precompaction"))?;
            }
            steps_taken = steps;
        }
    }
    Ok((steps_taken, reached_static))
}

/// Fix the lid where the precompaction left it; the side walls become the plates: pistons
/// whose stress the twin servoes so that they follow the plates (see `model`).
fn walls_become_plates(world: &mut World, top_index: usize) -> Result<(), String> {
    let top_now = world.walls[top_index].position;
    world.walls[top_index] = Wall::fixed(Side::Top, top_now);
    let wall_height = world.box_height().unwrap_or(1.0);
    for side in [Side::Left, Side::Right] {
        let k = world
            .wall_on(side)
            .ok_or("twin preparation: a side wall is missing")?;
        world.walls[k].kind = WallKind::Piston {
            mass: 0.5 * wall_height,
            stress: 0.0,
        };
        world.walls[k].velocity = 0.0;
    }
    Ok(())
}

fn interpolate_phi(rc: f64) -> f64 {
    interpolate_in(&DEPOSIT_SOLID_FRACTION, rc)
}

/// φ of a deposit of capture radius `rc` in a table of (r_capt, φ).
pub(crate) fn interpolate_in(t: &[(f64, f64); 4], rc: f64) -> f64 {
    for w in t.windows(2) {
        let ((r0, p0), (r1, p1)) = (w[0], w[1]);
        if rc >= r0 && rc <= r1 {
            return p0 + (rc - r0) / (r1 - r0) * (p1 - p0);
        }
    }
    if rc < t[0].0 { t[0].1 } else { t[3].1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capture_radius_inverts_the_measured_table() {
        for (rc, phi) in DEPOSIT_SOLID_FRACTION {
            let (r, w) = capture_radius_for(phi);
            assert!((r - rc).abs() < 1e-9 && w.is_none(), "{rc} {phi} -> {r}");
            assert!((interpolate_phi(rc) - phi).abs() < 1e-12);
        }
        let (r, _) = capture_radius_for(0.29);
        assert!(r > 2.5 && r < 3.0, "{r}");
        assert!(capture_radius_for(0.5).1.unwrap().contains("denser"));
        assert!(capture_radius_for(0.1).1.unwrap().contains("looser"));
    }
}
