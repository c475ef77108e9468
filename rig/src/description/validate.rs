//! The checks of a whole rig description, in the order they are reported: geometry, plates,
//! the home box, load cells, control, the simulators, then each backend's own section.

use super::section::SectionCheck;
use super::{
    DescriptionError, LoadCellConfig, MECHANICAL_DISTANCE_RANGE_M, PlateConfig, Problem,
    RigDescription, RigSource, ValidRig, parse_location,
};
use crate::types::{BoxAxis, LoadCellId, LoadCellLocation, PlateId};

/// Problems (which block use) and warnings (which do not) found so far.
#[derive(Default)]
struct Findings {
    problems: Vec<Problem>,
    warnings: Vec<Problem>,
}

impl Findings {
    fn bad(&mut self, key: impl Into<String>, message: String) {
        self.problems.push(Problem {
            key: key.into(),
            message,
        });
    }

    /// Every physical value must be a finite number before any rule can be checked.
    fn positive(&mut self, key: impl Into<String>, v: f64) {
        if !v.is_finite() || v <= 0.0 {
            self.bad(
                key,
                format!("= {v} must be a finite number greater than zero"),
            );
        }
    }

    fn non_negative(&mut self, key: &str, v: f64) {
        if !(v.is_finite() && v >= 0.0) {
            self.bad(key, format!("= {v} must be a finite number ≥ 0"));
        }
    }
}

