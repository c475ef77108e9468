//! The protocol language as posted: metadata, specimen, steps. Parsed strictly (unknown fields
//! are errors, with the path of the offending field); meaning is checked in [`crate::plan`].
//!
//! Conventions: SI units with the unit in every field name. Strain is true strain of an axis,
//! compression positive, measured from the box at the start of the run: ε = ln(L_start / L).

use std::collections::BTreeMap;

use biax_rig::{BoxAxis, PlateId};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A whole test protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// Who, what, why.
    pub metadata: Metadata,
    /// The powder and how it was prepared: history is what is studied, so it is required.
    pub specimen: Specimen,
    /// What the rig does, in order.
    pub steps: Vec<Step>,
    /// The state the rig must be in for the run to start (box size, stresses, a fresh
    /// specimen). A run whose rig is not there is refused, or waits in the queue, saying why.
    /// A protocol whose first step is `new_specimen` makes its own start and skips the check.
    #[serde(default, skip_serializing_if = "StartRequirements::is_empty")]
    pub start: StartRequirements,
}

/// Where a protocol needs the rig to be when it starts. Validation plans every step from the
/// box at its filling size (the plates at home), so a protocol that depends on that says so.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct StartRequirements {
    /// Every side plate within 0.5 mm of its filling (home) position.
    #[serde(default, skip_serializing_if = "is_false")]
    pub box_at_filling_size: bool,
    /// σx, σy and σz all below this (Pa).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stresses_below_pa: Option<f64>,
    /// The specimen in the box not yet compacted by an earlier run (filled by a `new_specimen`
    /// step or action since the last run).
    #[serde(default, skip_serializing_if = "is_false")]
    pub fresh_specimen: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl StartRequirements {
    /// True when the protocol needs nothing of the rig at its start.
    pub fn is_empty(&self) -> bool {
        !self.box_at_filling_size && self.stresses_below_pa.is_none() && !self.fresh_specimen
    }
}

/// A fresh specimen: every plate back to its filling (home) position, the old specimen out,
/// the load cells tared with the box empty, then the box filled with the protocol's specimen
/// as its preparation says. The simulated backends empty and fill it themselves; on the real
/// rig the run pauses twice, until the operator has emptied the box and until it is filled,
/// each time going on with Resume. Only as a protocol's first step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NewSpecimen {
    /// Plate speed back to the filling position (m/s; default: the slowest plate's largest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_m_per_s: Option<f64>,
    /// Tare the load cells before filling (default true).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub tare: bool,
}

impl NewSpecimen {
    /// At the default speed, with a tare.
    pub fn default_tared() -> Self {
        NewSpecimen {
            speed_m_per_s: None,
            tare: true,
        }
    }
}

fn yes() -> bool {
    true
}

fn is_true(b: &bool) -> bool {
    *b
}

/// Who, what, why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Metadata {
    /// A short name for lists.
    pub name: String,
    /// Who runs it.
    #[serde(default)]
    pub operator: String,
    /// Free text.
    #[serde(default)]
    pub notes: String,
    /// Tags for finding runs later.
    #[serde(default)]
    pub tags: Vec<String>,
}

/// The powder in the box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Specimen {
    /// Powder name and batch, e.g. "carbonyl iron, 1.94 µm".
    pub powder: String,
    /// Mass of powder in the box (kg).
    pub mass_kg: f64,
    /// Density of the particles' solid material (kg/m³); carbonyl iron ≈ 7800.
    pub particle_density_kg_per_m3: f64,
    /// Median particle diameter (m), e.g. 1.94e-6.
    pub median_diameter_m: f64,
    /// How the specimen was made.
    pub preparation: Preparation,
}

/// The specimen's preparation history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Preparation {
    /// How the powder was sieved into the box.
    pub sieving: Sieving,
    /// Precompaction in z (transverse to the later compaction), before the test.
    pub precompaction_z: PrecompactionZ,
    /// Whether the plates were greased.
    pub grease: bool,
    /// Whether the plates were covered with rubber membranes.
    pub membranes: bool,
    /// Free text.
    #[serde(default)]
    pub notes: String,
}

