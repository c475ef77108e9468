//! The document's shape (issue 15, defect 9): duplicate keys are refused at every level, and an
//! array where the language has an object is refused with its path, the document included.

mod common;

use common::errors::{assert_error, errors};

fn hold() -> String {
    common::with_steps(r#"[ { "hold": { "duration_s": 1.0 } } ]"#)
}

#[test]
fn a_duplicate_plate_in_positions_is_refused() {
    let json = common::with_steps(
        r#"[ { "move": { "positions_m": { "x_plus": 0.06, "x_plus": 0.01 }, "speed_m_per_s": 0.001 } } ]"#,
    );
    assert_error(&json, "steps[0].move.positions_m.x_plus", "duplicate key");
}

#[test]
fn duplicate_keys_are_refused_at_every_level() {
    let json = hold().replace("\"name\": \"test\"", "\"name\": \"a\", \"name\": \"b\"");
    assert_error(&json, "metadata.name", "duplicate key");
    let json = hold().replace(
        "\"duration_s\": 1.0",
        "\"duration_s\": 1.0, \"duration_s\": 2.0",
    );
    assert_error(&json, "steps[0].hold.duration_s", "duplicate key");
    let json = hold().replace(
        "\"kind\": \"none\"",
        "\"kind\": \"none\", \"kind\": \"stress\"",
    );
    assert_error(
        &json,
        "specimen.preparation.precompaction_z.kind",
        "duplicate key",
    );
    let json = hold().replacen('{', "{ \"steps\": [],", 1);
    assert_error(&json, "steps", "duplicate key");
}

#[test]
fn a_positional_protocol_is_refused() {
    let json = r#"[ { "name": "t" }, { "powder": "p" }, [] ]"#;
    assert_error(json, "(document)", "must be a JSON object");
}

#[test]
fn a_protocol_inside_an_array_is_refused_by_name() {
    let json = format!("[ {} ]", hold());
    let e = errors(&json);
    assert_eq!(e.0.len(), 1, "{e}");
    assert_eq!(e.0[0].path, "(document)", "{e}");
    assert!(e.0[0].message.contains("must be a JSON object"), "{e}");
    assert!(!e.to_string().contains("unknown field"), "{e}");
    assert_error("\"a protocol\"", "(document)", "must be a JSON object");
}

#[test]
fn a_struct_given_as_an_array_is_refused_with_its_path() {
    let json = hold().replace(
        "{ \"mesh_m\": 0.0005, \"method\": \"by hand\" }",
        "[ 0.0005, \"by hand\" ]",
    );
    assert_error(
        &json,
        "specimen.preparation.sieving",
        "must be a JSON object",
    );
    let json = hold().replace("{ \"kind\": \"none\" }", "[ \"none\" ]");
    assert_error(
        &json,
        "specimen.preparation.precompaction_z",
        "must be a JSON object",
    );
    let json = common::with_steps(r#"[ { "move": [ { "x_plus": 0.05 }, 0.001 ] } ]"#);
    assert_error(&json, "steps[0].move", "must be a JSON object");
    let json = common::with_steps(r#"[ [ null, null, null, { "duration_s": 1.0 } ] ]"#);
    assert_error(&json, "steps[0]", "must be a JSON object");
}
