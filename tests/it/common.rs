//! A daemon on the kinematic simulator, on 127.0.0.1:0, with a fresh data directory and one
//! token per role; and a small blocking HTTP client (ureq) for real-TCP tests.
#![allow(dead_code)]

use std::path::PathBuf;

use biax::auth::Role;
use biax::config::{DaemonConfig, TokenConfig};
use biax::daemon::Daemon;
use biax_rig::ValidRig;
use biax_rig::description::Backend;

pub const VIEWER: &str = "viewer-token-000000000001";
pub const OPERATOR: &str = "operator-token-0000000001";
pub const OPERATOR2: &str = "operator-token-0000000002";
pub const ADMIN: &str = "admin-token-00000000000001";

/// A fresh, empty directory under the system temp dir.
pub fn temp_dir(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let d = std::env::temp_dir().join(format!(
        "biax-it-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn tokens() -> Vec<TokenConfig> {
    [
        ("vera", VIEWER, Role::Viewer),
        ("olga", OPERATOR, Role::Operator),
        ("otto", OPERATOR2, Role::Operator),
        ("ada", ADMIN, Role::Admin),
    ]
    .into_iter()
    .map(|(name, token, role)| TokenConfig {
        name: name.into(),
        token: token.into(),
        role,
    })
    .collect()
}

pub fn config(tag: &str) -> DaemonConfig {
    DaemonConfig {
        listen: "127.0.0.1:0".parse().unwrap(),
        data_dir: temp_dir(tag),
        tokens: tokens(),
        ..DaemonConfig::default()
    }
}

/// Start a daemon with a configuration.
pub async fn start_with(config: DaemonConfig) -> Daemon {
    let d = biax::daemon::start(config, ValidRig::braunschweig(), Backend::Kinematic)
        .await
        .unwrap();
    // Wait for the first sample.
    let mut snap = d.control.snapshot.clone();
    snap.wait_for(|s| s.sample.is_some()).await.unwrap();
    d
}

/// Start a daemon with the test defaults.
pub async fn start(tag: &str) -> Daemon {
    start_with(config(tag)).await
}

/// A blocking HTTP client that returns every status (no error on 4xx/5xx).
pub fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into()
}

/// (status, body) of a request.
pub fn call(method: &str, url: &str, token: Option<&str>, body: Option<&str>) -> (u16, String) {
    let a = agent();
    let auth = token.map(|t| format!("Bearer {t}"));
    let mut resp = match method {
        "GET" | "DELETE" => {
            let mut r = if method == "GET" {
                a.get(url)
            } else {
                a.delete(url)
            };
            if let Some(h) = &auth {
                r = r.header("Authorization", h);
            }
            r.call()
        }
        _ => {
            let mut r = a.post(url).header("Content-Type", "application/json");
            if let Some(h) = &auth {
                r = r.header("Authorization", h);
            }
            match body {
                Some(b) => r.send(b),
                None => r.send_empty(),
            }
        }
    }
    .unwrap_or_else(|e| panic!("{method} {url}: {e}"));
    let status = resp.status().as_u16();
    let text = resp.body_mut().read_to_string().unwrap_or_default();
    (status, text)
}

pub fn json(body: &str) -> serde_json::Value {
    serde_json::from_str(body).unwrap_or_else(|e| panic!("not JSON ({e}): {body}"))
}

/// A short protocol for tests: approach until contact, compact for `compact_s`, hold.
pub fn short_protocol(compact_s: f64) -> String {
    let mut p: serde_json::Value =
        serde_json::from_str(include_str!("../../protocols/examples/uniaxial_x.json")).unwrap();
    p["metadata"]["name"] = "short test".into();
    // Runs of these tests follow each other on one rig: none needs the filling size.
    p.as_object_mut().unwrap().remove("start");
    p["metadata"]["tags"] = serde_json::json!(["test"]);
    p["steps"] = serde_json::json!([
        { "label": "approach", "approach": { "plates": ["x_minus", "x_plus"], "speed_m_per_s": 0.002, "contact_force_n": 2.0 } },
        { "label": "compact", "compact": { "axis": "x", "drive": { "mode": "velocity", "speed_m_per_s": 0.004 } }, "until": { "time_s": compact_s } },
        { "label": "hold", "hold": { "duration_s": 0.3 } }
    ]);
    p.to_string()
}

/// Take the control lease as the operator.
pub fn take_control(base: &str) {
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/rig/control"),
        Some(OPERATOR),
        None,
    );
    assert_eq!(s, 200, "{b}");
}

/// Poll a run until it reaches a terminal state (or panic after `timeout_s`).
pub fn wait_for_run(base: &str, id: i64, timeout_s: f64) -> serde_json::Value {
    let t0 = std::time::Instant::now();
    loop {
        let (s, b) = call(
            "GET",
            &format!("{base}/api/v1/runs/{id}"),
            Some(VIEWER),
            None,
        );
        assert_eq!(s, 200, "{b}");
        let v = json(&b);
        if ["done", "aborted", "faulted", "interrupted"]
            .contains(&v["state"].as_str().unwrap_or(""))
        {
            return v;
        }
        assert!(
            t0.elapsed().as_secs_f64() < timeout_s,
            "run {id} still {} after {timeout_s} s",
            v["state"]
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

/// A request through the router with `oneshot` (no TCP): (status, body text).
pub async fn oneshot(
    state: &biax::api::AppState,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: &str,
) -> (axum::http::StatusCode, String) {
    use tower::ServiceExt;
    let mut req = axum::http::Request::builder()
        .method(method)
        .uri(uri)
        .header("content-type", "application/json");
    if let Some(t) = token {
        req = req.header("authorization", format!("Bearer {t}"));
    }
    let resp = biax::api::app(state.clone())
        .oneshot(req.body(axum::body::Body::from(body.to_string())).unwrap())
        .await
        .unwrap();
    let status = resp.status();
    let bytes = axum::body::to_bytes(resp.into_body(), 1 << 24)
        .await
        .unwrap();
    (status, String::from_utf8_lossy(&bytes).to_string())
}

/// The log of this test binary (tracing, info and above), kept from the first call on: one
/// global subscriber for every test here, so a test looks for lines that only it can cause.
static LOGS: std::sync::OnceLock<std::sync::Arc<std::sync::Mutex<Vec<u8>>>> =
    std::sync::OnceLock::new();

struct LogWriter(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for LogWriter {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Start keeping the log (idempotent); call it before starting the daemon.
pub fn capture_logs() {
    LOGS.get_or_init(|| {
        let buf = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let writer = buf.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_ansi(false)
            .with_max_level(tracing::Level::INFO)
            .with_writer(move || LogWriter(writer.clone()))
            .finish();
        tracing::subscriber::set_global_default(subscriber)
            .expect("no other global log subscriber in the test binary");
        buf
    });
}

/// The log kept since [`capture_logs`], as text.
pub fn captured_logs() -> String {
    let buf = LOGS.get().expect("capture_logs() first");
    String::from_utf8_lossy(&buf.lock().unwrap_or_else(|e| e.into_inner())).into_owned()
}
