//! Router tests with `oneshot`: the live rig, error envelopes, validation, body limits.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use biax::api::app;
use tower::ServiceExt;

use crate::common::{self, ADMIN, OPERATOR, VIEWER};

async fn send(
    state: &biax::api::AppState,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: &str,
) -> (StatusCode, serde_json::Value) {
    let (status, text) = common::oneshot(state, method, uri, token, body).await;
    (
        status,
        serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
    )
}

#[tokio::test]
async fn get_rig_serves_a_live_sample_with_provenance() {
    let d = common::start("api-rig").await;
    let (s, v) = send(&d.state, "GET", "/api/v1/rig", Some(VIEWER), "").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["backend"], "kinematic");
    assert_eq!(
        v["modelled"],
        serde_json::json!([]),
        "the kinematic rig models nothing extra"
    );
    assert!((v["sample"]["derived"]["lx_m"].as_f64().unwrap() - 0.130).abs() < 1e-5);
    assert_eq!(
        v["sample"]["load_cells"][1]["calibration_id"],
        "LC2-crosstalk-assumed"
    );
    assert!(
        v["provenance"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["key"] == "geometry.lz_m" && r["provenance"] == "paper")
    );
    assert_eq!(v["supervisor"]["state"], "armed");
    let seq = v["sample"]["sequence"].as_u64().unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(60)).await;
    let (_, v) = send(&d.state, "GET", "/api/v1/rig", Some(VIEWER), "").await;
    assert!(v["sample"]["sequence"].as_u64().unwrap() > seq, "live");
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn errors_use_one_envelope_with_the_right_status() {
    let d = common::start("api-errors").await;
    let st = &d.state;
    let (s, v) = send(st, "GET", "/api/v1/nothing", Some(VIEWER), "").await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(v["error"]["code"], "not_found");
    let (s, v) = send(st, "PUT", "/api/v1/rig", Some(VIEWER), "").await;
    assert_eq!(s, StatusCode::METHOD_NOT_ALLOWED);
    assert_eq!(v["error"]["code"], "method_not_allowed");
    let (s, v) = send(st, "GET", "/api/v1/runs/999", Some(VIEWER), "").await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("run 999 does not exist")
    );
    let (s, v) = send(st, "GET", "/api/v1/runs/abc", Some(VIEWER), "").await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    assert_eq!(v["error"]["field"], "id");
    let (s, v) = send(st, "GET", "/api/v1/runs?state=sleeping", Some(VIEWER), "").await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("not a run state")
    );
    let (s, _) = send(st, "GET", "/api/v1/runs?colour=red", Some(VIEWER), "").await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn protocols_are_validated_with_step_field_and_limit() {
    let d = common::start("api-protocols").await;
    let st = &d.state;
    let bad =
        common::short_protocol(1.0).replace("\"speed_m_per_s\":0.004", "\"speed_m_per_s\":0.4");
    let (s, v) = send(st, "POST", "/api/v1/protocols/validate", Some(VIEWER), &bad).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(v["error"]["field"], "steps[1].compact.drive.speed_m_per_s");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("exceeds the closing speed")
    );
    let unknown = common::short_protocol(1.0).replace("\"label\":\"hold\"", "\"lable\":\"hold\"");
    let (s, v) = send(
        st,
        "POST",
        "/api/v1/protocols/validate",
        Some(VIEWER),
        &unknown,
    )
    .await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("unknown field `lable`")
    );
    let (s, v) = send(
        st,
        "POST",
        "/api/v1/protocols/validate",
        Some(VIEWER),
        &common::short_protocol(1.0),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["expanded_steps"], 3);
    let (s, v) = send(
        st,
        "POST",
        "/api/v1/protocols/dry-run",
        Some(VIEWER),
        &common::short_protocol(1.0),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["final_state"], "done");
    let (s, v) = send(st, "GET", "/api/v1/protocols", Some(VIEWER), "").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["items"].as_array().unwrap().len(), 4);
    let (s, _) = send(
        st,
        "POST",
        "/api/v1/protocols?name=mine",
        Some(OPERATOR),
        &common::short_protocol(1.0),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED);
    let (_, v) = send(st, "GET", "/api/v1/protocols", Some(VIEWER), "").await;
    assert!(
        v["items"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["name"] == "mine" && i["source"] == "saved")
    );
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn a_body_over_the_limit_is_413() {
    let mut cfg = common::config("api-limit");
    cfg.max_body_bytes = 4096;
    let d = common::start_with(cfg).await;
    let big = format!("{{\"x\": \"{}\"}}", "a".repeat(10_000));
    let (s, v) = send(
        &d.state,
        "POST",
        "/api/v1/protocols/validate",
        Some(ADMIN),
        &big,
    )
    .await;
    assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE, "{v}");
    assert_eq!(v["error"]["code"], "payload_too_large");
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn the_openapi_description_covers_every_route() {
    let d = common::start("api-openapi").await;
    let (s, v) = send(&d.state, "GET", "/api/v1/openapi.json", None, "").await;
    assert_eq!(s, StatusCode::OK);
    assert!(v["openapi"].as_str().unwrap().starts_with("3."));
    let paths = v["paths"].as_object().unwrap();
    for p in [
        "/api/v1/rig",
        "/api/v1/rig/estop",
        "/api/v1/rig/reset",
        "/api/v1/rig/jog",
        "/api/v1/rig/stop",
        "/api/v1/rig/tare",
        "/api/v1/rig/control",
        "/api/v1/runs",
        "/api/v1/runs/{id}",
        "/api/v1/runs/{id}/pause",
        "/api/v1/runs/{id}/resume",
        "/api/v1/runs/{id}/abort",
        "/api/v1/runs/{id}/samples",
        "/api/v1/runs/{id}/events",
        "/api/v1/protocols",
        "/api/v1/protocols/validate",
        "/api/v1/protocols/dry-run",
        "/api/v1/protocols/schema",
        "/api/v1/analysis",
        "/api/v1/stream",
        "/api/v1/audit",
        "/api/v1/openapi.json",
        "/healthz",
        "/metrics",
    ] {
        assert!(
            paths.contains_key(p),
            "{p} missing from the OpenAPI description"
        );
    }
    // Protocol bodies carry the protocol language's own schema.
    assert_eq!(
        v["paths"]["/api/v1/runs"]["post"]["requestBody"]["content"]["application/json"]["schema"]
            ["$ref"],
        "#/components/schemas/Protocol"
    );
    assert!(v["components"]["schemas"]["ProtocolSpecimen"].is_object());
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn the_dashboard_and_its_chart_library_are_served_by_the_daemon() {
    let d = common::start("api-web").await;
    for (path, ctype, needle) in [
        ("/", "text/html", "E-STOP"),
        ("/app.js", "javascript", "EventSource"),
        ("/style.css", "text/css", "estop"),
        ("/vendor/uPlot.iife.min.js", "javascript", "uPlot"),
        ("/vendor/uPlot.min.css", "text/css", "uplot"),
    ] {
        let resp = app(d.state.clone())
            .oneshot(Request::get(path).body(Body::empty()).unwrap())
            .await
            .unwrap();
        assert_eq!(resp.status(), StatusCode::OK, "{path}");
        let ct = resp.headers()["content-type"].to_str().unwrap().to_string();
        assert!(ct.contains(ctype), "{path}: {ct}");
        let body = axum::body::to_bytes(resp.into_body(), 1 << 22)
            .await
            .unwrap();
        assert!(String::from_utf8_lossy(&body).contains(needle), "{path}");
    }
    d.shutdown().await.unwrap();
}

#[tokio::test]
async fn health_and_metrics_are_open() {
    let d = common::start("api-metrics").await;
    let (s, v) = send(&d.state, "GET", "/healthz", None, "").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["status"], "ok");
    let resp = app(d.state.clone())
        .oneshot(Request::get("/metrics").body(Body::empty()).unwrap())
        .await
        .unwrap();
    let text = String::from_utf8(
        axum::body::to_bytes(resp.into_body(), 1 << 20)
            .await
            .unwrap()
            .to_vec(),
    )
    .unwrap();
    assert!(
        text.contains("biax_loop_lag_seconds{quantile=\"0.99\"}"),
        "{text}"
    );
    assert!(text.contains("biax_loop_rate_hz 100"));
    d.shutdown().await.unwrap();
}

