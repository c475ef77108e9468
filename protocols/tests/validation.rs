//! Protocol validation: one test per class of error, each checking the path and the message.

mod common;

use biax_protocols::plan::{RigContext, ValidationErrors, parse_and_validate};

fn errors(json: &str) -> ValidationErrors {
    match parse_and_validate(json, &RigContext::from_rig(&common::rig())) {
        Ok(_) => panic!("accepted an invalid protocol"),
        Err(e) => e,
    }
}

fn assert_error(json: &str, path: &str, contains: &str) {
    let e = errors(json);
    assert!(
        e.0.iter()
            .any(|x| x.path == path && x.message.contains(contains)),
        "expected `{path}` with `{contains}`, got:\n{e}"
    );
}

fn compact(drive: &str, until: &str) -> String {
    common::with_steps(&format!(
        r#"[{{ "compact": {{ "axis": "x", "drive": {drive} }}, "until": {until} }}]"#
    ))
}

#[test]
fn the_examples_validate() {
    for name in [
        "uniaxial_x.json",
        "uniaxial_x_precompacted_z.json",
        "stress_steps_with_holds.json",
        "volume_preserving_shear.json",
    ] {
        common::plan(&common::example(name));
    }
}

#[test]
fn a_target_stress_beyond_the_load_cell_range_names_step_field_and_limit() {
    let json = common::with_steps(
        r#"[ { "hold": { "duration_s": 1.0 } }, { "hold": { "duration_s": 1.0 } },
             { "compact": { "axis": "x", "drive": { "mode": "stress_ramp", "rate_pa_per_s": 100.0, "target_stress_pa": 2.5e6 } } } ]"#,
    );
    let e = errors(&json);
    let text = e.to_string();
    assert!(
        text.contains("steps[2].compact.drive.target_stress_pa = 2.500e6 Pa exceeds the x load cell range 4.215e5 Pa"),
        "{text}"
    );
}

