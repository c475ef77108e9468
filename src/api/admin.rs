//! Health, metrics, the audit log, the OpenAPI document, and the 404/405 envelopes.

use axum::Json;
use axum::extract::{Query, State};
use axum::http::{StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::json;
use utoipa::IntoParams;

use super::AppState;
use super::responses::{AuthErrors, BadInput, Unavailable};
use super::runs::blocking;
use crate::auth::Admin;
use crate::http_error::ApiError;

/// `GET /healthz`: 200 while the control loop produces samples and the store can be
/// written; 503 otherwise, saying which (`rig_not_ready`, `store_failing`).
#[utoipa::path(
    get,
    path = "/healthz",
    tag = "admin",
    responses(
        (status = 200, description = "The control loop is producing samples and the store can be written (503 otherwise)", body = Object),
        Unavailable,
    ),
)]
pub async fn healthz(State(state): State<AppState>) -> Response {
    let snap = state.control.snapshot.borrow().clone();
    let rig_ok = snap.sample.is_some() && snap.last_error.is_none();
    let store = state.store.health();
    let ok = rig_ok && store.writable;
    let status = if ok {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (
        status,
        Json(json!({
            "status": if !rig_ok { "rig_not_ready" } else if !store.writable { "store_failing" } else { "ok" },
            "ticks": snap.ticks,
            "last_error": snap.last_error,
            "store": store,
            "uptime_s": state.started.elapsed().as_secs_f64(),
        })),
    )
        .into_response()
}

/// `GET /metrics`: Prometheus text.
#[utoipa::path(
    get,
    path = "/metrics",
    tag = "admin",
    responses(
        (status = 200, description = "Prometheus text", content_type = "text/plain", body = String),
    ),
)]
pub async fn metrics(State(state): State<AppState>) -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        state.metrics.render()
            + &crate::metrics::Metrics::render_audit(state.audit.stats())
            + &crate::metrics::render_links(&state.links),
    )
        .into_response()
}

/// Query of `GET /audit`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct AuditQuery {
    /// Entries per page.
    #[param(minimum = 1, maximum = 1000)]
    limit: Option<u32>,
    /// Entries to skip.
    #[param(minimum = 0)]
    offset: Option<i64>,
}

/// `GET /audit` (admin): the append-only audit log, newest first.
#[utoipa::path(
    get,
    path = "/audit",
    tag = "admin",
    params(AuditQuery),
    responses(
        (status = 200, description = "The audit log, newest first", body = Object),
        BadInput,
        AuthErrors,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn audit(
    State(state): State<AppState>,
    Admin(_): Admin,
    q: Result<Query<AuditQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::bad_request(e.body_text()))?;
    let limit = q.limit.unwrap_or(100);
    if limit == 0 || limit > crate::store::MAX_AUDIT_LIMIT {
        return Err(ApiError::bad_request(format!(
            "limit = {limit} must be in 1..={}",
            crate::store::MAX_AUDIT_LIMIT
        ))
        .field("limit"));
    }
    let store = state.store.clone();
    let offset = u64::try_from(q.offset.unwrap_or(0))
        .map_err(|_| ApiError::bad_request("offset must be ≥ 0").field("offset"))?;
    let page = blocking(move || store.audit_list(limit, offset)).await?;
    Ok(Json(crate::http_error::to_json(
        "the page of the audit log",
        &page,
    )?))
}

/// Unknown routes.
pub async fn not_found(uri: Uri) -> ApiError {
    ApiError::not_found(format!("no such resource: {}", uri.path()))
}

/// Known routes, wrong method.
pub async fn method_not_allowed(uri: Uri) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        format!("{} does not accept this method", uri.path()),
    )
}
