//! What fills a simulated box: a [`SpecimenModel`] turns the box's state (plate positions, the
//! positions at filling) into the true loads on the three load cells. The kinematic simulator
//! uses the analytic powder ([`AnalyticSpecimen`]); the twin a DEM packing
//! ([`the twin's `TwinSpecimen` (biax-twin)`]). Drives, noise, calibration and faults are shared.

use std::any::Any;

use crate::powder::AnalyticPowder;
use biax_rig::description::SimPowder;
use biax_rig::geometry::BoxGeometry;
use biax_rig::types::{BoxAxis, LoadCellLocation, PlateId, SpecimenMass, Wrench5};

/// The state of the box a specimen model answers for.
#[derive(Debug, Clone, Copy)]
pub struct BoxState<'a> {
    /// The box now (true plate positions, no readback noise).
    pub geometry: BoxGeometry,
    /// Plate positions when the specimen was filled in (m): strains are measured from here.
    pub filled_positions_m: [f64; 4],
    /// Where the three load cells sit, in [`biax_rig::types::LoadCellId::ALL`] order.
    pub locations: &'a [LoadCellLocation; 3],
    /// Rig time (s).
    pub time_s: f64,
}

impl BoxState<'_> {
    /// True (logarithmic) compressive strain along x and y since filling (positive when the
    /// box is shorter than at filling).
    pub fn strains(&self) -> [f64; 2] {
        let f = &self.filled_positions_m;
        let strain = |minus: PlateId, plus: PlateId, l: f64| {
            let l0 = f[plus.index()] - f[minus.index()];
            if l > 0.0 && l0 > 0.0 {
                (l0 / l).ln()
            } else {
                0.0
            }
        };
        [
            strain(PlateId::XMinus, PlateId::XPlus, self.geometry.lx_m()),
            strain(PlateId::YMinus, PlateId::YPlus, self.geometry.ly_m()),
        ]
    }
}

/// A specimen in a simulated box.
pub trait SpecimenModel: Send + std::fmt::Debug {
    /// The true wrench on each load cell (in [`biax_rig::types::LoadCellId::ALL`] order) with the
    /// box in `state`. May advance the model's own state (a DEM packing follows the plates).
    fn wrenches(&mut self, state: &BoxState<'_>) -> [Wrench5; 3];

    /// The mass of powder in the box where the model itself determines it (the twin: what its
    /// packing holds); `None` where the operator's stated specimen mass is taken as given.
    fn specimen_mass(&self) -> Option<SpecimenMass> {
        None
    }

    /// For downcasting to the concrete model (tests and handles).
    fn as_any(&self) -> &dyn Any;

    /// For downcasting to the concrete model (tests and handles).
    fn as_any_mut(&mut self) -> &mut dyn Any;
}

/// The wrench on a load cell from a uniform normal stress on its face: the centre of pressure
/// is the centre of the contact area, `offset_m` = its two in-plane coordinates in the cell's
/// frame (for side plates: the box centre along the plate, then the height; for the bottom:
/// the box centre in x and y).
pub fn uniform_wrench(force_n: f64, offset_m: [f64; 2]) -> Wrench5 {
    Wrench5 {
        normal_force_n: force_n,
        shear_force_1_n: 0.0,
        shear_force_2_n: 0.0,
        moment_1_nm: force_n * offset_m[1],
        moment_2_nm: -force_n * offset_m[0],
    }
}

/// The kinematic simulator's specimen: the analytic powder with a fixed solid volume.
#[derive(Debug, Clone)]
pub struct AnalyticSpecimen {
    /// The powder and its memory.
    pub powder: AnalyticPowder,
    /// Volume of the particles' solid (m³).
    pub solid_volume_m3: f64,
}

impl AnalyticSpecimen {
    /// A fresh specimen of `powder`.
    pub fn new(powder: SimPowder) -> Self {
        AnalyticSpecimen {
            solid_volume_m3: powder.mass_kg / powder.particle_density_kg_per_m3,
            powder: AnalyticPowder::new(powder),
        }
    }
}

impl SpecimenModel for AnalyticSpecimen {
    fn wrenches(&mut self, state: &BoxState<'_>) -> [Wrench5; 3] {
        let g = &state.geometry;
        let [ex, ey] = state.strains();
        let [sx, sy, sz] = self
            .powder
            .stresses_pa(g.volume_m3(), self.solid_volume_m3, ex, ey);
        let [xc, yc] = g.centre_m();
        state.locations.map(|loc| match loc {
            LoadCellLocation::Bottom => uniform_wrench(sz * g.lx_m() * g.ly_m(), [xc, yc]),
            LoadCellLocation::Plate(pl) => match pl.axis() {
                BoxAxis::X => uniform_wrench(sx * g.ly_m() * g.lz_m, [yc, 0.0]),
                BoxAxis::Y => uniform_wrench(sy * g.lx_m() * g.lz_m, [xc, 0.0]),
            },
        })
    }

    fn as_any(&self) -> &dyn Any {
        self
    }

    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}

/// An empty box: no loads. The twin's box before a run fills it.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmptyBox;

impl SpecimenModel for EmptyBox {
    fn wrenches(&mut self, _state: &BoxState<'_>) -> [Wrench5; 3] {
        [Wrench5::default(); 3]
    }

    fn as_any(&self) -> &dyn Any {
        self
    }

    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}
