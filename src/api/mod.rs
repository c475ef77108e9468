//! The HTTP API under `/api/v1`: `app(state)` builds the router, so tests drive it with
//! `oneshot` or over real TCP. Handlers live in one module per resource.

pub mod admin;
pub mod analysis;
pub mod error;
pub mod protocols;
pub mod rig;
pub mod runs;
pub mod stream;

use std::sync::Arc;
use std::time::Instant;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::Method;
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{get, post};
use biax_hardware::ValidRig;
use biax_hardware::description::Backend;
use biax_protocols::plan::RigContext;

use crate::auth::{ControlLease, HasTokens, Tokens};
use crate::config::DaemonConfig;
use crate::control::ControlHandle;
use crate::metrics::Metrics;
use crate::store::{AuditEntry, Store};

pub use error::ApiError;

/// Shared state of the handlers.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The rig description in force.
    pub rig: Arc<ValidRig>,
    /// What protocol validation needs of it.
    pub ctx: Arc<RigContext>,
    /// The backend.
    pub backend: Backend,
    /// The control task.
    pub control: ControlHandle,
    /// The run store.
    pub store: Store,
    /// Tokens.
    pub tokens: Arc<Tokens>,
    /// Who holds control.
    pub lease: Arc<ControlLease>,
    /// Counters.
    pub metrics: Arc<Metrics>,
    /// The real backend's Modbus links (empty for the simulators).
    pub links: Arc<biax_hardware::modbus::real::RealBuses>,
    /// The configuration.
    pub config: Arc<DaemonConfig>,
    /// When the daemon started.
    pub started: Instant,
}

impl HasTokens for AppState {
    fn tokens(&self) -> &Tokens {
        &self.tokens
    }
}

/// Build the router.
pub fn app(state: AppState) -> Router {
    let limit = state.config.max_body_bytes;
    let api = Router::new()
        .route("/rig", get(rig::get_rig))
        .route("/rig/estop", post(rig::estop))
        .route("/rig/reset", post(rig::reset))
        .route("/rig/jog", post(rig::jog))
        .route("/rig/stop", post(rig::stop))
        .route("/rig/tare", post(rig::tare))
        .route(
            "/rig/control",
            post(rig::take_control)
                .delete(rig::release_control)
                .get(rig::get_control),
        )
        .route("/runs", post(runs::create).get(runs::list))
        .route("/runs/{id}", get(runs::get_one).delete(runs::delete))
        .route("/runs/{id}/pause", post(runs::pause))
        .route("/runs/{id}/resume", post(runs::resume))
        .route("/runs/{id}/abort", post(runs::abort))
        .route("/runs/{id}/samples", get(runs::samples))
        .route("/runs/{id}/events", get(runs::events))
        .route("/protocols", get(protocols::list).post(protocols::save))
        .route("/protocols/validate", post(protocols::validate))
        .route("/protocols/dry-run", post(protocols::dry_run))
        .route("/protocols/schema", get(protocols::schema))
        .route("/analysis", get(analysis::analysis))
        .route("/stream", get(stream::stream))
        .route("/audit", get(admin::audit))
        .route("/openapi.json", get(crate::openapi::openapi_json));
    Router::new()
        .route("/healthz", get(admin::healthz))
        .route("/metrics", get(admin::metrics))
        .route("/", get(crate::web::serve))
        .route("/index.html", get(crate::web::serve))
        .route("/app.js", get(crate::web::serve))
        .route("/style.css", get(crate::web::serve))
        .route("/vendor/{file}", get(crate::web::serve))
        .nest("/api/v1", api)
        .fallback(admin::not_found)
        .method_not_allowed_fallback(admin::method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), audit_layer))
        .layer(DefaultBodyLimit::max(limit))
        .with_state(state)
}

/// Every state-changing request goes to the append-only audit log: who, what, outcome.
async fn audit_layer(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let method = req.method().clone();
    if method == Method::GET || method == Method::HEAD || method == Method::OPTIONS {
        return next.run(req).await;
    }
    let path = req.uri().path().to_string();
    let who = req
        .headers()
        .get(axum::http::header::AUTHORIZATION)
        .and_then(|h| h.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .and_then(|s| state.tokens.lookup(s.trim()).map(|c| c.name.clone()))
        .unwrap_or_else(|| "anonymous".to_string());
    let resp = next.run(req).await;
    let entry = AuditEntry {
        who,
        action: format!("{method} {path}"),
        target: path,
        outcome: if resp.status().is_success() {
            "ok".to_string()
        } else if resp.status().is_client_error() {
            format!("refused: {}", resp.status())
        } else {
            format!("failed: {}", resp.status())
        },
        detail: serde_json::json!({ "status": resp.status().as_u16() }),
    };
    let store = state.store.clone();
    // Off the request path: the audit row must not delay an e-stop's answer.
    tokio::task::spawn_blocking(move || {
        if let Err(e) = store.audit_append(&entry) {
            tracing::error!(message = "Writing the audit log failed.", error = %e);
        }
    });
    resp
}
