//! The HTTP API: `app(state)` builds the router, so tests drive it with `oneshot` or real TCP.

use std::sync::Arc;

use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use biax_hardware::ValidRig;
use serde::Serialize;
use serde_json::json;

use crate::rig_task::RigHandle;

/// Shared state of the handlers.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The rig description in force (validated).
    pub rig: Arc<ValidRig>,
    /// The rig task.
    pub rig_handle: RigHandle,
}

/// The one error envelope: `{ "error": { "code", "message", "field"? } }`.
#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    code: &'static str,
    message: String,
}

impl ApiError {
    /// A new error with an HTTP status, a machine-readable code and a message for people.
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (
            self.status,
            Json(json!({ "error": { "code": self.code, "message": self.message } })),
        )
            .into_response()
    }
}

/// Build the router.
pub fn app(state: AppState) -> Router {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/api/v1/rig", get(get_rig))
        .fallback(not_found)
        .with_state(state)
}

async fn healthz(State(state): State<AppState>) -> Response {
    let snap = state.rig_handle.snapshot.borrow().clone();
    let ok = snap.sample.is_some() && snap.last_error.is_none();
    let status = if ok { StatusCode::OK } else { StatusCode::SERVICE_UNAVAILABLE };
    (
        status,
        Json(json!({
            "status": if ok { "ok" } else { "rig_not_ready" },
            "samples_taken": snap.samples_taken,
            "last_error": snap.last_error,
        })),
    )
        .into_response()
}

#[derive(Debug, Serialize)]
struct ProvenanceRow {
    key: String,
    value: f64,
    provenance: biax_hardware::description::Provenance,
    note: Option<String>,
}

async fn get_rig(State(state): State<AppState>) -> Result<Response, ApiError> {
    let snap = state.rig_handle.snapshot.borrow().clone();
    let Some(sample) = snap.sample else {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "rig_not_ready",
            snap.last_error
                .unwrap_or_else(|| "the rig has not produced a sample yet".to_string()),
        ));
    };
    let d = &state.rig.description;
    let provenance: Vec<ProvenanceRow> = state
        .rig
        .provenance_table()
        .into_iter()
        .map(|(key, value, provenance, note)| ProvenanceRow {
            key,
            value,
            provenance,
            note,
        })
        .collect();
    let calibrations: Vec<_> = state
        .rig
        .load_cells
        .iter()
        .zip(biax_hardware::LoadCellId::ALL)
        .map(|((c, loc), id)| {
            json!({
                "cell": id, "location": loc, "id": c.calibration.id,
                "provenance": c.calibration.provenance, "source": c.calibration.source,
                "valid_from": c.calibration.valid_from, "valid_until": c.calibration.valid_until,
            })
        })
        .collect();
    Ok(Json(json!({
        "name": d.rig.name,
        "backend": d.rig.backend,
        "control_rate_hz": d.control.control_rate_hz,
        "estopped": snap.estopped,
        "samples_taken": snap.samples_taken,
        "calibrations": calibrations,
        "provenance": provenance,
        "warnings": state.rig.warnings.iter().map(ToString::to_string).collect::<Vec<_>>(),
        "sample": sample,
    }))
    .into_response())
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "not_found", format!("no such resource: {}", uri.path()))
}
