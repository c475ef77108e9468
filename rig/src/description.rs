//! Rig description files (TOML): geometry, plate and load-cell maps, limits, calibration,
//! control rates and simulator settings, with a provenance note on every physical value.
//!
//! A file is parsed strictly (unknown keys are errors) and then validated as a whole; every
//! problem found is reported with the dotted key it concerns, so a person can fix them all in
//! one pass.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

pub mod section;
mod validate;

use crate::calibration::Calibration;
pub use crate::provenance::Provenance;
use crate::types::{LoadCellId, LoadCellLocation, PlateId};
use section::SectionCheck;

/// The mechanical range of opposite-plate distances of the true biaxial tester
/// (paper, section 2.2.1: "from a maximum distance of 130 mm to a minimum distance of 70 mm").
pub const MECHANICAL_DISTANCE_RANGE_M: (f64, f64) = (0.070, 0.130);

/// The default description of the Braunschweig tester, as far as it is known.
pub const BRAUNSCHWEIG_TOML: &str = include_str!("../../hardware/braunschweig.toml");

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
    /// The twin's own section (`[twin]`), parsed and checked by `biax-twin` (see
    /// [`crate::section`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin: Option<toml::Table>,
    /// The real backend's own section (`[real]`: how it reaches its drives and amplifiers),
    /// parsed and checked by `biax-modbus` (see [`crate::section`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub real: Option<toml::Table>,
}

impl RigDescription {
    /// A backend's section as written, by its key; `None` if the file has none.
    pub fn raw_section(&self, key: &str) -> Option<&toml::Table> {
        match key {
            "twin" => self.twin.as_ref(),
            "real" => self.real.as_ref(),
            _ => None,
        }
    }

    /// Where a backend's section is kept, by its key; `None` for a key that names no backend.
    pub fn raw_section_mut(&mut self, key: &str) -> Option<&mut Option<toml::Table>> {
        match key {
            "twin" => Some(&mut self.twin),
            "real" => Some(&mut self.real),
            _ => None,
        }
    }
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
    pub supervisor: SupervisorConfig,
}

/// Thresholds of the safety supervisor (`crate::supervisor`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Longest gap between two samples before the loop counts as stalled (s; typically 5–20
    /// control periods). 0 disables the check.
    pub max_sample_gap_s: f64,
    /// How many consecutive samples with bit-identical raw channels make a load cell "frozen"
    /// (a real amplifier always shows noise). 0 disables the check (for noise-free simulators).
    pub frozen_cell_samples: u32,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            max_sample_gap_s: 0.25,
            frozen_cell_samples: 50,
        }
    }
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
    /// Where it was read from.
    source: RigSource,
}

/// Where a description was read from: its name in messages and, for a file, its text (the
/// lines of a backend section's syntax errors).
#[derive(Debug, Clone, PartialEq)]
struct RigSource {
    name: String,
    text: Option<std::sync::Arc<str>>,
}

impl ValidRig {
    /// Parse and validate TOML text; `source_name` names it in errors. The backends' own
    /// sections are kept as written: [`ValidRig::section`] parses and checks one, and
    /// [`ValidRig::from_toml_with`] checks them with the rest in one pass.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self, DescriptionError> {
        Self::from_toml_with(text, source_name, &[])
    }

    /// Parse and validate TOML text with the backends' section checks: every problem of the
    /// file is reported together.
    pub fn from_toml_with(
        text: &str,
        source_name: &str,
        sections: &[SectionCheck],
    ) -> Result<Self, DescriptionError> {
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
        let source = RigSource {
            name: source_name.to_string(),
            text: Some(text.into()),
        };
        validate::validate(description, source, sections)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, DescriptionError> {
        Self::from_file_with(path, &[])
    }

    /// Read, parse and validate a file with the backends' section checks.
    pub fn from_file_with(
        path: &Path,
        sections: &[SectionCheck],
    ) -> Result<Self, DescriptionError> {
        let (name, text) = read_text(path).map_err(|(source_name, p)| DescriptionError {
            source_name,
            problems: vec![p],
        })?;
        Self::from_toml_with(&text, &name, sections)
    }

    /// Where the description was read from, as messages name it.
    pub fn source_name(&self) -> &str {
        &self.source.name
    }

    /// The text it was read from.
    pub fn source_text(&self) -> Option<&str> {
        self.source.text.as_deref()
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
pub fn read_text(path: &Path) -> Result<(String, String), (String, Problem)> {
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

pub(crate) fn line_of(text: &str, byte: usize) -> usize {
    text[..byte.min(text.len())].matches('\n').count() + 1
}

fn parse_location(s: &str) -> Option<LoadCellLocation> {
    if s == "bottom" {
        return Some(LoadCellLocation::Bottom);
    }
    s.parse::<PlateId>().ok().map(LoadCellLocation::Plate)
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
