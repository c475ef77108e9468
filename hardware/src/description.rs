//! Rig description files (TOML): geometry, plate and load-cell maps, limits, calibration,
//! control rates and simulator settings, with a provenance note on every physical value.
//!
//! A file is parsed strictly (unknown keys are errors) and then validated as a whole; every
//! problem found is reported with the dotted key it concerns, so a person can fix them all in
//! one pass.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::calibration::Calibration;
use crate::types::{BoxAxis, LoadCellId, LoadCellLocation, PlateId};

/// The mechanical range of opposite-plate distances of the true biaxial tester
/// (paper, section 2.2.1: "from a maximum distance of 130 mm to a minimum distance of 70 mm").
pub const MECHANICAL_DISTANCE_RANGE_M: (f64, f64) = (0.070, 0.130);

/// The default description of the Braunschweig tester, as far as it is known.
pub const BRAUNSCHWEIG_TOML: &str = include_str!("../braunschweig.toml");

/// Where a value came from, so an operator can tell measured facts from defaults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Provenance {
    /// Measured on this rig.
    Measured,
    /// Stated in the paper or its references.
    Paper,
    /// An assumption (a placeholder until somebody measures it).
    Assumed,
}

impl std::fmt::Display for Provenance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Provenance::Measured => "measured",
            Provenance::Paper => "from the paper",
            Provenance::Assumed => "assumed",
        })
    }
}

/// A physical value with where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Noted {
    /// The value, in the unit its key names.
    pub value: f64,
    /// Where it came from.
    pub provenance: Provenance,
    /// Free text: the source, the reasoning behind an assumption.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// Which backend drives the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// The kinematic simulator with an analytic powder.
    Kinematic,
    /// The DEM-backed digital twin.
    Twin,
    /// Real drives and amplifiers.
    Real,
}

/// The whole rig description.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigDescription {
    /// Identification and backend.
    pub rig: RigInfo,
    /// The box.
    pub geometry: Geometry,
    /// The four side plates, keyed `x_minus`, `x_plus`, `y_minus`, `y_plus`.
    pub plates: BTreeMap<String, PlateConfig>,
    /// The three load cells, keyed `lc1`, `lc2`, `lc3`.
    pub load_cells: BTreeMap<String, LoadCellConfig>,
    /// Sampling and control rates.
    pub control: ControlConfig,
    /// Settings of the simulated backends.
    #[serde(default)]
    pub sim: SimConfig,
    /// Settings of the DEM-backed twin.
    #[serde(default)]
    pub twin: crate::sim::twin::TwinConfig,
    /// How the real backend reaches its drives and amplifiers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub real: Option<crate::description_real::RealConfig>,
}

/// Identification of the rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigInfo {
    /// A name people recognise.
    pub name: String,
    /// Which backend to use.
    pub backend: Backend,
    /// Free text.
    #[serde(default)]
    pub notes: String,
}

/// The box geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Distance between the fixed bottom and top plates (m).
    pub lz_m: Noted,
    /// Smallest allowed distance between opposite side plates (m).
    pub min_opposite_distance_m: Noted,
    /// Largest allowed distance between opposite side plates (m).
    pub max_opposite_distance_m: Noted,
    /// Length of each side plate's face (m): the box is closed only while the plates facing
    /// along the other axis are at most this far apart.
    pub plate_face_length_m: Noted,
}

/// One side plate and its drive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlateConfig {
    /// The drive (axis) that moves this plate, as named in the fieldbus configuration.
    pub drive: String,
    /// Lowest position of the plate face the drive may reach (m, rig frame).
    pub travel_min_m: Noted,
    /// Highest position of the plate face the drive may reach (m, rig frame).
    pub travel_max_m: Noted,
    /// Position after homing, where a specimen is filled in (m).
    pub home_m: Noted,
    /// Largest plate speed (m/s).
    pub max_speed_m_per_s: Noted,
    /// Largest plate acceleration (m/s²).
    pub max_acceleration_m_per_s2: Noted,
}

/// One five-component load cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadCellConfig {
    /// Where it sits: `bottom`, or the key of a side plate.
    pub location: String,
    /// Normal force range: exceeding it stops the rig (N).
    pub max_normal_force_n: Noted,
    /// Shear force range, each component (N).
    pub max_shear_force_n: Noted,
    /// Moment range, each component (N·m).
    pub max_moment_nm: Noted,
    /// The calibration in force.
    pub calibration: Calibration,
}

