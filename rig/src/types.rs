//! The rig's vocabulary: plates, load cells, wrenches, axis states and samples.
//!
//! Everything is SI (`f64`), with the unit in every name. The rig frame: x and y are the two
//! horizontal compaction axes, z is vertical (bottom and top plates fixed). A side plate's
//! position is the coordinate of its face along its own axis, so `x_minus < x_plus`.

use serde::{Deserialize, Serialize};

/// One of the four independently driven side plates.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum PlateId {
    /// The plate on the negative x side.
    XMinus,
    /// The plate on the positive x side.
    XPlus,
    /// The plate on the negative y side.
    YMinus,
    /// The plate on the positive y side.
    YPlus,
}

/// A horizontal compaction axis of the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum BoxAxis {
    /// The x direction (plates x− and x+).
    X,
    /// The y direction (plates y− and y+).
    Y,
}

impl BoxAxis {
    /// Both horizontal axes.
    pub const ALL: [BoxAxis; 2] = [BoxAxis::X, BoxAxis::Y];

    /// The plates that bound the box along this axis: (negative side, positive side).
    pub fn plates(self) -> (PlateId, PlateId) {
        match self {
            BoxAxis::X => (PlateId::XMinus, PlateId::XPlus),
            BoxAxis::Y => (PlateId::YMinus, PlateId::YPlus),
        }
    }

    /// The name of the box length along this axis, as the paper writes it (`Lx`, `Ly`).
    pub fn length_name(self) -> &'static str {
        match self {
            BoxAxis::X => "Lx",
            BoxAxis::Y => "Ly",
        }
    }
}

impl PlateId {
    /// All plates, in the order used by every `[_; 4]` array in this crate.
    pub const ALL: [PlateId; 4] = [
        PlateId::XMinus,
        PlateId::XPlus,
        PlateId::YMinus,
        PlateId::YPlus,
    ];

    /// Index into `[_; 4]` arrays.
    pub fn index(self) -> usize {
        match self {
            PlateId::XMinus => 0,
            PlateId::XPlus => 1,
            PlateId::YMinus => 2,
            PlateId::YPlus => 3,
        }
    }

    /// The axis this plate moves along.
    pub fn axis(self) -> BoxAxis {
        match self {
            PlateId::XMinus | PlateId::XPlus => BoxAxis::X,
            PlateId::YMinus | PlateId::YPlus => BoxAxis::Y,
        }
    }

    /// +1 for the plate on the positive side, −1 on the negative side: moving "inward"
    /// (compressing) is a velocity of `-outward_sign()`.
    pub fn outward_sign(self) -> f64 {
        match self {
            PlateId::XMinus | PlateId::YMinus => -1.0,
            PlateId::XPlus | PlateId::YPlus => 1.0,
        }
    }

    /// The plate across the box.
    pub fn opposite(self) -> PlateId {
        match self {
            PlateId::XMinus => PlateId::XPlus,
            PlateId::XPlus => PlateId::XMinus,
            PlateId::YMinus => PlateId::YPlus,
            PlateId::YPlus => PlateId::YMinus,
        }
    }

    /// The key used in rig description files and the API (`x_minus`, ...).
    pub fn key(self) -> &'static str {
        match self {
            PlateId::XMinus => "x_minus",
            PlateId::XPlus => "x_plus",
            PlateId::YMinus => "y_minus",
            PlateId::YPlus => "y_plus",
        }
    }

    /// Short label for people (`x−`, ...).
    pub fn label(self) -> &'static str {
        match self {
            PlateId::XMinus => "x−",
            PlateId::XPlus => "x+",
            PlateId::YMinus => "y−",
            PlateId::YPlus => "y+",
        }
    }
}

impl std::fmt::Display for PlateId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

impl std::str::FromStr for PlateId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PlateId::ALL
            .into_iter()
            .find(|p| p.key() == s)
            .ok_or_else(|| {
                format!("unknown plate `{s}`: expected x_minus, x_plus, y_minus or y_plus")
            })
    }
}

/// One of the three five-component load cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoadCellId {
    /// LC1, in the bottom plate: its normal force gives σz.
    Lc1,
    /// LC2, in an x side plate: its normal force gives σx.
    Lc2,
    /// LC3, in a y side plate: its normal force gives σy.
    Lc3,
}

impl LoadCellId {
    /// All load cells, in the order used by every `[_; 3]` array in this crate.
    pub const ALL: [LoadCellId; 3] = [LoadCellId::Lc1, LoadCellId::Lc2, LoadCellId::Lc3];

    /// Index into `[_; 3]` arrays.
    pub fn index(self) -> usize {
        match self {
            LoadCellId::Lc1 => 0,
            LoadCellId::Lc2 => 1,
            LoadCellId::Lc3 => 2,
        }
    }

