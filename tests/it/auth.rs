//! Access control on every state-changing route, for every role: e-stop for anyone; moving
//! needs an operator holding control; deleting needs an admin. Plus the control lease.

use axum::http::StatusCode;

use crate::common::{self, ADMIN, OPERATOR, OPERATOR2, VIEWER};

async fn status(
    state: &biax::api::AppState,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: &str,
) -> (StatusCode, String) {
    common::oneshot(state, method, uri, token, body).await
}

#[derive(Clone, Copy, PartialEq)]
enum Need {
    Anyone,
    Viewer,
    Operator,
    Admin,
}

#[tokio::test]
async fn every_state_changing_route_checks_the_role() {
    let d = common::start("auth-roles").await;
    let proto = common::short_protocol(0.5);
    let jog = r#"{"plate":"x_plus","velocity_m_per_s":-0.001,"duration_s":0.1}"#;
    let routes: Vec<(&str, &str, &str, Need)> = vec![
        ("POST", "/api/v1/rig/estop", "", Need::Anyone),
        ("POST", "/api/v1/rig/reset", "", Need::Operator),
        ("POST", "/api/v1/rig/jog", jog, Need::Operator),
        ("POST", "/api/v1/rig/stop", "", Need::Operator),
        ("POST", "/api/v1/rig/tare", "", Need::Operator),
        ("POST", "/api/v1/rig/control", "", Need::Operator),
        ("DELETE", "/api/v1/rig/control", "", Need::Operator),
        ("POST", "/api/v1/runs", &proto, Need::Operator),
        ("POST", "/api/v1/runs/1/pause", "", Need::Operator),
        ("POST", "/api/v1/runs/1/resume", "", Need::Operator),
        ("POST", "/api/v1/runs/1/abort", "", Need::Operator),
        ("DELETE", "/api/v1/runs/1", "", Need::Admin),
        ("POST", "/api/v1/protocols?name=p1", &proto, Need::Operator),
        ("POST", "/api/v1/protocols/validate", &proto, Need::Viewer),
        ("POST", "/api/v1/protocols/dry-run", &proto, Need::Viewer),
        ("GET", "/api/v1/audit", "", Need::Admin),
        ("GET", "/api/v1/rig", "", Need::Viewer),
        ("GET", "/api/v1/runs", "", Need::Viewer),
    ];
    for (method, uri, body, need) in routes {
        for (token, role) in [
            (None, 0),
            (Some(VIEWER), 1),
            (Some(OPERATOR), 2),
            (Some(ADMIN), 3),
        ] {
            let (s, b) = status(&d.state, method, uri, token, body).await;
            let required = match need {
                Need::Anyone => 0,
                Need::Viewer => 1,
                Need::Operator => 2,
                Need::Admin => 3,
            };
            let ctx = format!("{method} {uri} with {token:?}: {s} {b}");
            if role < required {
                let want = if token.is_none() {
                    StatusCode::UNAUTHORIZED
                } else {
                    StatusCode::FORBIDDEN
                };
                assert_eq!(s, want, "{ctx}");
                assert!(b.contains("\"error\""), "{ctx}");
            } else {
                assert!(
                    s != StatusCode::UNAUTHORIZED && s != StatusCode::FORBIDDEN,
                    "{ctx}"
                );
            }
        }
    }
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn only_the_control_holder_may_move_and_others_get_409_naming_them() {
    let d = common::start("auth-lease").await;
    let st = &d.state;
    let jog = r#"{"plate":"x_plus","velocity_m_per_s":-0.001,"duration_s":0.1}"#;
    // Nobody holds control: moving is refused with a hint.
    let (s, b) = status(st, "POST", "/api/v1/rig/jog", Some(OPERATOR), jog).await;
    assert_eq!(s, StatusCode::CONFLICT, "{b}");
    assert!(b.contains("take control first"), "{b}");
    let (s, _) = status(
        st,
        "POST",
        "/api/v1/rig/control",
        Some(OPERATOR),
        r#"{"ttl_s": 60}"#,
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    let (s, b) = status(st, "POST", "/api/v1/rig/control", Some(OPERATOR2), "").await;
    assert_eq!(s, StatusCode::CONFLICT);
    assert!(b.contains("control is held by olga"), "{b}");
    let (s, b) = status(st, "POST", "/api/v1/rig/jog", Some(OPERATOR2), jog).await;
    assert_eq!(s, StatusCode::CONFLICT);
    assert!(b.contains("held by olga"), "{b}");
    let (s, b) = status(st, "POST", "/api/v1/rig/jog", Some(OPERATOR), jog).await;
    assert_eq!(s, StatusCode::OK, "{b}");
    // An out-of-range jog is refused with the field.
    let (s, b) = status(
        st,
        "POST",
        "/api/v1/rig/jog",
        Some(OPERATOR),
        r#"{"plate":"x_plus","velocity_m_per_s":-0.01,"duration_s":0.1}"#,
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{b}");
    assert!(b.contains("velocity_m_per_s"), "{b}");
    // Release; the other operator can take it.
    let (s, _) = status(st, "DELETE", "/api/v1/rig/control", Some(OPERATOR2), "").await;
    assert_eq!(
        s,
        StatusCode::CONFLICT,
        "only the holder or an admin releases"
    );
    let (s, _) = status(st, "DELETE", "/api/v1/rig/control", Some(OPERATOR), "").await;
    assert_eq!(s, StatusCode::OK);
    let (s, _) = status(st, "POST", "/api/v1/rig/control", Some(OPERATOR2), "").await;
    assert_eq!(s, StatusCode::OK);
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn state_changes_are_in_the_audit_log() {
    let d = common::start("auth-audit").await;
    let st = &d.state;
    status(st, "POST", "/api/v1/rig/control", Some(OPERATOR), "").await;
    status(st, "POST", "/api/v1/rig/control", Some(OPERATOR2), "").await;
    status(st, "POST", "/api/v1/rig/estop", None, "").await;
    // The audit rows are written off the request path: give them a moment.
    let mut found = false;
    for _ in 0..50 {
        let (s, b) = status(st, "GET", "/api/v1/audit?limit=50", Some(ADMIN), "").await;
        assert_eq!(s, StatusCode::OK);
        if b.contains("\"who\":\"olga\"")
            && b.contains("\"who\":\"otto\"")
            && b.contains("anonymous")
            && b.contains("refused: 409")
        {
            found = true;
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert!(found, "audit entries missing");
    d.shutdown().await.unwrap();
}
