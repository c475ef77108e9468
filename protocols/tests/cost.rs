//! Validation cost is bounded for any input under the body limit (issue 15, defect 2): the
//! expanded size is computed and refused before anything is expanded, nesting and list sizes
//! have named limits, and the report itself is bounded.

mod common;

use std::time::{Duration, Instant};

use common::errors::{assert_error, errors};

fn path_points(n: usize) -> String {
    (0..n)
        .map(|i| {
            format!(
                r#"{{ "time_s": {}.0, "x": {{ "strain": 0.0 }}, "y": {{ "strain": 0.0 }} }}"#,
                i
            )
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// Runs `f` and checks it took less than `limit` (debug build, shared machine: generous).
fn quickly<T>(limit: Duration, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let out = f();
    assert!(t.elapsed() < limit, "took {:?}", t.elapsed());
    out
}

#[test]
fn a_million_repeats_of_a_long_path_are_refused_before_expansion() {
    let json = common::with_steps(&format!(
        r#"[ {{ "repeat": {{ "times": 999999, "steps": [ {{ "path": {{ "points": [ {} ] }} }} ] }} }} ]"#,
        path_points(2000)
    ));
    assert!(json.len() > 100_000 && json.len() < 1 << 20);
    quickly(Duration::from_secs(5), || {
        assert_error(
            &json,
            "steps[0].repeat.times",
            "would expand to 999999 steps and 1999998000 path points",
        )
    });
}

#[test]
fn nested_repeats_multiply() {
    let json = common::with_steps(
        r#"[ { "repeat": { "times": 400, "steps": [
               { "repeat": { "times": 400, "steps": [ { "hold": { "duration_s": 0.01 } } ] } } ] } } ]"#,
    );
    quickly(Duration::from_secs(5), || {
        assert_error(
            &json,
            "steps[0].repeat.times",
            "would expand to 160000 steps",
        )
    });
}

#[test]
fn many_steps_in_sequence_are_bounded_too() {
    let one =
        r#"{ "repeat": { "times": 30000, "steps": [ { "hold": { "duration_s": 0.001 } } ] } }"#;
    let json = common::with_steps(&format!("[ {one}, {one} ]"));
    assert_error(&json, "steps", "would expand to 60000 steps");
}

#[test]
fn deep_json_nesting_is_refused_by_name() {
    let deep = format!("{}{}", "[".repeat(5000), "]".repeat(5000));
    let json = common::with_steps("[]").replace(
        "\"metadata\": { \"name\": \"test\" }",
        &format!("\"metadata\": {{ \"name\": \"test\", \"notes\": {deep} }}"),
    );
    let e = errors(&json);
    assert!(e.0[0].message.contains("nests deeper than"), "{e}");
    assert!(e.0[0].path.starts_with("metadata.notes"), "{e}");
}

#[test]
fn an_approach_lists_at_most_the_four_plates() {
    let plates = vec!["\"x_plus\""; 30_000].join(",");
    let json = common::with_steps(&format!(
        r#"[ {{ "approach": {{ "plates": [ {plates} ], "speed_m_per_s": 0.001, "contact_force_n": 1.0 }} }} ]"#
    ));
    quickly(Duration::from_secs(2), || {
        assert_error(&json, "steps[0].approach.plates", "at most 4")
    });
}

#[test]
fn the_error_report_is_bounded() {
    let bad = vec![r#"{ "hold": { "duration_s": -1.0 } }"#; 5000].join(",");
    let e = errors(&common::with_steps(&format!("[ {bad} ]")));
    assert!(e.0.len() <= 101, "{} errors", e.0.len());
    assert!(e.0.last().unwrap().message.contains("more"), "{e}");
}

#[test]
fn a_document_at_the_body_limit_validates_quickly() {
    // Four nested repeats (each checked twice: first pass and later passes) around a path of
    // about 1 MB: the worst shape for the checker's own cost.
    let mut steps = format!(
        r#"{{ "path": {{ "points": [ {} ] }} }}"#,
        path_points(14_000)
    );
    for _ in 0..4 {
        steps = format!(r#"{{ "repeat": {{ "times": 2, "steps": [ {steps} ] }} }}"#);
    }
    let json = common::with_steps(&format!("[ {steps} ]"));
    assert!(json.len() < 1 << 20, "{} bytes", json.len());
    let plan = quickly(Duration::from_secs(10), || common::plan(&json));
    assert_eq!(plan.steps.len(), 16);
}
