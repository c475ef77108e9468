//! Targets, stop positions and path points are checked against the box (issue 15, defect 9),
//! not only against each plate's travel: opposite plates stay 70–130 mm apart on the shipped rig.

mod common;

use common::errors::assert_error;

#[test]
fn a_move_to_a_60_mm_box_is_refused() {
    let json = common::with_steps(
        r#"[ { "move": { "positions_m": { "x_minus": -0.03, "x_plus": 0.03 }, "speed_m_per_s": 0.001 } } ]"#,
    );
    assert_error(
        &json,
        "steps[0].move.positions_m.x_plus",
        "60.0 mm box along x",
    );
}

#[test]
fn a_move_that_closes_on_an_earlier_move_is_refused() {
    let json = common::with_steps(
        r#"[ { "move": { "positions_m": { "x_minus": -0.005 }, "speed_m_per_s": 0.001 } },
             { "move": { "positions_m": { "x_plus": 0.03 }, "speed_m_per_s": 0.001 } } ]"#,
    );
    assert_error(
        &json,
        "steps[1].move.positions_m.x_plus",
        "35.0 mm box along x",
    );
}

#[test]
fn an_approach_to_a_40_mm_box_is_refused() {
    let json = common::with_steps(
        r#"[ { "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.001,
               "positions_m": { "x_minus": -0.02, "x_plus": 0.02 } } } ]"#,
    );
    assert_error(
        &json,
        "steps[0].approach.positions_m.x_plus",
        "40.0 mm box along x",
    );
}

#[test]
fn a_stop_position_that_makes_a_20_mm_box_is_refused() {
    // Symmetric compaction from home: both plates close about the centre, so x_plus at 10 mm
    // means x_minus at −10 mm.
    let json = common::with_steps(
        r#"[ { "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.001 } },
               "until": { "position_m": { "plate": "x_plus", "value_m": 0.01 } } } ]"#,
    );
    assert_error(
        &json,
        "steps[0].until.position_m.value_m",
        "20.0 mm box along x",
    );
}

#[test]
fn a_path_that_opens_the_box_beyond_its_largest_size_is_refused() {
    // From home the box is already 130 mm wide: −10 % strain would open it to 143.7 mm.
    let json = common::with_steps(
        r#"[ { "path": { "points": [
            { "time_s": 0.0, "x": { "strain": 0.0 }, "y": { "strain": 0.0 } },
            { "time_s": 10.0, "x": { "strain": -0.1 }, "y": { "strain": 0.0 } } ] } } ]"#,
    );
    assert_error(
        &json,
        "steps[0].path.points[1].x.strain",
        "143.7 mm box along x",
    );
}

#[test]
fn legal_boxes_are_still_accepted() {
    common::plan(&common::with_steps(
        r#"[ { "move": { "positions_m": { "x_plus": 0.005 }, "speed_m_per_s": 0.001 } },
             { "move": { "positions_m": { "x_minus": -0.035, "x_plus": 0.035 }, "speed_m_per_s": 0.001 } },
             { "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.001 } },
               "until": { "stress_pa": 1000.0 } },
             { "move": { "positions_m": { "x_plus": 0.065 }, "speed_m_per_s": 0.001 } },
             { "repeat": { "times": 3, "steps": [
               { "move": { "positions_m": { "y_minus": -0.04 }, "speed_m_per_s": 0.002 } },
               { "move": { "positions_m": { "y_minus": -0.065 }, "speed_m_per_s": 0.002 } } ] } } ]"#,
    ));
}

#[test]
fn a_one_sided_stop_position_is_checked_against_the_plate_that_stays() {
    let json = common::with_steps(
        r#"[ { "move": { "positions_m": { "x_minus": -0.03 }, "speed_m_per_s": 0.001 } },
             { "compact": { "axis": "x", "sides": { "kind": "one_sided", "plate": "x_plus" },
                            "drive": { "mode": "velocity", "speed_m_per_s": 0.001 } },
               "until": { "position_m": { "plate": "x_plus", "value_m": 0.02 } } } ]"#,
    );
    assert_error(
        &json,
        "steps[1].until.position_m.value_m",
        "with x_minus at -0.03 m makes a 50.0 mm box along x",
    );
}

#[test]
fn a_problem_inside_a_repeat_is_reported_once() {
    let json = common::with_steps(
        r#"[ { "repeat": { "times": 3, "steps": [
               { "move": { "positions_m": { "x_minus": -0.005 }, "speed_m_per_s": 0.001 } },
               { "move": { "positions_m": { "x_plus": 0.03 }, "speed_m_per_s": 0.001 } } ] } } ]"#,
    );
    let e = common::errors::errors(&json);
    assert_eq!(e.0.len(), 1, "{e}");
    assert_eq!(
        e.0[0].path,
        "steps[0].repeat.steps[1].move.positions_m.x_plus"
    );
}
