//! The twin's specimen, whichever model fills the box: the 2D slice of discs
//! ([`SliceSpecimen`], `twin.dim = 2`) or the 3D cell of spheres ([`CellSpecimen`],
//! `twin.dim = 3`). The dimension is chosen once, when the run fills the box; the DEM's inner
//! loops never see it.

use std::any::Any;

use biax_rig::geometry::BoxGeometry;
use biax_rig::types::{SpecimenMass, Wrench5};
use biax_sim::specimen::{BoxState, SpecimenModel};

use crate::loads::CellLoads;
use crate::model::{SliceSpecimen, TwinStats};
use crate::model3::CellSpecimen;
use crate::prepare::PreparationReport;
use crate::units::TwinUnits;

/// A twin specimen in the simulated box.
#[derive(Debug)]
pub enum TwinSpecimen {
    /// The 2D slice.
    Slice(Box<SliceSpecimen>),
    /// The 3D cell.
    Cell(Box<CellSpecimen>),
}

macro_rules! both {
    ($self:expr, $s:ident => $e:expr) => {
        match $self {
            TwinSpecimen::Slice($s) => $e,
            TwinSpecimen::Cell($s) => $e,
        }
    };
}

impl TwinSpecimen {
    /// 2 for the slice, 3 for the cell.
    pub fn dim(&self) -> u8 {
        match self {
            TwinSpecimen::Slice(_) => 2,
            TwinSpecimen::Cell(_) => 3,
        }
    }

    /// The unit conversion.
    pub fn units(&self) -> &TwinUnits {
        both!(self, s => s.units())
    }

    /// What the preparation did.
    pub fn report(&self) -> &PreparationReport {
        both!(self, s => s.report())
    }

    /// The last DEM failure, if any (the cells then read NaN).
    pub fn last_error(&self) -> Option<&str> {
        both!(self, s => s.last_error())
    }

    /// Counters.
    pub fn stats(&self) -> TwinStats {
        both!(self, s => s.stats())
    }

    /// The specimen's solid fraction now.
    pub fn solid_fraction(&self) -> f64 {
        both!(self, s => s.solid_fraction())
    }

    /// Whether an update is due at rig time `time_s`.
    pub fn due(&self, time_s: f64) -> bool {
        both!(self, s => s.due(time_s))
    }

    /// Update the specimen for the box in `state`.
    pub fn advance(&mut self, state: &BoxState<'_>) {
        both!(self, s => s.advance(state))
    }

    /// What the cells read after the last update (cheap to copy: the threaded twin publishes
    /// it): the loads on the box's faces, which either model fills.
    pub fn snapshot(&self) -> CellLoads {
        match self {
            TwinSpecimen::Slice(s) => s.snapshot().face_loads(),
            TwinSpecimen::Cell(c) => c.snapshot(),
        }
    }

    /// The normal forces on the x− and x+ faces, filtered as the cells read them, in newtons
    /// on a plate of the box in `geometry`.
    pub fn side_forces_n(&self, geometry: &BoxGeometry) -> [f64; 2] {
        match self {
            TwinSpecimen::Slice(s) => s.side_forces_n(geometry),
            TwinSpecimen::Cell(c) => {
                let a = geometry.ly_m() * geometry.lz_m;
                c.snapshot().x.map(|f| f.stress_pa * a)
            }
        }
    }

    /// The specimen's DEM state now, as JSON (continues bit-identically).
    pub fn world_json(&self) -> Result<String, String> {
        match self {
            TwinSpecimen::Slice(s) => s.world().to_json(),
            TwinSpecimen::Cell(c) => c.world().to_json(),
        }
        .map_err(|e| format!("twin: saving the specimen: {e}"))
    }
}

impl SpecimenModel for TwinSpecimen {
    fn wrenches(&mut self, state: &BoxState<'_>) -> [Wrench5; 3] {
        if self.due(state.time_s) {
            self.advance(state);
        }
        self.snapshot().wrenches(state)
    }

    fn specimen_mass(&self) -> Option<SpecimenMass> {
        Some(both!(self, s => s.mass()))
    }

    fn as_any(&self) -> &dyn Any {
        self
    }

    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}