    /// The key used in rig description files and the API (`lc1`, ...).
    pub fn key(self) -> &'static str {
        match self {
            LoadCellId::Lc1 => "lc1",
            LoadCellId::Lc2 => "lc2",
            LoadCellId::Lc3 => "lc3",
        }
    }
}

impl std::fmt::Display for LoadCellId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

/// Where a load cell sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoadCellLocation {
    /// The fixed bottom plate.
    Bottom,
    /// A side plate.
    Plate(PlateId),
}

impl LoadCellLocation {
    /// The key used in rig description files (`bottom`, `x_plus`, ...).
    pub fn key(self) -> &'static str {
        match self {
            LoadCellLocation::Bottom => "bottom",
            LoadCellLocation::Plate(p) => p.key(),
        }
    }
}

/// The five components a load cell measures, in its own frame: the normal force on the
/// plate (compression positive), two in-plane shear forces and two moments about the
/// in-plane axes through the cell centre (from which the centre of pressure follows).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wrench5 {
    /// Normal force on the plate, compression positive (N).
    pub normal_force_n: f64,
    /// Shear force along the cell's first in-plane axis (N).
    pub shear_force_1_n: f64,
    /// Shear force along the cell's second in-plane axis (N).
    pub shear_force_2_n: f64,
    /// Moment about the first in-plane axis (N·m).
    pub moment_1_nm: f64,
    /// Moment about the second in-plane axis (N·m).
    pub moment_2_nm: f64,
}

impl Wrench5 {
    /// The components as a vector in the calibration's order.
    pub fn to_array(self) -> [f64; 5] {
        [
            self.normal_force_n,
            self.shear_force_1_n,
            self.shear_force_2_n,
            self.moment_1_nm,
            self.moment_2_nm,
        ]
    }

    /// Inverse of [`Wrench5::to_array`].
    pub fn from_array(v: [f64; 5]) -> Self {
        Wrench5 {
            normal_force_n: v[0],
            shear_force_1_n: v[1],
            shear_force_2_n: v[2],
            moment_1_nm: v[3],
            moment_2_nm: v[4],
        }
    }

    /// Centre of pressure relative to the cell centre, along the two in-plane axes (m),
    /// from the moments: a normal force F at offset (a1, a2) gives M1 = F·a2, M2 = −F·a1.
    /// `None` while the normal force is too small for the ratio to mean anything.
    pub fn centre_of_pressure_m(&self, min_force_n: f64) -> Option<[f64; 2]> {
        if self.normal_force_n.abs() < min_force_n.max(f64::MIN_POSITIVE) {
            return None;
        }
        Some([
            -self.moment_2_nm / self.normal_force_n,
            self.moment_1_nm / self.normal_force_n,
        ])
    }
}

/// What a drive reports it is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum AxisState {
    /// At rest, ready for a command.
    Idle,
    /// Executing a move or a velocity command.
    Moving,
    /// Disabled (power stage off): will not move.
    Disabled,
    /// The drive reports a fault and will not move until reset.
    Fault {
        /// The drive's own fault code (shown to people as [`FaultCode`]).
        code: u32,
    },
}

/// A drive's fault code, displayed as drive manuals print it (hex, at least four digits) and
/// in decimal, `0x0A01 (2561)`: an operator looks the code up in the manual, while a drive's
/// front panel or a register dump may show the decimal value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FaultCode(pub u32);

impl std::fmt::Display for FaultCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "0x{:04X} ({})", self.0, self.0)
    }
}

/// A readback of one axis, timestamped. Setpoints are kept apart, in [`Sample::setpoints`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisStatus {
    /// Which plate this axis moves.
    pub plate: PlateId,
    /// Readback position of the plate face along its axis (m).
    pub position_m: f64,
    /// Readback velocity along the axis (m/s).
    pub velocity_m_per_s: f64,
    /// What the drive reports.
    pub state: AxisState,
    /// When the readback was taken, on the rig's monotonic clock (s).
    pub time_s: f64,
}

/// A command for one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum AxisCommand {
    /// Move to a position and stop there.
    MoveTo {
        /// Target position of the plate face (m).
        position_m: f64,
        /// Cruise speed (m/s, > 0, at most the plate's limit).
        velocity_m_per_s: f64,
        /// Acceleration and deceleration (m/s², > 0, at most the plate's limit).
        acceleration_m_per_s2: f64,
    },
    /// Run at a velocity for a bounded time, then stop: a bounded duration is what lets the
    /// limit checker prove the whole motion safe before it starts.
    Velocity {
        /// Signed velocity along the axis (m/s).
        velocity_m_per_s: f64,
        /// How long to hold that velocity before decelerating (s, > 0).
        duration_s: f64,
        /// Acceleration and deceleration (m/s², > 0, at most the plate's limit).
        acceleration_m_per_s2: f64,
    },
    /// Decelerate to rest at the plate's acceleration limit.
    Stop,
}