/// Sampling and control rates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Rate at which the rig is sampled and the control loop runs (Hz, 1–10 000; 100 typical).
    pub control_rate_hz: f64,
    /// Gains of the closed-loop stress control.
    #[serde(default)]
    pub stress_pid: StressPid,
    /// Thresholds of the safety supervisor.
    #[serde(default)]
    pub supervisor: crate::supervisor::SupervisorConfig,
}

/// Gains of the stress controller. It works on the *relative* stress error
/// e = (σ_target − σ)/max(σ_target, `stress_floor_pa`) and outputs a compressive true strain rate
/// ε̇ = kp·e + ki·∫e dt + kd·de/dt, so one set of gains serves from 1 kPa to 100 kPa: a powder's
/// tangent stiffness dσ/dε grows roughly in proportion to σ. Tuning: with a tangent stiffness
/// dσ/dε ≈ S·σ (S ≈ ln 10·(1+E)/Cc, about 15–25 for cohesive powders), the loop's time constant
/// is ≈ 1/(S·kp); keep it ≥ 20 control periods, add ki ≈ kp/(5 τ) to remove the steady error of
/// ramps, and leave kd at 0 unless the load cells are quiet.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StressPid {
    /// Proportional gain (1/s per unit relative error; 0.02–0.3).
    pub kp_per_s: f64,
    /// Integral gain (1/s² per unit relative error; 0–0.05).
    pub ki_per_s2: f64,
    /// Derivative gain (dimensionless; usually 0).
    pub kd: f64,
    /// Largest strain rate the controller may command (1/s).
    pub max_strain_rate_per_s: f64,
    /// Stress below which errors are taken relative to this value instead (Pa).
    pub stress_floor_pa: f64,
}

impl Default for StressPid {
    fn default() -> Self {
        StressPid {
            kp_per_s: 0.15,
            ki_per_s2: 0.03,
            kd: 0.0,
            max_strain_rate_per_s: 0.02,
            stress_floor_pa: 500.0,
        }
    }
}

/// Settings of the simulated backends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Seed of the readback noise: the same seed gives the same run.
    pub seed: u64,
    /// Standard deviation of the position readback noise (m; 0–1e-5, typically 1e-7).
    pub position_noise_m: f64,
    /// Standard deviation of the raw load-cell channel noise (amplifier units; typically 1e-4).
    pub raw_noise: f64,
    /// The analytic powder of the kinematic simulator.
    pub powder: SimPowder,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            position_noise_m: 1e-7,
            raw_noise: 1e-4,
            powder: SimPowder::default(),
        }
    }
}

/// An analytic powder for the kinematic simulator: the void ratio falls linearly with
/// log₁₀ σ along a normal compression line, and below the preconsolidation pressure it follows
/// a much stiffer recompression line. Not a constitutive model: just enough for the load cells
/// to respond like a cohesive powder in the paper's stress range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimPowder {
    /// Mass of powder in the box, used when no specimen is given (kg).
    pub mass_kg: f64,
    /// Particle (solid) density (kg/m³); carbonyl iron ≈ 7800.
    pub particle_density_kg_per_m3: f64,
    /// Void ratio on the normal compression line at σ = 1 kPa (dimensionless, 1–4).
    pub void_ratio_at_1kpa: f64,
    /// Compression index: drop of void ratio per decade of stress on first loading (0.05–1).
    pub compression_index: f64,
    /// Recompression index: the same below the preconsolidation pressure (≈ Cc/10).
    pub recompression_index: f64,
    /// Preconsolidation pressure of the as-filled specimen (Pa): sieving gives a few hundred Pa,
    /// a precompaction raises it; it also rises whenever the powder is loaded beyond it.
    pub preconsolidation_pa: f64,
    /// Ratio of the minor to the major principal stress in uniaxial compaction (K0, 0.3–0.8).
    pub lateral_stress_ratio: f64,
}

impl Default for SimPowder {
    fn default() -> Self {
        SimPowder {
            mass_kg: 1.35,
            particle_density_kg_per_m3: 7800.0,
            void_ratio_at_1kpa: 2.2,
            compression_index: 0.35,
            recompression_index: 0.03,
            preconsolidation_pa: 300.0,
            lateral_stress_ratio: 0.5,
        }
    }
}

/// One problem in a description, with the dotted key it concerns.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// The key (`geometry.min_opposite_distance_m`), or `(file)` for a syntax error.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}", self.key, self.message)
    }
}