/// The short test protocol with its final hold lengthened to `hold_s`.
fn long_protocol(hold_s: f64) -> String {
    let mut p = common::json(&common::short_protocol(1.0));
    p["steps"][2]["hold"]["duration_s"] = hold_s.into();
    p.to_string()
}

/// A viewer may not occupy the machine with dry runs: past a cap of simulated rig time the
/// answer is a 403 naming the cap; an operator's dry run of the same protocol runs to its end.
#[tokio::test]
async fn a_viewers_dry_run_is_capped_in_rig_time() {
    let d = common::start("api-dry-run-cap").await;
    let st = &d.state;
    let long = long_protocol(900.0);
    let (s, v) = send(st, "POST", "/api/v1/protocols/dry-run", Some(VIEWER), &long).await;
    assert_eq!(s, StatusCode::FORBIDDEN, "{v}");
    assert_eq!(v["error"]["code"], "dry_run_too_long", "{v}");
    assert!(
        v["error"]["message"].as_str().unwrap().contains("operator"),
        "{v}"
    );
    let (s, v) = send(
        st,
        "POST",
        "/api/v1/protocols/dry-run",
        Some(OPERATOR),
        &long,
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["final_state"], "done", "{v}");
    assert!(v["duration_s"].as_f64().unwrap() > 900.0, "{v}");
    d.shutdown().await.unwrap();
}

