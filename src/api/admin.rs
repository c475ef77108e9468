//! Health, metrics, the audit log, the OpenAPI document, and the 404/405 envelopes.

use axum::Json;
use axum::extract::{Query, State};
use axum::http::{StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::json;

use super::AppState;
use super::error::ApiError;
use super::runs::blocking;
use crate::auth::Admin;

/// `GET /healthz`: 200 while the control loop produces samples, 503 otherwise.
pub async fn healthz(State(state): State<AppState>) -> Response {
    let snap = state.control.snapshot.borrow().clone();
    let ok = snap.sample.is_some() && snap.last_error.is_none();
    let status = if ok {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (
        status,
        Json(json!({
            "status": if ok { "ok" } else { "rig_not_ready" },
            "ticks": snap.ticks,
            "last_error": snap.last_error,
            "uptime_s": state.started.elapsed().as_secs_f64(),
        })),
    )
        .into_response()
}

/// `GET /metrics`: Prometheus text.
pub async fn metrics(State(state): State<AppState>) -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        state.metrics.render(),
    )
        .into_response()
}

/// Query of `GET /audit`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuditQuery {
    limit: Option<u32>,
    offset: Option<u64>,
}

/// `GET /audit` (admin): the append-only audit log, newest first.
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
    let offset = q.offset.unwrap_or(0);
    let page = blocking(move || store.audit_list(limit, offset)).await?;
    Ok(Json(serde_json::to_value(page).unwrap_or_default()))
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