/// A description that cannot be used, with every problem found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct DescriptionError {
    /// Where it was read from, if a file.
    pub source_name: String,
    /// Every problem found.
    pub problems: Vec<Problem>,
}

impl std::fmt::Display for DescriptionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rig description {} is invalid ({} problem{}):",
            self.source_name,
            self.problems.len(),
            if self.problems.len() == 1 { "" } else { "s" }
        )?;
        for p in &self.problems {
            write!(f, "\n  - {p}")?;
        }
        Ok(())
    }
}

/// A description that has been checked, with the lookups the rest of the crate needs.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidRig {
    /// The description as written.
    pub description: RigDescription,
    /// Plate configurations in [`PlateId::ALL`] order.
    pub plates: [PlateConfig; 4],
    /// Load cells in [`LoadCellId::ALL`] order, with their resolved location.
    pub load_cells: [(LoadCellConfig, LoadCellLocation); 3],
    /// Things that do not block use but an operator should know (an expired calibration).
    pub warnings: Vec<Problem>,
}

impl ValidRig {
    /// Parse and validate TOML text; `source_name` names it in errors.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self, DescriptionError> {
        let description: RigDescription = toml::from_str(text).map_err(|e| DescriptionError {
            source_name: source_name.to_string(),
            problems: vec![Problem {
                key: e
                    .span()
                    .map(|s| format!("(line {})", line_of(text, s.start)))
                    .unwrap_or_else(|| "(file)".to_string()),
                message: e.message().to_string(),
            }],
        })?;
        validate(description, source_name)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, DescriptionError> {
        let (name, text) = read_text(path).map_err(|(source_name, p)| DescriptionError {
            source_name,
            problems: vec![p],
        })?;
        Self::from_toml(&text, &name)
    }

    /// The built-in description of the Braunschweig tester.
    pub fn braunschweig() -> Self {
        match Self::from_toml(BRAUNSCHWEIG_TOML, "braunschweig.toml (built in)") {
            Ok(v) => v,
            // The built-in file is checked by a unit test; reaching this is a build defect.
            Err(e) => panic!("the built-in rig description is invalid: {e}"),
        }
    }

    /// A plate's configuration.
    pub fn plate(&self, plate: PlateId) -> &PlateConfig {
        &self.plates[plate.index()]
    }

    /// A load cell's configuration and location.
    pub fn load_cell(&self, cell: LoadCellId) -> &(LoadCellConfig, LoadCellLocation) {
        &self.load_cells[cell.index()]
    }

    /// Distance between bottom and top plates (m).
    pub fn lz_m(&self) -> f64 {
        self.description.geometry.lz_m.value
    }

    /// Home positions in [`PlateId::ALL`] order (m).
    pub fn home_positions_m(&self) -> [f64; 4] {
        self.plates.clone().map(|p| p.home_m.value)
    }

    /// Every physical value with its provenance, as (dotted key, value, provenance, note).
    pub fn provenance_table(&self) -> Vec<(String, f64, Provenance, Option<String>)> {
        let d = &self.description;
        let mut out = Vec::new();
        let mut push =
            |key: String, n: &Noted| out.push((key, n.value, n.provenance, n.note.clone()));
        let g = &d.geometry;
        push("geometry.lz_m".into(), &g.lz_m);
        push(
            "geometry.min_opposite_distance_m".into(),
            &g.min_opposite_distance_m,
        );
        push(
            "geometry.max_opposite_distance_m".into(),
            &g.max_opposite_distance_m,
        );
        push(
            "geometry.plate_face_length_m".into(),
            &g.plate_face_length_m,
        );
        for (k, p) in &d.plates {
            push(format!("plates.{k}.travel_min_m"), &p.travel_min_m);
            push(format!("plates.{k}.travel_max_m"), &p.travel_max_m);
            push(format!("plates.{k}.home_m"), &p.home_m);
            push(
                format!("plates.{k}.max_speed_m_per_s"),
                &p.max_speed_m_per_s,
            );
            push(
                format!("plates.{k}.max_acceleration_m_per_s2"),
                &p.max_acceleration_m_per_s2,
            );
        }
        for (k, c) in &d.load_cells {
            push(
                format!("load_cells.{k}.max_normal_force_n"),
                &c.max_normal_force_n,
            );
            push(
                format!("load_cells.{k}.max_shear_force_n"),
                &c.max_shear_force_n,
            );
            push(format!("load_cells.{k}.max_moment_nm"), &c.max_moment_nm);
        }
        out
    }
}