/// Sieving into the box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Sieving {
    /// Sieve mesh opening (m).
    pub mesh_m: f64,
    /// How: e.g. "by hand, in layers of 5 mm".
    pub method: String,
}

/// Precompaction in z before the test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, rename_all = "snake_case", tag = "kind")]
pub enum PrecompactionZ {
    /// Not precompacted.
    None,
    /// Loaded in z by a stress for a duration.
    Stress {
        /// Stress applied (Pa).
        stress_pa: f64,
        /// How long (s).
        duration_s: f64,
    },
    /// Compressed in z by a displacement.
    Displacement {
        /// Displacement of the top (m).
        displacement_m: f64,
    },
}

/// One step: exactly one action (`new_specimen`, `approach`, `move`, `compact`, `hold`,
/// `unload`, `path`, `repeat`), optional stop conditions, a recording rate and a label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// A name shown in the run's events and the dashboard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// Recording rate during this step (Hz, at most the control rate; default: every sample).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_rate_hz: Option<f64>,
    /// The step ends when any of these is met (and always on a safety limit).
    #[serde(default, skip_serializing_if = "StopConditions::is_empty")]
    pub until: StopConditions,
    /// A fresh specimen in the box (first step only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub new_specimen: Option<NewSpecimen>,
    /// Move plates until contact is felt, or to positions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach: Option<Approach>,
    /// Plates to positions at a speed.
    #[serde(default, rename = "move", skip_serializing_if = "Option::is_none")]
    pub move_to: Option<MoveTo>,
    /// Compact along one axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compact: Option<Compact>,
    /// Hold stress or position for a time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold: Option<Hold>,
    /// Reduce the stress at a rate to a level.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unload: Option<Unload>,
    /// Mixed control along a list of points.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<Path>,
    /// A list of steps, several times.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repeat: Option<Repeat>,
}

/// Stop conditions: the step ends when any one is met. Where the step has a direction on the
/// condition's axis (`compact` loads, `unload` unloads, a stress ramp goes towards its target),
/// a stress, strain or void ratio is met once it is at or beyond the value in that direction,
/// even if it already was at the step's start. Otherwise "reached" means crossed in the
/// direction from the value at the step's start towards the given value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct StopConditions {
    /// Which axis `stress_pa` and `strain` refer to (default: the step's own axis, else x).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<BoxAxis>,
    /// Normal stress on that axis reached (Pa).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stress_pa: Option<f64>,
    /// True strain of that axis reached (compression positive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain: Option<f64>,
    /// A plate reached a position (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_m: Option<PlatePosition>,
    /// Void ratio reached.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub void_ratio: Option<f64>,
    /// Time since the step started (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
    /// The axis stress fell this many percent below its peak in this step (a failure).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_drop_pct: Option<f64>,
}

impl StopConditions {
    /// True when no condition is set.
    pub fn is_empty(&self) -> bool {
        self.stress_pa.is_none()
            && self.strain.is_none()
            && self.position_m.is_none()
            && self.void_ratio.is_none()
            && self.time_s.is_none()
            && self.peak_drop_pct.is_none()
    }
}

/// A plate and a position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlatePosition {
    /// The plate.
    pub plate: PlateId,
    /// Its face position (m).
    pub value_m: f64,
}

/// Move plates inward until the load cell of their axis feels contact, or to positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Approach {
    /// The plates that move.
    pub plates: Vec<PlateId>,
    /// Speed of each plate (m/s).
    pub speed_m_per_s: f64,
    /// Stop when the normal force of the moving plates' axis load cell reaches this (N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_force_n: Option<f64>,
    /// Or stop at these positions (m), per plate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positions_m: Option<BTreeMap<PlateId, f64>>,
}

/// Plates to positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MoveTo {
    /// Target face position per plate (m).
    pub positions_m: BTreeMap<PlateId, f64>,
    /// Cruise speed (m/s).
    pub speed_m_per_s: f64,
}

/// Which plates move an axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields, rename_all = "snake_case", tag = "kind")]
pub enum Sides {
    /// Both plates, each at half the rate: the box centre stays put.
    #[default]
    Symmetric,
    /// One plate moves, the other holds its position.
    OneSided {
        /// The plate that moves.
        plate: PlateId,
    },
}