/// A command addressed to one plate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlateCommand {
    /// The plate to move.
    pub plate: PlateId,
    /// What it should do.
    pub command: AxisCommand,
}

/// The last command accepted for a plate, with its end point: what the dashboard ghosts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisSetpoint {
    /// The plate.
    pub plate: PlateId,
    /// Where the accepted motion ends (m).
    pub target_position_m: f64,
    /// The command's cruise velocity (m/s, signed along the axis; 0 for a stop).
    pub velocity_m_per_s: f64,
}

/// One reading of a load cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoadCellReading {
    /// Which cell.
    pub cell: LoadCellId,
    /// The calibration that turned `raw` into `wrench`.
    pub calibration_id: String,
    /// How many tares have been applied to that calibration's offsets.
    pub tare_count: u32,
    /// The amplifier's channel values, before calibration (units of the amplifier, e.g. mV/V).
    pub raw: [f64; 5],
    /// The calibrated wrench.
    pub wrench: Wrench5,
    /// When the reading was taken, on the rig's monotonic clock (s).
    pub time_s: f64,
}

/// What must be known of the powder to turn a volume into a void ratio.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpecimenMass {
    /// Mass of powder in the box (kg).
    pub mass_kg: f64,
    /// Density of the particles' solid material (kg/m³), e.g. 7800 for carbonyl iron.
    pub particle_density_kg_per_m3: f64,
}

/// Quantities derived from the plate positions and load cells.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Derived {
    /// Box length along x, between the x plates (m).
    pub lx_m: f64,
    /// Box length along y, between the y plates (m).
    pub ly_m: f64,
    /// Box height, between the fixed bottom and top plates (m).
    pub lz_m: f64,
    /// Specimen volume Lx·Ly·Lz (m³).
    pub volume_m3: f64,
    /// Normal stress on the x plates: Fx/(Ly·Lz), compression positive (Pa).
    pub stress_x_pa: f64,
    /// Normal stress on the y plates: Fy/(Lx·Lz) (Pa).
    pub stress_y_pa: f64,
    /// Normal stress on the bottom plate: Fz/(Lx·Ly) (Pa).
    pub stress_z_pa: f64,
    /// Void ratio E = V/V_s − 1, V_s = m/ρ_s; present when the specimen mass is known.
    pub void_ratio: Option<f64>,
    /// Porosity n = 1 − V_s/V; present when the specimen mass is known.
    pub porosity: Option<f64>,
}

/// One coherent sample of the whole rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Sequence number, strictly increasing by one per sample from the rig's start.
    pub sequence: u64,
    /// When the sample was assembled, on the rig's monotonic clock (s).
    pub time_s: f64,
    /// Readbacks of the four axes, in [`PlateId::ALL`] order.
    pub axes: [AxisStatus; 4],
    /// The last accepted setpoint per plate, in [`PlateId::ALL`] order.
    pub setpoints: [AxisSetpoint; 4],
    /// The three load-cell readings, in [`LoadCellId::ALL`] order.
    pub load_cells: [LoadCellReading; 3],
    /// Box dimensions, stresses and (if known) void ratio.
    pub derived: Derived,
}

impl Sample {
    /// The readback of one plate.
    pub fn axis(&self, plate: PlateId) -> &AxisStatus {
        &self.axes[plate.index()]
    }

    /// The reading of one load cell.
    pub fn load_cell(&self, cell: LoadCellId) -> &LoadCellReading {
        &self.load_cells[cell.index()]
    }

    /// Plate positions in [`PlateId::ALL`] order (m).
    pub fn positions_m(&self) -> [f64; 4] {
        self.axes.map(|a| a.position_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_codes_read_as_the_manuals_print_them_and_in_decimal() {
        assert_eq!(FaultCode(0x0A01).to_string(), "0x0A01 (2561)");
        assert_eq!(FaultCode(7).to_string(), "0x0007 (7)");
        assert_eq!(FaultCode(0x0001_2345).to_string(), "0x12345 (74565)");
    }

    #[test]
    fn each_box_axis_is_bounded_by_its_two_opposite_plates() {
        for axis in BoxAxis::ALL {
            let (minus, plus) = axis.plates();
            assert_eq!(minus.axis(), axis);
            assert_eq!(minus.opposite(), plus);
            assert!(minus.outward_sign() < 0.0 && plus.outward_sign() > 0.0);
        }
    }
}