/// Check `description` as a whole, with the backends' `sections`; `source` names it in errors
/// and gives the lines of a section's syntax errors.
pub(super) fn validate(
    description: RigDescription,
    source: RigSource,
    sections: &[SectionCheck],
) -> Result<ValidRig, DescriptionError> {
    let mut f = Findings::default();
    geometry(&mut f, &description);
    let plates = plates(&mut f, &description);
    home_box(&mut f, &description, &plates);
    let cells = load_cells(&mut f, &description);
    control(&mut f, &description);
    simulators(&mut f, &description);
    for check in sections {
        f.problems
            .extend(check(&description, source.text.as_deref()));
    }

    if !f.problems.is_empty() {
        return Err(DescriptionError {
            source_name: source.name,
            problems: f.problems,
        });
    }
    let plates: Vec<PlateConfig> = plates.into_iter().flatten().collect();
    let cells: Vec<(LoadCellConfig, LoadCellLocation)> = cells.into_iter().flatten().collect();
    let (Ok(plates), Ok(load_cells)) = (<[_; 4]>::try_from(plates), <[_; 3]>::try_from(cells))
    else {
        return Err(DescriptionError {
            source_name: source.name,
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
        warnings: f.warnings,
        source,
    })
}

fn geometry(f: &mut Findings, description: &RigDescription) {
    let (mech_min, mech_max) = MECHANICAL_DISTANCE_RANGE_M;
    let g = &description.geometry;
    f.positive("geometry.lz_m", g.lz_m.value);
    f.positive("geometry.plate_face_length_m", g.plate_face_length_m.value);
    let dmin = g.min_opposite_distance_m.value;
    let dmax = g.max_opposite_distance_m.value;
    for (key, v) in [
        ("geometry.min_opposite_distance_m", dmin),
        ("geometry.max_opposite_distance_m", dmax),
    ] {
        if !(v >= mech_min - 1e-12 && v <= mech_max + 1e-12) {
            f.bad(
                key,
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
        f.bad(
            "geometry.min_opposite_distance_m",
            format!(
                "= {:.1} mm must be below max_opposite_distance_m = {:.1} mm",
                dmin * 1e3,
                dmax * 1e3
            ),
        );
    }
    if g.plate_face_length_m.value < dmax {
        f.bad(
            "geometry.plate_face_length_m",
            format!(
                "= {:.1} mm is shorter than max_opposite_distance_m = {:.1} mm: the box could open",
                g.plate_face_length_m.value * 1e3,
                dmax * 1e3
            ),
        );
    }
}

/// Plates: exactly the four, each with a consistent travel; in [`PlateId::ALL`] order.
fn plates(f: &mut Findings, description: &RigDescription) -> Vec<Option<PlateConfig>> {
    let mut plates: Vec<Option<PlateConfig>> = vec![None; 4];
    for (key, p) in &description.plates {
        match key.parse::<PlateId>() {
            Ok(id) => plates[id.index()] = Some(p.clone()),
            Err(e) => f.bad(format!("plates.{key}"), e),
        }
    }
    for id in PlateId::ALL {
        let Some(p) = &plates[id.index()] else {
            f.bad(
                format!("plates.{}", id.key()),
                "is missing: the tester has four side plates (x_minus, x_plus, y_minus, y_plus)"
                    .into(),
            );
            continue;
        };
        plate(f, id, p);
    }
    plates
}

fn plate(f: &mut Findings, id: PlateId, p: &PlateConfig) {
    let k = |field: &str| format!("plates.{}.{field}", id.key());
    for (field, v) in [
        ("travel_min_m", p.travel_min_m.value),
        ("travel_max_m", p.travel_max_m.value),
        ("home_m", p.home_m.value),
    ] {
        if !v.is_finite() {
            f.bad(k(field), format!("= {v} is not a finite number"));
        }
    }
    f.positive(k("max_speed_m_per_s"), p.max_speed_m_per_s.value);
    f.positive(
        k("max_acceleration_m_per_s2"),
        p.max_acceleration_m_per_s2.value,
    );
    if p.travel_min_m.value >= p.travel_max_m.value {
        f.bad(
            k("travel_min_m"),
            format!(
                "= {} m must be below travel_max_m = {} m",
                p.travel_min_m.value, p.travel_max_m.value
            ),
        );
    }
    if p.home_m.value < p.travel_min_m.value || p.home_m.value > p.travel_max_m.value {
        f.bad(
            k("home_m"),
            format!(
                "= {} m is outside the plate's travel [{}, {}] m",
                p.home_m.value, p.travel_min_m.value, p.travel_max_m.value
            ),
        );
    }
    if p.drive.trim().is_empty() {
        f.bad(
            k("drive"),
            "is empty: name the drive that moves this plate".into(),
        );
    }
}

/// The home box must itself be a legal box.
fn home_box(f: &mut Findings, description: &RigDescription, plates: &[Option<PlateConfig>]) {
    let g = &description.geometry;
    let (dmin, dmax) = (
        g.min_opposite_distance_m.value,
        g.max_opposite_distance_m.value,
    );
    if let [Some(xm), Some(xp), Some(ym), Some(yp)] = plates {
        for (axis, lo, hi) in [("x", xm, xp), ("y", ym, yp)] {
            let l = hi.home_m.value - lo.home_m.value;
            if l < dmin - 1e-12 || l > dmax + 1e-12 {
                f.bad(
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
}

/// Load cells: LC1 in the bottom, LC2 on an x plate, LC3 on a y plate; in
/// [`LoadCellId::ALL`] order.
fn load_cells(
    f: &mut Findings,
    description: &RigDescription,
) -> Vec<Option<(LoadCellConfig, LoadCellLocation)>> {
    let mut cells: Vec<Option<(LoadCellConfig, LoadCellLocation)>> = vec![None; 3];
    for (key, c) in &description.load_cells {
        let Some(id) = LoadCellId::ALL.into_iter().find(|id| id.key() == key) else {
            f.bad(
                format!("load_cells.{key}"),
                "is not a load cell of the tester: expected lc1, lc2 and lc3".into(),
            );
            continue;
        };
        let Some(location) = parse_location(&c.location) else {
            f.bad(
                format!("load_cells.{key}.location"),
                format!(
                    "= \"{}\" is not a place: expected bottom, x_minus, x_plus, y_minus or y_plus",
                    c.location
                ),
            );
            continue;
        };
        load_cell(f, key, id, location, c);
        cells[id.index()] = Some((c.clone(), location));
    }
    for id in LoadCellId::ALL {
        if cells[id.index()].is_none() && !description.load_cells.contains_key(id.key()) {
            f.bad(
                format!("load_cells.{}", id.key()),
                "is missing: the tester has three five-component load cells (lc1 bottom, lc2 on an x plate, lc3 on a y plate)".into(),
            );
        }
    }
    cells
}

fn load_cell(
    f: &mut Findings,
    key: &str,
    id: LoadCellId,
    location: LoadCellLocation,
    c: &LoadCellConfig,
) {
    let ok = match (id, location) {
        (LoadCellId::Lc1, LoadCellLocation::Bottom) => true,
        (LoadCellId::Lc2, LoadCellLocation::Plate(p)) => p.axis() == BoxAxis::X,
        (LoadCellId::Lc3, LoadCellLocation::Plate(p)) => p.axis() == BoxAxis::Y,
        _ => false,
    };
    if !ok {
        f.bad(
            format!("load_cells.{key}.location"),
            format!(
                "= \"{}\" is wrong for {key}: LC1 is in the bottom plate, LC2 on an x plate, LC3 on a y plate",
                c.location
            ),
        );
    }
    let k = |field: &str| format!("load_cells.{key}.{field}");
    f.positive(k("max_normal_force_n"), c.max_normal_force_n.value);
    f.positive(k("max_shear_force_n"), c.max_shear_force_n.value);
    f.positive(k("max_moment_nm"), c.max_moment_nm.value);
    if let Err(e) = c.calibration.validate() {
        let field = match &e {
            crate::calibration::CalibrationError::NotFinite { field } => *field,
            crate::calibration::CalibrationError::Singular { .. } => "matrix",
            crate::calibration::CalibrationError::EmptyValidity { .. } => "valid_from",
        };
        f.bad(
            k(&format!("calibration.{field}")),
            format!("(calibration {}) {e}", c.calibration.id),
        );
    }
    let today = chrono::Utc::now().date_naive();
    if !c.calibration.is_valid_on(today) {
        f.warnings.push(Problem {
            key: k("calibration"),
            message: format!(
                "calibration {} is valid from {} to {}, not today ({today})",
                c.calibration.id, c.calibration.valid_from, c.calibration.valid_until
            ),
        });
    }
}

fn control(f: &mut Findings, description: &RigDescription) {
    let rate = description.control.control_rate_hz;
    if !(rate.is_finite() && (1.0..=10_000.0).contains(&rate)) {
        f.bad(
            "control.control_rate_hz",
            format!("= {rate} Hz is outside the supported range [1, 10000] Hz"),
        );
    }
    let pid = &description.control.stress_pid;
    f.positive("control.stress_pid.kp_per_s", pid.kp_per_s);
    f.positive(
        "control.stress_pid.max_strain_rate_per_s",
        pid.max_strain_rate_per_s,
    );
    f.positive("control.stress_pid.stress_floor_pa", pid.stress_floor_pa);
    f.non_negative("control.stress_pid.ki_per_s2", pid.ki_per_s2);
    f.non_negative("control.stress_pid.kd", pid.kd);
    let sup = &description.control.supervisor;
    if !(sup.max_sample_gap_s.is_finite() && sup.max_sample_gap_s >= 0.0) {
        f.bad(
            "control.supervisor.max_sample_gap_s",
            format!(
                "= {} s must be a finite number ≥ 0 (0 disables the check)",
                sup.max_sample_gap_s
            ),
        );
    } else if sup.max_sample_gap_s > 0.0 && sup.max_sample_gap_s < 2.0 / rate {
        f.bad(
            "control.supervisor.max_sample_gap_s",
            format!(
                "= {} s is shorter than two control periods ({:.4} s): every sample would trip it",
                sup.max_sample_gap_s,
                2.0 / rate
            ),
        );
    }
}

/// The simulators' own settings (the analytic powder of the kinematic simulator).
fn simulators(f: &mut Findings, description: &RigDescription) {
    let sim = &description.sim;
    f.non_negative("sim.position_noise_m", sim.position_noise_m);
    f.non_negative("sim.raw_noise", sim.raw_noise);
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
        f.positive(key, v);
    }
    if pw.recompression_index >= pw.compression_index {
        f.bad(
            "sim.powder.recompression_index",
            "must be smaller than compression_index (reloading is stiffer than first loading)"
                .into(),
        );
    }
    if pw.lateral_stress_ratio > 1.0 {
        f.bad(
            "sim.powder.lateral_stress_ratio",
            "must be at most 1".into(),
        );
    }
}