/// How an axis is controlled when it is not the step's main axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields, rename_all = "snake_case", tag = "kind")]
pub enum AxisHold {
    /// Plates stay where they are.
    #[default]
    Position,
    /// Plates move to keep a normal stress (closed loop).
    Stress {
        /// The stress to keep (Pa).
        stress_pa: f64,
    },
}

/// How a compaction is driven.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, rename_all = "snake_case", tag = "mode")]
pub enum Drive {
    /// Constant rate of change of the box length (m/s; the sum of both plates' speeds).
    Velocity {
        /// Closing speed of the box length (m/s, > 0).
        speed_m_per_s: f64,
    },
    /// Constant true strain rate (1/s, > 0).
    StrainRate {
        /// dε/dt (1/s).
        rate_per_s: f64,
    },
    /// A linear stress ramp from the stress at the step's start, closed loop.
    StressRamp {
        /// dσ/dt (Pa/s, > 0).
        rate_pa_per_s: f64,
        /// Final stress (Pa); the step ends when it is reached and settled.
        target_stress_pa: f64,
    },
    /// A list of stress levels, each held until it settles (closed loop).
    StressSteps {
        /// The stress levels (Pa), in order.
        levels_pa: Vec<f64>,
        /// When a level counts as reached.
        #[serde(default)]
        settle: Settle,
    },
}

/// A settling criterion for a stress level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Settle {
    /// Within this many percent of the level (default 2).
    pub tolerance_pct: f64,
    /// For this long without leaving the band (s, default 2).
    pub within_s: f64,
    /// Then held this long before the next level (s, default 0).
    pub hold_s: f64,
    /// Give up on a level after this long and go on, with an event (s, default 600).
    pub max_wait_s: f64,
}

impl Default for Settle {
    fn default() -> Self {
        Settle {
            tolerance_pct: 2.0,
            within_s: 2.0,
            hold_s: 0.0,
            max_wait_s: 600.0,
        }
    }
}

/// Compact along one axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Compact {
    /// The compaction axis.
    pub axis: BoxAxis,
    /// How it is driven.
    pub drive: Drive,
    /// Which plates move.
    #[serde(default)]
    pub sides: Sides,
    /// What the other axis does.
    #[serde(default)]
    pub other_axis: AxisHold,
}

/// Hold each axis by position or stress for a time (records relaxation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Hold {
    /// How long (s).
    pub duration_s: f64,
    /// What the x axis does.
    #[serde(default)]
    pub x: AxisHold,
    /// What the y axis does.
    #[serde(default)]
    pub y: AxisHold,
}

/// Reduce the stress on an axis at a rate to a level (closed loop).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Unload {
    /// The axis.
    pub axis: BoxAxis,
    /// dσ/dt magnitude (Pa/s, > 0).
    pub rate_pa_per_s: f64,
    /// Final stress (Pa, ≥ 0).
    pub to_stress_pa: f64,
    /// Which plates move.
    #[serde(default)]
    pub sides: Sides,
    /// What the other axis does.
    #[serde(default)]
    pub other_axis: AxisHold,
}

/// Mixed control: per axis, a stress or a strain (from the step's start) as a function of time,
/// linear between points. Volume-preserving shear: εx = −εy at every point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Path {
    /// The points, in increasing time from 0 (the step's start).
    pub points: Vec<PathPoint>,
}

/// One point of a path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PathPoint {
    /// Time since the step's start (s).
    pub time_s: f64,
    /// The x axis target.
    pub x: AxisTarget,
    /// The y axis target.
    pub y: AxisTarget,
}

/// A target for one axis at one point of a path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum AxisTarget {
    /// Normal stress (Pa).
    StressPa(f64),
    /// True strain since the *step's* start (compression positive), so cycles can follow any
    /// earlier compaction.
    Strain(f64),
}

/// Steps repeated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Repeat {
    /// How many times (≥ 1).
    pub times: u32,
    /// The steps.
    pub steps: Vec<Step>,
}

/// The JSON Schema of the protocol language.
pub fn json_schema() -> serde_json::Value {
    serde_json::to_value(schemars::schema_for!(Protocol)).unwrap_or(serde_json::Value::Null)
}
