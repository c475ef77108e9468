//! Preparing the 3D cell (`twin.dim = 3`) as the lab prepares the box:
//!
//! 1. **Sieve**: a ballistic deposit of spheres falling along −z with a capture radius,
//!    periodic in x and y, grown deeper than the cell and cut flat at the height that gives the
//!    cell the box's shape (filled to overflowing and levelled). The capture radius is
//!    `twin.capture_radius`, or the one whose deposit has the protocol's stated solid fraction,
//!    interpolated in the measured 3D table below (clamped to 2–4 with a note: a 3D ballistic
//!    deposit is far looser than a sieved powder, φ ≈ 0.15 at r_capt = 2).
//! 2. **Close the box**: walls on x± and y± one radius outside the period (no sphere overlaps
//!    them), the floor under the deposit and a lid on the cut.
//! 3. **Settle to the stated mass** (`twin.fill_to_stated_mass`, default on): where the
//!    protocol's mass asks for a denser box than the deposit, the lid is lowered until the
//!    cell holds that solid fraction (the sieved powder's own settling and levelling).
//! 4. **Precompact in z** when the preparation says so, along the deposition direction: the
//!    lid becomes a piston pushed by the stress (through σ0 = F_C / r²) until static, or moves
//!    down by the displacement; then it is fixed where it stopped (the box topped up and
//!    levelled at that height, as in 2D).
//! 5. The four side walls become the plates: pistons the model servoes (see `model3`).
//!
//! The cell's aspect is the box's Lx : Ly : Lz at filling; its size is set by the sphere
//! count. The powder's mass is an outcome: the cell's solid fraction × box volume × particle
//! density.

use std::time::Instant;

use biax_dem::generators::Sides;
use biax_dem::params::SolverParams;
use biax_dem::sphere::experiment::{SphereCompactionParams, compact_world};
use biax_dem::sphere::generators::{SphereConfiguration, SphereDeposition, sphere_mass};
use biax_dem::sphere::{Face, SphereLaw, SphereWall, SphereWallLaw, SphereWorld};
use biax_dem::wall::WallKind;

use crate::config::TwinConfig;
use crate::prepare::{
    PreparationReport, TwinPrecompaction, TwinRecipe, capture_radius_in, checked_recipe, dem_error,
    interpolate_in, mass_warning, precompaction_fraction, precompaction_stress, solver_params,
};
use crate::units::TwinUnits;

/// Box solid fractions of 3D deposits against their capture radius, measured with
/// `biax dem sweep --dim 3 --standard` (dem/README.md, "The 3D figure": 500 spheres in a
/// 10 r × 10 r box; the 20 000-sphere deposit at r_capt 2 gives 0.152).
const DEPOSIT_SOLID_FRACTION_3D: [(f64, f64); 4] =
    [(2.0, 0.16), (2.5, 0.123), (3.0, 0.089), (4.0, 0.056)];

/// Piston (and plate) mass per area in sphere masses per r²: one square layer of spheres,
/// as in the 3D compaction experiment.
pub(crate) const PISTON_MASS_PER_AREA: f64 = 0.25;

/// Faces of the cell's walls, in the order of [`PreparedCell::walls`].
pub const CELL_FACES: [Face; 6] = [
    Face::XMinus,
    Face::XPlus,
    Face::YMinus,
    Face::YPlus,
    Face::Bottom,
    Face::Top,
];

/// A prepared cell: the world ready for the test and what was done.
#[derive(Debug, Clone)]
pub struct PreparedCell {
    /// The cell: x± and y± walls pistons at rest, bottom and top fixed.
    pub world: SphereWorld,
    /// The index of each wall of [`CELL_FACES`] in `world.walls`.
    pub walls: [usize; 6],
    /// The record.
    pub report: PreparationReport,
}

/// The DEM laws of the twin's cell in DEM units (r = 1, F_C = 1, sphere mass of r = 1).
pub fn dem_laws3(config: &TwinConfig) -> (SphereLaw, SphereWallLaw, SolverParams) {
    let law = SphereLaw {
        friction: config.friction,
        rolling_friction: config.rolling_friction,
        torsion_friction: config.torsion_friction,
        cohesion_force: 1.0,
        cohesion_range: config.cohesion_range_radii,
        ..SphereLaw::default()
    };
    (law, SphereWallLaw::default(), solver_params(config))
}

/// The cell's lateral extent (radii, x and y) for `n` spheres at solid fraction `phi` in a
/// box of shape `box_m`.
fn cell_extent(n: f64, phi: f64, box_m: [f64; 3]) -> [f64; 3] {
    let [lx, ly, lz] = box_m;
    let volume = n * 4.0 / 3.0 * std::f64::consts::PI / phi;
    // volume = X · (X ly/lx) · (X lz/lx).
    let x = (volume * lx * lx / (ly * lz)).cbrt();
    [x, x * ly / lx, x * lz / lx]
}

