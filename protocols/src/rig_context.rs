//! What validation and execution need to know of the rig, drawn once from its description.

use biax_rig::limits::Limits;
use biax_rig::{BoxAxis, LoadCellId, PlateId, ValidRig};

use crate::spec::Sides;

/// What validation needs to know of the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RigContext {
    /// The rig's limits.
    pub limits: Limits,
    /// Distance of the fixed bottom and top plates (m).
    pub lz_m: f64,
    /// Where the plates are when a run starts from home (m).
    pub home_positions_m: [f64; 4],
    /// Control loop rate (Hz).
    pub control_rate_hz: f64,
    /// Largest normal stress each axis's load cell can measure over the largest plate area
    /// (Pa), for x (LC2) and y (LC3); and z (LC1).
    pub max_stress_pa: [f64; 3],
    /// Gains of the stress controller.
    pub pid: biax_rig::description::StressPid,
}

impl RigContext {
    /// From a validated rig description.
    pub fn from_rig(rig: &ValidRig) -> Self {
        let limits = Limits::from_rig(rig);
        let lz = rig.lz_m();
        let lmax = limits.max_opposite_distance_m;
        let f = |c: LoadCellId| rig.load_cell(c).0.max_normal_force_n.value;
        RigContext {
            max_stress_pa: [
                f(LoadCellId::Lc2) / (lmax * lz),
                f(LoadCellId::Lc3) / (lmax * lz),
                f(LoadCellId::Lc1) / (lmax * lmax),
            ],
            lz_m: lz,
            home_positions_m: rig.home_positions_m(),
            control_rate_hz: rig.description.control.control_rate_hz,
            pid: rig.description.control.stress_pid,
            limits,
        }
    }

    pub(crate) fn max_stress(&self, axis: BoxAxis) -> f64 {
        match axis {
            BoxAxis::X => self.max_stress_pa[0],
            BoxAxis::Y => self.max_stress_pa[1],
        }
    }

    /// Fastest a single plate may move (m/s).
    pub fn max_plate_speed(&self, plate: PlateId) -> f64 {
        self.limits.plate(plate).max_speed_m_per_s
    }

    /// The two plates of an axis, negative side first.
    pub fn axis_plates(axis: BoxAxis) -> [PlateId; 2] {
        match axis {
            BoxAxis::X => [PlateId::XMinus, PlateId::XPlus],
            BoxAxis::Y => [PlateId::YMinus, PlateId::YPlus],
        }
    }

    /// Fastest the box length along an axis may close with these sides (m/s).
    pub fn max_closing_speed(&self, axis: BoxAxis, sides: Sides) -> f64 {
        let [a, b] = Self::axis_plates(axis);
        match sides {
            Sides::Symmetric => 2.0 * self.max_plate_speed(a).min(self.max_plate_speed(b)),
            Sides::OneSided { plate } => self.max_plate_speed(plate),
        }
    }
}
