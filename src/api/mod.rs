//! The HTTP API under `/api/v1`: `app(state)` builds the router, so tests drive it with
//! `oneshot` or over real TCP. Handlers live in one module per resource.

pub mod admin;
pub mod analysis;
pub mod openapi;
pub mod protocols;
pub mod responses;
pub mod rig;
pub mod runs;
pub mod samples;
pub mod stream;

use std::sync::Arc;
use std::time::Instant;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::Method;
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{get, post};
use biax_protocols::plan::RigContext;
use biax_rig::ValidRig;
use biax_rig::description::Backend;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::auth::{ControlLease, HasTokens, Tokens};
use crate::config::DaemonConfig;
use crate::control::ControlHandle;
use crate::metrics::Metrics;
use crate::store::{AuditEntry, Store};

pub use crate::http_error::ApiError;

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
    /// The audit log's writer.
    pub audit: crate::audit::AuditSink,
    /// Refused (unauthenticated) requests, logged at a bounded rate.
    pub refused_log: Arc<crate::audit::RefusedLog>,
    /// The pool for CPU-heavy requests (protocol checks, dry runs, analyses).
    pub heavy: Arc<HeavyWork>,
    /// Turns for dry runs ([`protocols::DRY_RUN_CONCURRENCY`]).
    pub dry_runs: Arc<tokio::sync::Semaphore>,
    /// Who holds control.
    pub lease: Arc<ControlLease>,
    /// Counters.
    pub metrics: Arc<Metrics>,
    /// The real backend's Modbus links (empty for the simulators).
    pub links: Arc<biax_modbus::real::RealBuses>,
    /// The configuration.
    pub config: Arc<DaemonConfig>,
    /// When the daemon started.
    pub started: Instant,
}

/// CPU-heavy request work (protocol checks, dry runs, analyses) runs here: on the blocking
/// pool, at most [`HeavyWork::concurrency`] at a time, so that however many viewers post
/// protocols, a core stays free for the async workers (the e-stop's answer) and the control
/// thread; at most [`HeavyWork::MAX_WAITING`] wait, and more are refused with 503 `busy`.
#[derive(Debug)]
pub struct HeavyWork {
    permits: tokio::sync::Semaphore,
    concurrency: usize,
    waiting: std::sync::atomic::AtomicUsize,
}

impl HeavyWork {
    /// Requests that may wait for a turn before more are refused.
    pub const MAX_WAITING: usize = 64;

    /// One fewer than the machine's cores, at least one.
    pub fn new() -> HeavyWork {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        HeavyWork::with_concurrency(cores.saturating_sub(1).max(1))
    }

    /// At most `n` at a time.
    pub fn with_concurrency(n: usize) -> HeavyWork {
        HeavyWork {
            permits: tokio::sync::Semaphore::new(n.max(1)),
            concurrency: n.max(1),
            waiting: std::sync::atomic::AtomicUsize::new(0),
        }
    }

    /// How many run at once.
    pub fn concurrency(&self) -> usize {
        self.concurrency
    }

    /// Runs `f` when a turn is free; 503 `busy` if too many are waiting already.
    pub async fn run<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, ApiError> {
        use std::sync::atomic::Ordering;
        if self.waiting.fetch_add(1, Ordering::AcqRel) >= Self::MAX_WAITING {
            self.waiting.fetch_sub(1, Ordering::AcqRel);
            return Err(ApiError::new(
                axum::http::StatusCode::SERVICE_UNAVAILABLE,
                "busy",
                format!(
                    "{} heavy requests (protocol checks, dry runs, analyses) are waiting already; retry later",
                    Self::MAX_WAITING
                ),
            ));
        }
        let permit = self.permits.acquire().await;
        self.waiting.fetch_sub(1, Ordering::AcqRel);
        let _permit = permit.map_err(|_| ApiError::internal("the heavy-work pool is closed"))?;
        tokio::task::spawn_blocking(f)
            .await
            .map_err(|e| ApiError::internal(format!("heavy task failed: {e}")))
    }
}

impl Default for HeavyWork {
    fn default() -> Self {
        HeavyWork::new()
    }
}

impl HasTokens for AppState {
    fn tokens(&self) -> &Tokens {
        &self.tokens
    }
}