/// However many dry runs are posted at once, only a few simulate at a time: the others are
/// refused at once with 429 `dry_runs_busy`, not queued behind them.
#[tokio::test]
async fn dry_runs_posted_at_once_are_bounded_in_number() {
    let d = common::start("api-dry-run-busy").await;
    let protocol = common::short_protocol(1.0);
    let mut posts = tokio::task::JoinSet::new();
    for _ in 0..8 {
        let state = d.state.clone();
        let protocol = protocol.clone();
        posts.spawn(async move {
            send(
                &state,
                "POST",
                "/api/v1/protocols/dry-run",
                Some(OPERATOR),
                &protocol,
            )
            .await
        });
    }
    let answers = posts.join_all().await;
    let ok = answers.iter().filter(|(s, _)| *s == StatusCode::OK).count();
    let busy: Vec<_> = answers
        .iter()
        .filter(|(s, _)| *s == StatusCode::TOO_MANY_REQUESTS)
        .collect();
    assert!(ok >= 1, "{answers:?}");
    assert!(
        !busy.is_empty(),
        "8 dry runs at once, none refused: {answers:?}"
    );
    assert_eq!(ok + busy.len(), 8, "{answers:?}");
    for (_, v) in busy {
        assert_eq!(v["error"]["code"], "dry_runs_busy", "{v}");
    }
    d.shutdown().await.unwrap();
}

/// Every `$ref` of the OpenAPI description names a schema it has (the parameters' enums, the
/// protocol language's definitions), so clients and schemathesis can resolve it.
#[test]
fn every_reference_in_the_openapi_description_resolves() {
    fn refs<'a>(v: &'a serde_json::Value, out: &mut Vec<&'a str>) {
        match v {
            serde_json::Value::Object(o) => {
                for (k, x) in o {
                    match (k.as_str(), x.as_str()) {
                        ("$ref", Some(r)) => out.push(r),
                        _ => refs(x, out),
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|x| refs(x, out)),
            _ => {}
        }
    }
    let doc = biax::openapi::document();
    let mut found = Vec::new();
    refs(&doc, &mut found);
    assert!(found.len() > 20, "{found:?}");
    for r in found {
        let name = r
            .strip_prefix("#/components/schemas/")
            .unwrap_or_else(|| panic!("{r}: not a schema reference"));
        assert!(
            doc["components"]["schemas"][name].is_object(),
            "{r} does not resolve"
        );
    }
}

/// The dry run's refusals are in the OpenAPI description with their codes and limits.
#[test]
fn the_dry_runs_refusals_are_described() {
    use biax::api::protocols::{DRY_RUN_CONCURRENCY, VIEWER_DRY_RUN_MAX_S};
    let doc = biax::openapi::document();
    let responses = &doc["paths"]["/api/v1/protocols/dry-run"]["post"]["responses"];
    let said = |status: &str| {
        responses[status]["description"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert!(said("403").contains("dry_run_too_long"), "{}", said("403"));
    assert!(
        said("403").contains(&format!("{VIEWER_DRY_RUN_MAX_S} s")),
        "{}",
        said("403")
    );
    assert!(said("429").contains("dry_runs_busy"), "{}", said("429"));
    assert!(
        said("429").contains(&format!("{DRY_RUN_CONCURRENCY} dry runs")),
        "{}",
        said("429")
    );
}
