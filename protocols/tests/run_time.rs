//! Every step ends within a documented time (issue 15, defect 9): no time value, and no
//! protocol as a whole, may be longer than the longest run (MAX_RUN_TIME_S).

mod common;

use common::errors::assert_error;

#[test]
fn a_stop_time_beyond_the_longest_run_is_refused() {
    let json = common::with_steps(
        r#"[ { "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.001 } }, "until": { "time_s": 1e308 } } ]"#,
    );
    assert_error(&json, "steps[0].until.time_s", "longest run");
    let json = common::with_steps(r#"[ { "hold": { "duration_s": 1e308 } } ]"#);
    assert_error(&json, "steps[0].hold.duration_s", "longest run");
}

#[test]
fn a_protocol_longer_than_the_longest_run_is_refused() {
    let json = common::with_steps(
        r#"[ { "repeat": { "times": 1000, "steps": [ { "hold": { "duration_s": 1000.0 } } ] } } ]"#,
    );
    assert_error(&json, "steps[0].repeat.times", "longest run");
}

#[test]
fn a_crawling_move_is_refused() {
    let json = common::with_steps(
        r#"[ { "move": { "positions_m": { "x_plus": 0.03 }, "speed_m_per_s": 1e-300 } } ]"#,
    );
    assert_error(&json, "steps[0].move.speed_m_per_s", "longest run");
}
