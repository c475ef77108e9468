//! Issue 15 through the daemon: a protocol that would expand to 80 GB is refused by
//! `/protocols/validate` and `POST /runs` before anything is expanded, and the daemon keeps
//! serving; a document with a duplicate key or in an array is a 400 naming the field.

use std::time::{Duration, Instant};

use axum::http::StatusCode;

use crate::common::{self, OPERATOR, VIEWER};

fn huge_repeat() -> String {
    let mut p: serde_json::Value =
        serde_json::from_str(include_str!("../../protocols/examples/uniaxial_x.json")).unwrap();
    let points: Vec<serde_json::Value> = (0..2000)
        .map(|i| serde_json::json!({ "time_s": i as f64, "x": { "strain": 0.0 }, "y": { "strain": 0.0 } }))
        .collect();
    p["steps"] = serde_json::json!([
        { "repeat": { "times": 999999, "steps": [ { "path": { "points": points } } ] } }
    ]);
    p.to_string()
}

async fn send(
    st: &biax::api::AppState,
    method: &str,
    uri: &str,
    token: &str,
    body: &str,
) -> (StatusCode, serde_json::Value) {
    let (s, text) = common::oneshot(st, method, uri, Some(token), body).await;
    (s, serde_json::from_str(&text).unwrap_or_default())
}

#[tokio::test]
async fn a_protocol_too_big_to_expand_is_refused_and_the_daemon_keeps_serving() {
    let d = common::start("protocol-limits-size").await;
    let st = &d.state;
    let body = huge_repeat();
    let (s, v) = send(st, "POST", "/api/v1/rig/control", OPERATOR, "").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let t = Instant::now();
    for (uri, token) in [
        ("/api/v1/protocols/validate", VIEWER),
        ("/api/v1/runs", OPERATOR),
    ] {
        let (s, v) = send(st, "POST", uri, token, &body).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{uri}: {v}");
        assert_eq!(v["error"]["field"], "steps[0].repeat.times", "{v}");
        assert!(
            v["error"]["message"]
                .as_str()
                .unwrap()
                .contains("MAX_EXPANDED_POINTS"),
            "{v}"
        );
    }
    assert!(t.elapsed() < Duration::from_secs(10), "{:?}", t.elapsed());
    let (s, _) = send(st, "GET", "/api/v1/rig", VIEWER, "").await;
    assert_eq!(s, StatusCode::OK);
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn duplicate_keys_and_arrays_are_bad_requests_naming_the_field() {
    let d = common::start("protocol-limits-shape").await;
    let st = &d.state;
    // serde alone took the last of the two (a move to 10 mm, not 60 mm).
    let dup = common::short_protocol(1.0).replace(
        "\"steps\":[",
        "\"steps\":[{\"move\":{\"positions_m\":{\"x_plus\":0.06,\"x_plus\":0.01},\"speed_m_per_s\":0.001}},",
    );
    assert!(dup.contains("\"x_plus\":0.01"), "{dup}");
    let (s, v) = send(st, "POST", "/api/v1/protocols/validate", VIEWER, &dup).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    assert_eq!(
        v["error"]["field"], "steps[0].move.positions_m.x_plus",
        "{v}"
    );
    let wrapped = format!("[{}]", common::short_protocol(1.0));
    let (s, v) = send(st, "POST", "/api/v1/protocols/validate", VIEWER, &wrapped).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    assert_eq!(v["error"]["field"], "(document)", "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("must be a JSON object"),
        "{v}"
    );
    d.shutdown().await.unwrap();
}
