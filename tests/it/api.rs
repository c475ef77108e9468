//! The HTTP API on the kinematic simulator: router tests with `oneshot`, and the real daemon on
//! an ephemeral port of 127.0.0.1.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use biax::api::{AppState, app};
use biax_hardware::description::Backend;
use biax_hardware::{Clock, ValidRig};
use tower::ServiceExt;

async fn body_json(resp: axum::response::Response) -> serde_json::Value {
    let bytes = axum::body::to_bytes(resp.into_body(), 1 << 22).await.unwrap();
    serde_json::from_slice(&bytes).unwrap()
}

async fn state_with_rig() -> (AppState, tokio::sync::oneshot::Sender<()>) {
    let rig = ValidRig::braunschweig();
    let (sim, _) = biax_hardware::sim::kinematic_rig(rig.clone(), Clock::real()).unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel();
    let (handle, _task) = biax::rig_task::spawn(sim, 100.0, rx);
    (
        AppState {
            rig: std::sync::Arc::new(rig),
            rig_handle: handle,
        },
        tx,
    )
}

#[tokio::test]
async fn get_rig_serves_a_live_sample_with_provenance() {
    let (state, _stop) = state_with_rig().await;
    let mut snap = state.rig_handle.snapshot.clone();
    snap.wait_for(|s| s.sample.is_some()).await.unwrap();
    let resp = app(state.clone())
        .oneshot(Request::get("/api/v1/rig").body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    let v = body_json(resp).await;
    assert_eq!(v["backend"], "kinematic");
    let s1 = v["sample"]["sequence"].as_u64().unwrap();
    assert!((v["sample"]["derived"]["lx_m"].as_f64().unwrap() - 0.130).abs() < 1e-5);
    assert!(v["sample"]["derived"]["void_ratio"].as_f64().unwrap() > 2.0);
    assert_eq!(v["sample"]["load_cells"][1]["calibration_id"], "LC2-crosstalk-assumed");
    let prov = v["provenance"].as_array().unwrap();
    assert!(prov.iter().any(|r| r["key"] == "geometry.lz_m" && r["provenance"] == "paper"));
    // Live: a later request sees a later sample.
    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    let v = body_json(
        app(state)
            .oneshot(Request::get("/api/v1/rig").body(Body::empty()).unwrap())
            .await
            .unwrap(),
    )
    .await;
    assert!(v["sample"]["sequence"].as_u64().unwrap() > s1);
}

#[tokio::test]
async fn unknown_routes_get_the_error_envelope() {
    let (state, _stop) = state_with_rig().await;
    let resp = app(state)
        .oneshot(Request::get("/api/v1/nothing").body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(resp.status(), StatusCode::NOT_FOUND);
    let v = body_json(resp).await;
    assert_eq!(v["error"]["code"], "not_found");
    assert!(v["error"]["message"].as_str().unwrap().contains("/api/v1/nothing"));
}

#[tokio::test]
async fn the_daemon_serves_over_real_tcp_and_stops_cleanly() {
    let daemon = biax::daemon::start(ValidRig::braunschweig(), Backend::Kinematic, "127.0.0.1:0".parse().unwrap())
        .await
        .unwrap();
    let addr = daemon.local_addr;
    assert!(addr.ip().is_loopback());
    // A plain HTTP/1.1 request over a real socket.
    let get = |path: &'static str| async move {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes())
            .await
            .unwrap();
        let mut buf = String::new();
        s.read_to_string(&mut buf).await.unwrap();
        buf
    };
    let mut ok = false;
    for _ in 0..100 {
        let r = get("/healthz").await;
        if r.starts_with("HTTP/1.1 200") {
            ok = true;
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    assert!(ok, "healthz never became ready");
    let r = get("/api/v1/rig").await;
    assert!(r.starts_with("HTTP/1.1 200"), "{r}");
    assert!(r.contains("\"sample\""));
    daemon.shutdown().await.unwrap();
    assert!(tokio::net::TcpStream::connect(addr).await.is_err(), "still listening after shutdown");
}

#[tokio::test]
async fn backends_not_in_this_build_are_refused_with_a_reason() {
    let err = biax::daemon::start(ValidRig::braunschweig(), Backend::Real, "127.0.0.1:0".parse().unwrap())
        .await
        .unwrap_err();
    assert!(err.to_string().contains("not part of this build"), "{err}");
}