/// The sieved, levelled and closed cell (no precompaction yet) and what made it.
fn fill(config: &TwinConfig, box_m: [f64; 3], rc: f64) -> Result<(SphereWorld, String), String> {
    let n = config.sphere_count as f64;
    let phi_est = interpolate_in(&DEPOSIT_SOLID_FRACTION_3D, rc);
    let [cx, cy, height] = cell_extent(n, phi_est, box_m);
    // The period is the cell less a radius on each side (the walls stand outside it); the
    // deposit is grown half as deep again (and some) so its rough surface lies above the cut.
    let dep = SphereDeposition {
        count: (n * 1.5) as usize + 200,
        lx: cx - 2.0,
        ly: cy - 2.0,
        radius: 1.0,
        capture_radius: rc,
        seed: config.seed,
    };
    let c = dep.generate().map_err(dem_error("deposit"))?;
    let top = c.floor + height;
    let kept: Vec<usize> = (0..c.len())
        .filter(|&i| c.z[i] + c.radius[i] <= top)
        .collect();
    let cut = SphereConfiguration {
        description: String::new(),
        x: kept.iter().map(|&i| c.x[i]).collect(),
        y: kept.iter().map(|&i| c.y[i]).collect(),
        z: kept.iter().map(|&i| c.z[i]).collect(),
        radius: kept.iter().map(|&i| c.radius[i]).collect(),
        x_min: c.x_min - 1.0,
        y_min: c.y_min - 1.0,
        lx: cx,
        ly: cy,
        sides_x: Sides::Walls,
        sides_y: Sides::Walls,
        floor: c.floor,
    };
    let (law, wall_law, solver) = dem_laws3(config);
    let world = cut
        .to_world(
            law,
            wall_law,
            solver,
            vec![SphereWall::fixed(Face::Top, top)],
        )
        .map_err(dem_error("building the cell"))?;
    let description = format!(
        "3D ballistic deposit along −z: r_capt = {rc:.3}, period {:.2} × {:.2}, seed {}, cut flat at z = {height:.2} ({} of {} spheres)",
        dep.lx,
        dep.ly,
        config.seed,
        kept.len(),
        c.len()
    );
    Ok((world, description))
}

/// The cell's solid fraction: the spheres' volume over the walls' box.
pub(crate) fn solid_fraction(world: &SphereWorld) -> f64 {
    let v: f64 = world
        .spheres
        .radius
        .iter()
        .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r * r * r)
        .sum();
    let e = |axis| world.extent(axis).unwrap_or(f64::NAN);
    v / (e(0) * e(1) * e(2))
}

/// The index of each face's wall.
fn wall_indices(world: &SphereWorld) -> Result<[usize; 6], String> {
    let mut out = [0; 6];
    for (k, face) in CELL_FACES.into_iter().enumerate() {
        out[k] = world
            .wall_on(face)
            .ok_or_else(|| format!("twin preparation: the cell has no {face:?} wall"))?;
    }
    Ok(out)
}

