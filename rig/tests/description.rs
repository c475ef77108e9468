//! Rig description files: the default passes, and one test per class of bad file, each checking
//! that the message names the key and says why.

mod common;

use biax_rig::ValidRig;
use biax_rig::description::{BRAUNSCHWEIG_TOML, DescriptionError};

fn reject(text: &str) -> DescriptionError {
    match ValidRig::from_toml(text, "test.toml") {
        Ok(_) => panic!("accepted a bad description"),
        Err(e) => e,
    }
}

fn assert_names(err: &DescriptionError, key: &str, why: &str) {
    let text = err.to_string();
    assert!(
        err.problems
            .iter()
            .any(|p| p.key == key && p.message.contains(why)),
        "expected a problem at `{key}` saying `{why}`, got:\n{text}"
    );
}

#[test]
fn default_file_on_disk_is_valid_and_matches_the_built_in() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../hardware/braunschweig.toml");
    let rig = ValidRig::from_file(&path).unwrap();
    assert_eq!(rig.description, ValidRig::braunschweig().description);
    assert!(rig.warnings.is_empty(), "{:?}", rig.warnings);
}

#[test]
fn a_60_mm_minimum_distance_is_rejected() {
    let err = reject(&common::edited(
        "min_opposite_distance_m = { value = 0.070,",
        "min_opposite_distance_m = { value = 0.060,",
    ));
    assert_names(
        &err,
        "geometry.min_opposite_distance_m",
        "60.0 mm is outside the tester's mechanical range [70, 130] mm",
    );
}

#[test]
fn a_missing_load_cell_is_rejected() {
    let start = BRAUNSCHWEIG_TOML.find("[load_cells.lc3]").unwrap();
    let end = BRAUNSCHWEIG_TOML.find("[control]").unwrap();
    let text = format!(
        "{}{}",
        &BRAUNSCHWEIG_TOML[..start],
        &BRAUNSCHWEIG_TOML[end..]
    );
    let err = reject(&text);
    assert_names(&err, "load_cells.lc3", "is missing");
}

#[test]
fn a_non_invertible_calibration_matrix_is_rejected() {
    // Make LC2's fifth row a copy of its fourth: rank 4.
    let err = reject(&common::edited(
        "  [0.0, 0.0, 0.0, 0.3, 20.0],",
        "  [0.0, 0.0, 0.0, 20.0, 0.2],",
    ));
    assert_names(
        &err,
        "load_cells.lc2.calibration.matrix",
        "not invertible (rank 4 of 5",
    );
    assert!(err.to_string().contains("LC2-crosstalk-assumed"));
}

#[test]
fn an_unknown_key_is_rejected_with_its_line() {
    let err = reject(&common::edited("[control]\n", "[control]\nloop_hz = 5\n"));
    let text = err.to_string();
    assert!(text.contains("unknown field `loop_hz`"), "{text}");
    assert!(err.problems[0].key.starts_with("(line "), "{text}");
}

#[test]
fn a_value_without_provenance_is_rejected() {
    let err = reject(&common::edited(
        "lz_m = { value = 0.0365, provenance = \"paper\", note = \"bottom and top plates fixed 36.5 mm apart\" }",
        "lz_m = 0.0365",
    ));
    assert!(err.to_string().contains("invalid type"), "{err}");
}

#[test]
fn a_missing_plate_is_rejected() {
    let start = BRAUNSCHWEIG_TOML.find("[plates.y_plus]").unwrap();
    let end = BRAUNSCHWEIG_TOML.find("# Three five-component").unwrap();
    let text = format!(
        "{}{}",
        &BRAUNSCHWEIG_TOML[..start],
        &BRAUNSCHWEIG_TOML[end..]
    );
    let err = reject(&text);
    assert_names(&err, "plates.y_plus", "is missing");
}

#[test]
fn a_load_cell_in_the_wrong_place_is_rejected() {
    let err = reject(&common::edited(
        "location = \"x_plus\"",
        "location = \"y_minus\"",
    ));
    assert_names(&err, "load_cells.lc2.location", "LC2 on an x plate");
    let err = reject(&common::edited(
        "location = \"x_plus\"",
        "location = \"roof\"",
    ));
    assert_names(&err, "load_cells.lc2.location", "is not a place");
}

#[test]
fn inconsistent_travel_and_home_are_rejected() {
    let err = reject(&common::edited(
        "travel_min_m = { value = 0.005, provenance = \"assumed\" }",
        "travel_min_m = { value = 0.070, provenance = \"assumed\" }",
    ));
    assert_names(
        &err,
        "plates.x_plus.travel_min_m",
        "must be below travel_max_m",
    );
    assert_names(&err, "plates.x_plus.home_m", "outside the plate's travel");
}

#[test]
fn non_positive_limits_are_rejected() {
    let err = reject(&common::edited(
        "max_speed_m_per_s = { value = 0.002, provenance = \"assumed\", note = \"2 mm/s; drive unknown\" }",
        "max_speed_m_per_s = { value = -1.0, provenance = \"assumed\" }",
    ));
    assert_names(
        &err,
        "plates.x_minus.max_speed_m_per_s",
        "greater than zero",
    );
    let err = reject(&common::edited(
        "max_normal_force_n = { value = 5000.0, provenance = \"assumed\" }",
        "max_normal_force_n = { value = 0.0, provenance = \"assumed\" }",
    ));
    assert_names(
        &err,
        "load_cells.lc1.max_normal_force_n",
        "greater than zero",
    );
}

#[test]
fn a_control_rate_out_of_range_is_rejected() {
    let err = reject(&common::edited(
        "control_rate_hz = 100.0",
        "control_rate_hz = 50000.0",
    ));
    assert_names(
        &err,
        "control.control_rate_hz",
        "outside the supported range",
    );
}

#[test]
fn an_empty_calibration_validity_is_rejected_and_an_expired_one_warned() {
    let err = reject(&common::edited(
        "id = \"LC1-identity-assumed\"\nvalid_from = \"2026-01-01\"",
        "id = \"LC1-identity-assumed\"\nvalid_from = \"2031-01-01\"",
    ));
    assert_names(
        &err,
        "load_cells.lc1.calibration.valid_from",
        "is after valid_until",
    );
    let text = common::edited(
        "id = \"LC1-identity-assumed\"\nvalid_from = \"2026-01-01\"\nvalid_until = \"2030-12-31\"",
        "id = \"LC1-identity-assumed\"\nvalid_from = \"2001-01-01\"\nvalid_until = \"2002-12-31\"",
    );
    let rig = ValidRig::from_toml(&text, "old.toml").unwrap();
    assert!(
        rig.warnings
            .iter()
            .any(|w| w.key == "load_cells.lc1.calibration"),
        "{:?}",
        rig.warnings
    );
}

#[test]
fn several_problems_are_reported_together() {
    let text = common::edited(
        "min_opposite_distance_m = { value = 0.070,",
        "min_opposite_distance_m = { value = 0.060,",
    )
    .replace("control_rate_hz = 100.0", "control_rate_hz = 0.0");
    let err = reject(&text);
    assert!(err.problems.len() >= 2, "{err}");
    assert!(
        err.to_string()
            .starts_with("rig description test.toml is invalid")
    );
}

#[test]
fn a_syntax_error_names_the_line() {
    let err = reject("[rig\nname = 1");
    assert!(err.problems[0].key.contains("line 1"), "{err}");
}