#[test]
fn unknown_fields_are_rejected_with_their_path() {
    let json = common::with_steps(r#"[ { "hold": { "duration_s": 1.0, "durration_s": 2.0 } } ]"#);
    let e = errors(&json);
    assert_eq!(e.0[0].path, "steps[0].hold.durration_s");
    assert!(
        e.0[0].message.contains("unknown field `durration_s`"),
        "{e}"
    );
    let json =
        common::with_steps("[]").replace("\"metadata\": {", "\"metadata\": { \"colour\": \"red\",");
    assert!(errors(&json).to_string().contains("unknown field `colour`"));
}

#[test]
fn the_specimen_and_its_history_are_required() {
    let json = common::with_steps("[]");
    let start = json.find("\"specimen\"").unwrap();
    let end = json.find("\"steps\"").unwrap();
    let without = format!("{}{}", &json[..start], &json[end..]);
    assert!(
        errors(&without)
            .to_string()
            .contains("missing field `specimen`")
    );
    let no_prep = json.replace("\"precompaction_z\": { \"kind\": \"none\" },", "");
    assert!(
        errors(&no_prep)
            .to_string()
            .contains("missing field `precompaction_z`")
    );
}

#[test]
fn bad_specimen_values_are_named() {
    let json = common::with_steps(r#"[ { "hold": { "duration_s": 1.0 } } ]"#);
    assert_error(
        &json.replace("\"mass_kg\": 1.35", "\"mass_kg\": -1.0"),
        "specimen.mass_kg",
        "greater than zero",
    );
    assert_error(
        &json.replace("1.94e-6", "2.0"),
        "specimen.median_diameter_m",
        "is it in metres",
    );
    assert_error(
        &json.replace("\"mass_kg\": 1.35", "\"mass_kg\": 9.0"),
        "specimen.mass_kg",
        "does not fit the largest box",
    );
    assert_error(
        &json.replace("\"powder\": \"carbonyl iron\"", "\"powder\": \" \""),
        "specimen.powder",
        "is empty",
    );
}

#[test]
fn a_step_needs_exactly_one_action() {
    let json = common::with_steps(r#"[ { "label": "nothing" } ]"#);
    assert_error(&json, "steps[0]", "found none");
    let json = common::with_steps(
        r#"[ { "hold": { "duration_s": 1.0 }, "unload": { "axis": "x", "rate_pa_per_s": 10.0, "to_stress_pa": 0.0 } } ]"#,
    );
    assert_error(&json, "steps[0]", "found hold, unload");
}

#[test]
fn speeds_beyond_the_plate_limits_are_rejected() {
    let json = common::with_steps(
        r#"[ { "move": { "positions_m": { "x_plus": 0.05 }, "speed_m_per_s": 0.01 } } ]"#,
    );
    assert_error(
        &json,
        "steps[0].move.speed_m_per_s",
        "exceeds plate x_plus's speed limit 0.002 m/s",
    );
    assert_error(
        &compact(
            r#"{ "mode": "velocity", "speed_m_per_s": 0.005 }"#,
            r#"{ "time_s": 10.0 }"#,
        ),
        "steps[0].compact.drive.speed_m_per_s",
        "exceeds the closing speed the plates allow, 0.004 m/s",
    );
    assert_error(
        &compact(
            r#"{ "mode": "strain_rate", "rate_per_s": 0.1 }"#,
            r#"{ "time_s": 10.0 }"#,
        ),
        "steps[0].compact.drive.rate_per_s",
        "more than the plates allow",
    );
}

#[test]
fn positions_outside_the_travel_are_rejected() {
    let json = common::with_steps(
        r#"[ { "move": { "positions_m": { "y_minus": 0.01 }, "speed_m_per_s": 0.001 } } ]"#,
    );
    assert_error(
        &json,
        "steps[0].move.positions_m.y_minus",
        "outside plate y_minus's travel [-0.065, -0.005] m",
    );
}

#[test]
fn constant_rate_compaction_needs_a_stop_condition() {
    assert_error(
        &compact(r#"{ "mode": "velocity", "speed_m_per_s": 0.001 }"#, "{}"),
        "steps[0].compact.drive",
        "needs a stop condition",
    );
}

#[test]
fn unreachable_stop_conditions_are_rejected() {
    assert_error(
        &compact(
            r#"{ "mode": "velocity", "speed_m_per_s": 0.001 }"#,
            r#"{ "void_ratio": 0.01 }"#,
        ),
        "steps[0].until.void_ratio",
        "cannot be reached with this specimen",
    );
    assert_error(
        &compact(
            r#"{ "mode": "velocity", "speed_m_per_s": 0.001 }"#,
            r#"{ "strain": 0.9 }"#,
        ),
        "steps[0].until.strain",
        "outside the strains the box can reach",
    );
    assert_error(
        &compact(
            r#"{ "mode": "velocity", "speed_m_per_s": 0.001 }"#,
            r#"{ "peak_drop_pct": 150 }"#,
        ),
        "steps[0].until.peak_drop_pct",
        "between 0 and 100",
    );
}

#[test]
fn bad_numbers_are_rejected() {
    let json = common::with_steps(r#"[ { "hold": { "duration_s": 0.0 } } ]"#);
    assert_error(&json, "steps[0].hold.duration_s", "greater than zero");
    let json =
        common::with_steps(r#"[ { "hold": { "duration_s": 1.0 }, "sample_rate_hz": 1000.0 } ]"#);
    assert_error(&json, "steps[0].sample_rate_hz", "the control rate");
    let json = common::with_steps(
        r#"[ { "unload": { "axis": "x", "rate_pa_per_s": -5.0, "to_stress_pa": 0.0 } } ]"#,
    );
    assert_error(&json, "steps[0].unload.rate_pa_per_s", "greater than zero");
}

#[test]
fn a_one_sided_plate_must_belong_to_the_axis() {
    let json = compact(
        r#"{ "mode": "velocity", "speed_m_per_s": 0.001 }"#,
        r#"{ "time_s": 1.0 }"#,
    )
    .replace(
        "\"axis\": \"x\",",
        "\"axis\": \"x\", \"sides\": { \"kind\": \"one_sided\", \"plate\": \"y_plus\" },",
    );
    assert_error(
        &json,
        "steps[0].compact.sides.plate",
        "does not move the x axis",
    );
}

#[test]
fn paths_must_be_ordered_and_consistent() {
    let json = common::with_steps(
        r#"[ { "path": { "points": [
            { "time_s": 0.0, "x": { "strain": 0.0 }, "y": { "stress_pa": 1000.0 } },
            { "time_s": 0.0, "x": { "stress_pa": 100.0 }, "y": { "stress_pa": 1000.0 } } ] } } ]"#,
    );
    assert_error(
        &json,
        "steps[0].path.points[1].time_s",
        "later than the point before",
    );
    assert_error(
        &json,
        "steps[0].path.points[1].x",
        "switches from strain to stress control",
    );
    let json = common::with_steps(
        r#"[ { "path": { "points": [ { "time_s": 0.0, "x": { "strain": 0.0 }, "y": { "strain": 0.0 } } ] } } ]"#,
    );
    assert_error(&json, "steps[0].path.points", "needs at least 2");
}

#[test]
fn repeats_are_checked_inside_and_expanded() {
    let json = common::with_steps(
        r#"[ { "repeat": { "times": 0, "steps": [ { "hold": { "duration_s": -1.0 } } ] } } ]"#,
    );
    assert_error(&json, "steps[0].repeat.times", "at least 1");
    assert_error(
        &json,
        "steps[0].repeat.steps[0].hold.duration_s",
        "greater than zero",
    );
    let json = common::with_steps(
        r#"[ { "repeat": { "times": 3, "steps": [ { "hold": { "duration_s": 1.0 } }, { "hold": { "duration_s": 2.0 } } ] } } ]"#,
    );
    let plan = common::plan(&json);
    assert_eq!(plan.steps.len(), 6);
    assert_eq!(plan.steps[3].path, "steps[0].repeat.steps[1]");
    assert_eq!(plan.steps[3].passes, vec![(2, 3)]);
}

#[test]
fn approach_needs_a_way_to_stop() {
    let json = common::with_steps(
        r#"[ { "approach": { "plates": ["x_plus"], "speed_m_per_s": 0.001 } } ]"#,
    );
    assert_error(
        &json,
        "steps[0].approach",
        "needs contact_force_n or positions_m",
    );
    let json = common::with_steps(
        r#"[ { "approach": { "plates": ["x_plus", "x_plus"], "speed_m_per_s": 0.001, "contact_force_n": 5000.0 } } ]"#,
    );
    assert_error(&json, "steps[0].approach.plates[1]", "listed twice");
    assert_error(
        &json,
        "steps[0].approach.contact_force_n",
        "exceeds load cell lc2's range 2000 N",
    );
}

#[test]
fn malformed_json_is_reported() {
    let e = errors("{ \"metadata\": ");
    assert!(e.to_string().contains("EOF"), "{e}");
}