/// Build the cell for `recipe`.
pub fn prepare_cell(config: &TwinConfig, recipe: &TwinRecipe) -> Result<PreparedCell, String> {
    let start = Instant::now();
    let (units, box_volume, stated_phi) = checked_recipe(config, recipe)?;
    let density = recipe.particle_density_kg_per_m3;
    let mut warnings = Vec::new();
    let rc = match (config.capture_radius, stated_phi) {
        (Some(rc), _) => rc,
        (None, Some(phi)) => {
            let (rc, w) = capture_radius_in(&DEPOSIT_SOLID_FRACTION_3D, phi);
            warnings.extend(w.map(|w| format!("3D cell: {w}")));
            rc
        }
        (None, None) => 2.0,
    };
    let (mut world, description) = fill(config, recipe.box_m, rc)?;
    let walls = wall_indices(&world)?;
    let deposited = solid_fraction(&world);
    let mut settling_steps = 0;
    if let Some(phi) =
        stated_phi.filter(|&phi| config.fill_to_stated_mass && phi > deposited + 0.005)
    {
        settling_steps = settle_to(config, &mut world, walls[5], phi)?;
        warnings.push(format!(
            "3D cell: the deposit (solid fraction {deposited:.3}) was settled along z to the stated {:.3} in {settling_steps} DEM steps, as the sieved powder fills the box (twin.fill_to_stated_mass)",
            solid_fraction(&world)
        ));
    }
    let solid_fraction_filled = solid_fraction(&world);
    let (precompaction_steps, precompaction_static) =
        precompact(config, recipe, &units, &mut world, walls[5], &mut warnings)?;
    let precompaction_steps = precompaction_steps + settling_steps;
    walls_become_plates(&mut world, &walls);
    // The precompaction ran with its own time step; the test runs with the twin's.
    world.solver = dem_laws3(config).2;
    let phi = solid_fraction(&world);
    let mass_kg = phi * box_volume * density;
    warnings.extend(mass_warning(recipe, mass_kg, phi));
    let e = |axis| world.extent(axis).unwrap_or(0.0);
    let report = PreparationReport {
        configuration: description,
        capture_radius: Some(rc),
        seed: config.seed,
        dim: 3,
        discs: world.spheres.len(),
        units,
        slice_radii: [e(0), e(2)],
        cell_radii: Some([e(0), e(1), e(2)]),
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
    Ok(PreparedCell {
        world,
        walls,
        report,
    })
}

/// The z precompaction the recipe names, along the deposition direction: the lid a piston
/// (a stress) or moved (a displacement). Returns the DEM steps and whether it came to rest.
fn precompact(
    config: &TwinConfig,
    recipe: &TwinRecipe,
    units: &TwinUnits,
    world: &mut SphereWorld,
    top: usize,
    warnings: &mut Vec<String>,
) -> Result<(u64, bool), String> {
    let (law, wall_law, solver) = dem_laws3(config);
    let lz = recipe.box_m[2];
    match recipe.precompaction {
        TwinPrecompaction::None => Ok((0, true)),
        TwinPrecompaction::Stress { stress_pa } => {
            let stress = precompaction_stress(units, stress_pa)?;
            let area = world.extent(0).unwrap_or(1.0) * world.extent(1).unwrap_or(1.0);
            let mass = PISTON_MASS_PER_AREA * area * sphere_mass(1.0);
            world.walls[top].kind = WallKind::Piston { mass, stress };
            let params = SphereCompactionParams {
                law,
                wall_law,
                solver,
                time_step_factor: config.time_step_factor,
                max_steps: config.precompaction_max_steps,
                ..SphereCompactionParams::default()
            };
            let res =
                compact_world(world, stress, &params).map_err(dem_error("z precompaction"))?;
            if !res.reached_static {
                warnings.push(format!(
                    "the z precompaction did not reach a static state within {} DEM steps",
                    config.precompaction_max_steps
                ));
            }
            Ok((res.steps, res.reached_static))
        }
        TwinPrecompaction::Displacement { displacement_m } => {
            let travel =
                precompaction_fraction(displacement_m, lz)? * world.extent(2).unwrap_or(1.0);
            let steps = lower_lid(world, top, travel, config.wall_step_radii)
                .map_err(dem_error("z precompaction"))?;
            Ok((steps, true))
        }
    }
}

/// Move the lid down by `travel` (DEM length) at `wall_step` per step, then stop it; returns
/// the steps.
fn lower_lid(
    world: &mut SphereWorld,
    top: usize,
    travel: f64,
    wall_step: f64,
) -> biax_dem::Result<u64> {
    world.walls[top].kind = WallKind::Kinematic;
    let steps = (travel / wall_step).ceil().max(1.0) as u64;
    let v = -travel / (steps as f64 * world.solver.time_step);
    world.set_wall_velocity(top, v)?;
    for _ in 0..steps {
        world.step()?;
    }
    world.set_wall_velocity(top, 0.0)?;
    Ok(steps)
}

/// Bring the deposit to the solid fraction the protocol states, where it is denser than the
/// deposit: the lid lowered until the cell holds it, as a sieved powder filled to overflowing
/// settles and is levelled. A 3D ballistic deposit (φ ≈ 0.16 at r_capt = 2) is far looser
/// than a sieved powder (the paper's carbonyl iron: φ ≈ 0.28); without this the twin's box
/// would hold half the stated mass and need twice the plate travel to build up its load.
/// Returns the DEM steps.
fn settle_to(
    config: &TwinConfig,
    world: &mut SphereWorld,
    top: usize,
    phi_target: f64,
) -> Result<u64, String> {
    let phi = solid_fraction(world);
    let height = world.extent(2).unwrap_or(1.0);
    let travel = height * (1.0 - phi / phi_target);
    lower_lid(world, top, travel, config.wall_step_radii).map_err(dem_error("settling"))
}

/// Fix the lid where the precompaction left it; the four side walls become the plates:
/// pistons at rest whose stress the model servoes.
fn walls_become_plates(world: &mut SphereWorld, walls: &[usize; 6]) {
    let top = &mut world.walls[walls[5]];
    *top = SphereWall::fixed(Face::Top, top.position);
    let height = world.extent(2).unwrap_or(1.0);
    for (k, &w) in walls.iter().take(4).enumerate() {
        // A side wall spans the other lateral extent × the height.
        let across = world.extent(if k < 2 { 1 } else { 0 }).unwrap_or(1.0);
        let wall = &mut world.walls[w];
        wall.kind = WallKind::Piston {
            mass: PISTON_MASS_PER_AREA * across * height * sphere_mass(1.0),
            stress: 0.0,
        };
        wall.velocity = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cell_has_the_box_s_shape_and_volume() {
        let [x, y, z] = cell_extent(2000.0, 0.15, [0.13, 0.065, 0.0365]);
        assert!((y / x - 0.5).abs() < 1e-12 && (z / x - 0.0365 / 0.13).abs() < 1e-12);
        let v = 2000.0 * 4.0 / 3.0 * std::f64::consts::PI / 0.15;
        assert!((x * y * z / v - 1.0).abs() < 1e-12);
    }
}