/// A configuration file's name (for messages) and text, or the problem of reading it: shared
/// by every kind of TOML file the hardware layer reads.
pub(crate) fn read_text(path: &Path) -> Result<(String, String), (String, Problem)> {
    let name = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((name, text)),
        Err(e) => Err((
            name,
            Problem {
                key: "(file)".into(),
                message: format!("cannot be read: {e}"),
            },
        )),
    }
}

fn line_of(text: &str, byte: usize) -> usize {
    text[..byte.min(text.len())].matches('\n').count() + 1
}

fn parse_location(s: &str) -> Option<LoadCellLocation> {
    if s == "bottom" {
        return Some(LoadCellLocation::Bottom);
    }
    s.parse::<PlateId>().ok().map(LoadCellLocation::Plate)
}

fn validate(description: RigDescription, source_name: &str) -> Result<ValidRig, DescriptionError> {
    let mut problems = Vec::new();
    let mut warnings = Vec::new();
    let mut bad = |key: String, message: String| problems.push(Problem { key, message });
    let (mech_min, mech_max) = MECHANICAL_DISTANCE_RANGE_M;

    // Every physical value must be a finite number before any rule can be checked.
    let positive = |bad: &mut dyn FnMut(String, String), key: String, v: f64| {
        if !v.is_finite() || v <= 0.0 {
            bad(
                key,
                format!("= {v} must be a finite number greater than zero"),
            );
        }
    };

    let g = &description.geometry;
    positive(&mut bad, "geometry.lz_m".into(), g.lz_m.value);
    positive(
        &mut bad,
        "geometry.plate_face_length_m".into(),
        g.plate_face_length_m.value,
    );
    let dmin = g.min_opposite_distance_m.value;
    let dmax = g.max_opposite_distance_m.value;
    for (key, v) in [
        ("geometry.min_opposite_distance_m", dmin),
        ("geometry.max_opposite_distance_m", dmax),
    ] {
        if !(v >= mech_min - 1e-12 && v <= mech_max + 1e-12) {
            bad(
                key.into(),
                format!(
                    "= {:.1} mm is outside the tester's mechanical range [{:.0}, {:.0}] mm (paper, section 2.2.1)",
                    v * 1e3,
                    mech_min * 1e3,
                    mech_max * 1e3
                ),
            );
        }
    }
    if dmin >= dmax {
        bad(
            "geometry.min_opposite_distance_m".into(),
            format!(
                "= {:.1} mm must be below max_opposite_distance_m = {:.1} mm",
                dmin * 1e3,
                dmax * 1e3
            ),
        );
    }
    if g.plate_face_length_m.value < dmax {
        bad(
            "geometry.plate_face_length_m".into(),
            format!(
                "= {:.1} mm is shorter than max_opposite_distance_m = {:.1} mm: the box could open",
                g.plate_face_length_m.value * 1e3,
                dmax * 1e3
            ),
        );
    }

    // Plates: exactly the four, each with a consistent travel.
    let mut plates: Vec<Option<PlateConfig>> = vec![None; 4];
    for (key, p) in &description.plates {
        match key.parse::<PlateId>() {
            Ok(id) => plates[id.index()] = Some(p.clone()),
            Err(e) => bad(format!("plates.{key}"), e),
        }
    }
    for id in PlateId::ALL {
        let Some(p) = &plates[id.index()] else {
            bad(
                format!("plates.{}", id.key()),
                "is missing: the tester has four side plates (x_minus, x_plus, y_minus, y_plus)"
                    .into(),
            );
            continue;
        };
        let k = |f: &str| format!("plates.{}.{f}", id.key());
        for (f, v) in [
            ("travel_min_m", p.travel_min_m.value),
            ("travel_max_m", p.travel_max_m.value),
            ("home_m", p.home_m.value),
        ] {
            if !v.is_finite() {
                bad(k(f), format!("= {v} is not a finite number"));
            }
        }
        positive(&mut bad, k("max_speed_m_per_s"), p.max_speed_m_per_s.value);
        positive(
            &mut bad,
            k("max_acceleration_m_per_s2"),
            p.max_acceleration_m_per_s2.value,
        );
        if p.travel_min_m.value >= p.travel_max_m.value {
            bad(
                k("travel_min_m"),
                format!(
                    "= {} m must be below travel_max_m = {} m",
                    p.travel_min_m.value, p.travel_max_m.value
                ),
            );
        }
        if p.home_m.value < p.travel_min_m.value || p.home_m.value > p.travel_max_m.value {
            bad(
                k("home_m"),
                format!(
                    "= {} m is outside the plate's travel [{}, {}] m",
                    p.home_m.value, p.travel_min_m.value, p.travel_max_m.value
                ),
            );
        }
        if p.drive.trim().is_empty() {
            bad(
                k("drive"),
                "is empty: name the drive that moves this plate".into(),
            );
        }
    }
    // The home box must itself be a legal box.
    if let [Some(xm), Some(xp), Some(ym), Some(yp)] = &plates[..] {
        for (axis, lo, hi) in [("x", xm, xp), ("y", ym, yp)] {
            let l = hi.home_m.value - lo.home_m.value;
            if l < dmin - 1e-12 || l > dmax + 1e-12 {
                bad(
                    format!("plates.{axis}_plus.home_m"),
                    format!(
                        "gives L{axis} = {:.1} mm at home, outside [{:.1}, {:.1}] mm",
                        l * 1e3,
                        dmin * 1e3,
                        dmax * 1e3
                    ),
                );
            }
        }
    }

    // Load cells: LC1 in the bottom, LC2 on an x plate, LC3 on a y plate.
    let mut cells: Vec<Option<(LoadCellConfig, LoadCellLocation)>> = vec![None; 3];
    for (key, c) in &description.load_cells {
        let Some(id) = LoadCellId::ALL.into_iter().find(|id| id.key() == key) else {
            bad(
                format!("load_cells.{key}"),
                "is not a load cell of the tester: expected lc1, lc2 and lc3".into(),
            );
            continue;
        };
        let Some(location) = parse_location(&c.location) else {
            bad(
                format!("load_cells.{key}.location"),
                format!(
                    "= \"{}\" is not a place: expected bottom, x_minus, x_plus, y_minus or y_plus",
                    c.location
                ),
            );
            continue;
        };
        let ok = match (id, location) {
            (LoadCellId::Lc1, LoadCellLocation::Bottom) => true,
            (LoadCellId::Lc2, LoadCellLocation::Plate(p)) => p.axis() == BoxAxis::X,
            (LoadCellId::Lc3, LoadCellLocation::Plate(p)) => p.axis() == BoxAxis::Y,
            _ => false,
        };
        if !ok {
            bad(
                format!("load_cells.{key}.location"),
                format!(
                    "= \"{}\" is wrong for {key}: LC1 is in the bottom plate, LC2 on an x plate, LC3 on a y plate",
                    c.location
                ),
            );
        }
        let k = |f: &str| format!("load_cells.{key}.{f}");
        positive(
            &mut bad,
            k("max_normal_force_n"),
            c.max_normal_force_n.value,
        );
        positive(&mut bad, k("max_shear_force_n"), c.max_shear_force_n.value);
        positive(&mut bad, k("max_moment_nm"), c.max_moment_nm.value);
        if let Err(e) = c.calibration.validate() {
            let field = match &e {
                crate::calibration::CalibrationError::NotFinite { field } => *field,
                crate::calibration::CalibrationError::Singular { .. } => "matrix",
                crate::calibration::CalibrationError::EmptyValidity { .. } => "valid_from",
            };
            bad(
                k(&format!("calibration.{field}")),
                format!("(calibration {}) {e}", c.calibration.id),
            );
        }
        let today = chrono::Utc::now().date_naive();
        if !c.calibration.is_valid_on(today) {
            warnings.push(Problem {
                key: k("calibration"),
                message: format!(
                    "calibration {} is valid from {} to {}, not today ({today})",
                    c.calibration.id, c.calibration.valid_from, c.calibration.valid_until
                ),
            });
        }
        cells[id.index()] = Some((c.clone(), location));
    }
    for id in LoadCellId::ALL {
        if cells[id.index()].is_none() && !description.load_cells.contains_key(id.key()) {
            bad(
                format!("load_cells.{}", id.key()),
                "is missing: the tester has three five-component load cells (lc1 bottom, lc2 on an x plate, lc3 on a y plate)".into(),
            );
        }
    }

    let rate = description.control.control_rate_hz;
    if !(rate.is_finite() && (1.0..=10_000.0).contains(&rate)) {
        bad(
            "control.control_rate_hz".into(),
            format!("= {rate} Hz is outside the supported range [1, 10000] Hz"),
        );
    }
    let pid = &description.control.stress_pid;
    positive(&mut bad, "control.stress_pid.kp_per_s".into(), pid.kp_per_s);
    positive(
        &mut bad,
        "control.stress_pid.max_strain_rate_per_s".into(),
        pid.max_strain_rate_per_s,
    );
    positive(
        &mut bad,
        "control.stress_pid.stress_floor_pa".into(),
        pid.stress_floor_pa,
    );
    for (key, v) in [
        ("control.stress_pid.ki_per_s2", pid.ki_per_s2),
        ("control.stress_pid.kd", pid.kd),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bad(key.into(), format!("= {v} must be a finite number ≥ 0"));
        }
    }
    let sup = &description.control.supervisor;
    if !(sup.max_sample_gap_s.is_finite() && sup.max_sample_gap_s >= 0.0) {
        bad(
            "control.supervisor.max_sample_gap_s".into(),
            format!(
                "= {} s must be a finite number ≥ 0 (0 disables the check)",
                sup.max_sample_gap_s
            ),
        );
    } else if sup.max_sample_gap_s > 0.0 && sup.max_sample_gap_s < 2.0 / rate {
        bad(
            "control.supervisor.max_sample_gap_s".into(),
            format!(
                "= {} s is shorter than two control periods ({:.4} s): every sample would trip it",
                sup.max_sample_gap_s,
                2.0 / rate
            ),
        );
    }
    let sim = &description.sim;
    for (key, v) in [
        ("sim.position_noise_m", sim.position_noise_m),
        ("sim.raw_noise", sim.raw_noise),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bad(key.into(), format!("= {v} must be a finite number ≥ 0"));
        }
    }
    let pw = &sim.powder;
    for (key, v) in [
        ("sim.powder.mass_kg", pw.mass_kg),
        (
            "sim.powder.particle_density_kg_per_m3",
            pw.particle_density_kg_per_m3,
        ),
        ("sim.powder.void_ratio_at_1kpa", pw.void_ratio_at_1kpa),
        ("sim.powder.compression_index", pw.compression_index),
        ("sim.powder.recompression_index", pw.recompression_index),
        ("sim.powder.preconsolidation_pa", pw.preconsolidation_pa),
        ("sim.powder.lateral_stress_ratio", pw.lateral_stress_ratio),
    ] {
        positive(&mut bad, key.into(), v);
    }
    if pw.recompression_index >= pw.compression_index {
        bad(
            "sim.powder.recompression_index".into(),
            "must be smaller than compression_index (reloading is stiffer than first loading)"
                .into(),
        );
    }
    if pw.lateral_stress_ratio > 1.0 {
        bad(
            "sim.powder.lateral_stress_ratio".into(),
            "must be at most 1".into(),
        );
    }
    for p in description.twin.problems() {
        bad(p.key, p.message);
    }

    // The real backend's links, devices and maps (so `biax rig check` reports them too).
    problems.extend(crate::description_real::problems(
        description.real.as_ref(),
        description.rig.backend,
    ));

    if !problems.is_empty() {
        return Err(DescriptionError {
            source_name: source_name.to_string(),
            problems,
        });
    }
    let plates: Vec<PlateConfig> = plates.into_iter().flatten().collect();
    let cells: Vec<(LoadCellConfig, LoadCellLocation)> = cells.into_iter().flatten().collect();
    let (Ok(plates), Ok(load_cells)) = (<[_; 4]>::try_from(plates), <[_; 3]>::try_from(cells))
    else {
        return Err(DescriptionError {
            source_name: source_name.to_string(),
            problems: vec![Problem {
                key: "(file)".into(),
                message: "plates or load cells incomplete".into(),
            }],
        });
    };
    Ok(ValidRig {
        description,
        plates,
        load_cells,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_description_is_valid() {
        let rig = ValidRig::from_toml(BRAUNSCHWEIG_TOML, "builtin").unwrap();
        assert_eq!(rig.lz_m(), 0.0365);
        assert_eq!(rig.load_cell(LoadCellId::Lc1).1, LoadCellLocation::Bottom);
        assert!(
            rig.provenance_table()
                .iter()
                .any(|(k, _, p, _)| k == "geometry.lz_m" && *p == Provenance::Paper)
        );
    }
}
