//! The digital twin: the simulated rig whose box holds a `biax-dem` slice instead of the
//! analytic powder. Drives, readback noise, load-cell calibration and fault switches are the
//! kinematic simulator's ([`biax_sim::kinematic`]); the specimen is a [`TwinSpecimen`].
//!
//! - [`config`]: the `[twin]` settings of a rig description;
//! - [`units`]: physical ↔ DEM units (σ0 = F_C / (r · t));
//! - [`prepare`]: the slice a specimen's preparation history describes;
//! - [`model`]: the slice following the plates, and the loads the cells read;
//! - [`threaded`]: the slice on its own thread, so a real-time control loop never waits for it.
//!
//! A run on the twin: the daemon (or the dry run) builds a [`TwinRecipe`] from the protocol's
//! specimen, calls [`prepare_specimen`] off the control loop (seconds: it may precompact), and
//! installs the result with [`biax_sim::SimHandle::install`] when the run starts.

pub mod config;
pub mod loads;
pub mod model;
pub mod model3;
pub mod prepare;
pub mod prepare3;
pub mod specimen;
pub mod threaded;
pub mod units;

pub use config::{CohesionModel, TwinConfig, TwinConfiguration};
pub use model::{SliceSpecimen, TwinStats};
pub use model3::CellSpecimen;
pub use prepare::{PreparationReport, TwinPrecompaction, TwinRecipe};
pub use specimen::TwinSpecimen;
pub use threaded::ThreadedTwin;
pub use units::TwinUnits;

use biax_rig::clock::Clock;
use biax_rig::description::ValidRig;
use biax_rig::error::Error;
use biax_sim::kinematic::{KinematicRig, SimHandle, sim_rig};
use biax_sim::specimen::EmptyBox;

/// A prepared twin specimen and the DEM state it starts from (JSON, `World::from_json`
/// continues it bit-identically): stored with the run so it can be reproduced.
#[derive(Debug)]
pub struct PreparedSpecimen {
    /// The specimen, ready to install.
    pub specimen: TwinSpecimen,
    /// The slice at the start of the test, as JSON.
    pub initial_world_json: String,
}

/// Build the twin specimen for `recipe` (deposit, precompaction) with the rig's settings: the
/// 2D slice or, with `twin.dim = 3`, the 3D cell.
pub fn prepare_specimen(
    config: &TwinConfig,
    recipe: &TwinRecipe,
) -> Result<PreparedSpecimen, String> {
    let density = recipe.particle_density_kg_per_m3;
    let specimen = if config.dim == 3 {
        let cell = prepare3::prepare_cell(config, recipe)?;
        TwinSpecimen::Cell(Box::new(CellSpecimen::new(cell, config.clone(), density)?))
    } else {
        let slice = prepare::prepare(config, recipe)?;
        TwinSpecimen::Slice(Box::new(SliceSpecimen::new(
            slice,
            config.clone(),
            density,
        )?))
    };
    let initial_world_json = specimen.world_json()?;
    Ok(PreparedSpecimen {
        specimen,
        initial_world_json,
    })
}

/// The twin rig: the simulated drives and cells around an empty box (a run fills it).
pub fn twin_rig(rig: ValidRig, clock: Clock) -> Result<(KinematicRig, SimHandle), Error> {
    sim_rig(rig, clock, Box::new(EmptyBox), None)
}

/// The recipe for a specimen filled into the rig's box at its current (home) positions.
pub fn recipe_at(
    rig: &ValidRig,
    positions_m: [f64; 4],
    median_diameter_m: f64,
    particle_density_kg_per_m3: f64,
    stated_mass_kg: Option<f64>,
    precompaction: TwinPrecompaction,
) -> TwinRecipe {
    let g = biax_rig::geometry::BoxGeometry::new(positions_m, rig.lz_m());
    TwinRecipe {
        median_diameter_m,
        particle_density_kg_per_m3,
        stated_mass_kg,
        precompaction,
        box_m: [g.lx_m(), g.ly_m(), g.lz_m],
    }
}
