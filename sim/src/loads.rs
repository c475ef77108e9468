//! The loads an analytic powder puts on the three load cells for given plate positions, for
//! the simulated amplifiers behind Modbus: the same [`AnalyticSpecimen`] the kinematic
//! simulator's box holds, with the box it was filled into, so both read the same powder the
//! same way.

use crate::specimen::{AnalyticSpecimen, BoxState, SpecimenModel};
use biax_rig::description::{SimPowder, ValidRig};
use biax_rig::geometry::BoxGeometry;
use biax_rig::types::{LoadCellLocation, Wrench5};

/// A powder filled into the box at some plate positions.
#[derive(Debug, Clone)]
pub struct PowderLoads {
    /// Box height (m).
    pub lz_m: f64,
    /// Plate positions when the powder was filled in: strains are measured from here (m).
    pub filled_positions_m: [f64; 4],
    /// The powder and its memory.
    pub specimen: AnalyticSpecimen,
}

impl PowderLoads {
    /// The description's simulated powder, filled in at the home positions.
    pub fn for_rig(rig: &ValidRig) -> Self {
        Self::new(
            rig.lz_m(),
            rig.home_positions_m(),
            rig.description.sim.powder.clone(),
        )
    }

    /// A powder filled in at `filled_positions_m`.
    pub fn new(lz_m: f64, filled_positions_m: [f64; 4], powder: SimPowder) -> Self {
        PowderLoads {
            lz_m,
            filled_positions_m,
            specimen: AnalyticSpecimen::new(powder),
        }
    }

    /// The true wrench on each load cell with the plates at `positions_m`.
    pub fn wrenches(
        &mut self,
        positions_m: [f64; 4],
        locations: &[LoadCellLocation; 3],
    ) -> [Wrench5; 3] {
        self.specimen.wrenches(&BoxState {
            geometry: BoxGeometry::new(positions_m, self.lz_m),
            filled_positions_m: self.filled_positions_m,
            locations,
            time_s: 0.0,
        })
    }
}