/// Every documented route, each declared once: the router serves them and its OpenAPI half
/// is the description ([`openapi`]). Paths under `/api/v1` are written relative to it.
pub fn routes() -> OpenApiRouter<AppState> {
    let api = OpenApiRouter::new()
        .routes(routes!(rig::get_rig))
        .routes(routes!(rig::estop))
        .routes(routes!(rig::reset))
        .routes(routes!(rig::jog))
        .routes(routes!(rig::stop))
        .routes(routes!(rig::tare))
        .routes(routes!(
            rig::take_control,
            rig::release_control,
            rig::get_control
        ))
        .routes(routes!(runs::new_specimen))
        .routes(routes!(runs::create, runs::list))
        .routes(routes!(runs::get_one, runs::delete))
        .routes(routes!(runs::pause))
        .routes(routes!(runs::resume))
        .routes(routes!(runs::abort))
        .routes(routes!(samples::samples))
        .routes(routes!(runs::events))
        .routes(routes!(protocols::list, protocols::save))
        .routes(routes!(protocols::validate))
        .routes(routes!(protocols::dry_run))
        .routes(routes!(protocols::schema))
        .routes(routes!(analysis::analysis))
        .routes(routes!(stream::stream))
        .routes(routes!(admin::audit))
        .routes(routes!(openapi::openapi_json));
    OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .routes(routes!(admin::healthz))
        .routes(routes!(admin::metrics))
        .nest("/api/v1", api)
}

/// Build the router: the documented routes, the dashboard's files, the error envelopes for
/// unknown routes and methods, the audit log and the body limit.
pub fn app(state: AppState) -> Router {
    let limit = state.config.max_body_bytes;
    let (documented, _) = routes().split_for_parts();
    documented
        .route("/", get(crate::web::serve))
        .route("/index.html", get(crate::web::serve))
        .route("/app.js", get(crate::web::serve))
        .route("/style.css", get(crate::web::serve))
        .route("/vendor/{file}", get(crate::web::serve))
        .fallback(admin::not_found)
        .method_not_allowed_fallback(admin::method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), audit_layer))
        .layer(DefaultBodyLimit::max(limit))
        .with_state(state)
}

/// The e-stop alone, for its own listener ([`crate::config::DaemonConfig::estop_listen`]):
/// the same handler and audit as on the API, nothing else to queue behind.
pub fn estop_app(state: AppState) -> Router {
    Router::new()
        .route("/api/v1/rig/estop", post(rig::estop))
        .fallback(admin::not_found)
        .method_not_allowed_fallback(admin::method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), audit_layer))
        .layer(DefaultBodyLimit::max(1024))
        .with_state(state)
}

/// Every state-changing request by a known caller goes to the append-only audit log (who,
/// what, outcome) through the one audit writer ([`crate::audit`]); so does every e-stop,
/// which anyone may press. Requests without a valid token are counted and logged at a
/// bounded rate instead, so an anonymous flood cannot grow the database or hold its lock.
async fn audit_layer(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let method = req.method().clone();
    if method == Method::GET || method == Method::HEAD || method == Method::OPTIONS {
        return next.run(req).await;
    }
    let path = req.uri().path().to_string();
    let caller = crate::auth::caller_of(&state.tokens, &method, req.uri(), req.headers());
    let peer = req
        .extensions()
        .get::<axum::extract::ConnectInfo<std::net::SocketAddr>>()
        .map(|c| c.0);
    let resp = next.run(req).await;
    let status = resp.status();
    let is_estop = path == "/api/v1/rig/estop";
    let Some(who) = caller
        .map(|c| c.name)
        .or_else(|| is_estop.then(|| "anonymous".to_string()))
    else {
        state
            .metrics
            .http_unauthenticated
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        state
            .refused_log
            .note(&format!("{method} {path}"), peer, status.as_u16());
        return resp;
    };
    let entry = AuditEntry {
        who,
        action: format!("{method} {path}"),
        target: path,
        outcome: if status.is_success() {
            "ok".to_string()
        } else if status.is_client_error() {
            format!("refused: {status}")
        } else {
            format!("failed: {status}")
        },
        detail: serde_json::json!({
            "status": status.as_u16(),
            "peer": peer.map(|p| p.to_string()),
        }),
    };
    if is_estop {
        // The e-stop's answer never waits for the audit queue.
        state.audit.try_record(entry);
    } else {
        state.audit.record(entry).await;
    }
    resp
}
