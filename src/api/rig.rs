//! `/rig`: the live state, e-stop, reset, jog, stop, tare, and the control lease.

use std::time::Duration;

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use biax_rig::description::Backend;
use biax_rig::{LoadCellId, PlateId};
use serde::Deserialize;
use serde_json::json;

use super::AppState;
use super::responses::{AuthErrors, BadInput, BodyErrors, Conflict, Refused, Unavailable};
use crate::auth::{Operator, Viewer};
use crate::control::Request;
use crate::http_error::{ApiError, ApiJson, optional_json};

/// `GET /rig`: description summary with provenance, the live sample, supervisor state, who
/// holds control, the active run.
#[utoipa::path(
    get,
    path = "/rig",
    tag = "rig",
    responses(
        (status = 200, description = "Rig summary with provenance and the live sample", body = Object),
        AuthErrors,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn get_rig(
    State(state): State<AppState>,
    Viewer(caller): Viewer,
) -> Result<Response, ApiError> {
    let snap = state.control.snapshot.borrow().clone();
    let Some(sample) = snap.sample.clone() else {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "rig_not_ready",
            snap.last_error
                .unwrap_or_else(|| "the rig has not produced a sample yet".to_string()),
        ));
    };
    let d = &state.rig.description;
    let provenance: Vec<_> = state
        .rig
        .provenance_table()
        .into_iter()
        .map(|(key, value, provenance, note)| json!({ "key": key, "value": value, "provenance": provenance, "note": note }))
        .collect();
    let calibrations: Vec<_> = state
        .rig
        .load_cells
        .iter()
        .zip(LoadCellId::ALL)
        .map(|((c, loc), id)| {
            json!({
                "cell": id, "location": loc.key(), "id": c.calibration.id,
                "provenance": c.calibration.provenance, "source": c.calibration.source,
                "valid_from": c.calibration.valid_from, "valid_until": c.calibration.valid_until,
                "max_normal_force_n": c.max_normal_force_n.value,
            })
        })
        .collect();
    let plates: Vec<_> = PlateId::ALL
        .iter()
        .zip(&state.rig.plates)
        .map(|(p, c)| {
            json!({
                "plate": p, "drive": c.drive, "travel_min_m": c.travel_min_m.value, "travel_max_m": c.travel_max_m.value,
                "home_m": c.home_m.value, "max_speed_m_per_s": c.max_speed_m_per_s.value,
            })
        })
        .collect();
    Ok(Json(json!({
        "name": d.rig.name,
        "you": { "name": caller.name, "role": caller.role },
        "backend": state.backend,
        // Quantities the backend models rather than measures or simulates: the twin's 2D
        // slice has no y direction, so its σy is ν (σx + σz) (plane strain); the 3D cell
        // simulates all three.
        "modelled": match (state.backend, biax_twin::TwinConfig::of(&state.rig)) {
            (Backend::Twin, Ok(twin)) if twin.dim == 3 => Vec::new(),
            (Backend::Twin, twin) => vec![json!({
                "quantity": "stress_y_pa",
                "how": match twin {
                    Ok(twin) => format!(
                        "plane strain in the twin's 2D slice: σy = {} (σx + σz), not simulated",
                        twin.plane_strain_ratio
                    ),
                    Err(e) => format!("plane strain in the twin's 2D slice, not simulated ({e})"),
                },
            })],
            _ => Vec::new(),
        },
        "control_rate_hz": state.ctx.control_rate_hz,
        "geometry": {
            "lz_m": state.rig.lz_m(),
            "min_opposite_distance_m": state.ctx.limits.min_opposite_distance_m,
            "max_opposite_distance_m": state.ctx.limits.max_opposite_distance_m,
        },
        "plates": plates,
        "max_stress_pa": { "x": state.ctx.max_stress_pa[0], "y": state.ctx.max_stress_pa[1], "z": state.ctx.max_stress_pa[2] },
        "supervisor": snap.supervisor,
        "ready": not_ready_reason(&snap).is_none(),
        "not_ready_reason": not_ready_reason(&snap),
        "estopped": matches!(snap.supervisor, biax_rig::supervisor::SupervisorState::EmergencyStopped),
        // An e-stop that did not reach the drives, until an e-stop or a reset succeeds.
        "estop_failure": snap.estop_failure,
        "control": state.lease.current(),
        "run": snap.run,
        "queue": snap.queue,
        "queue_waiting": snap.queue_waiting,
        // What is in the box (an idle rig's loads come from it), and the loop's stalls.
        "specimen": snap.specimen,
        "loop_health": snap.loop_health,
        // The twin runs on its own clock: rig time is simulated time, and its pace.
        "clock": snap.clock,
        "ticks": snap.ticks,
        "calibrations": calibrations,
        "provenance": provenance,
        "warnings": state.rig.warnings.iter().map(ToString::to_string).collect::<Vec<_>>(),
        "links": links(&state),
        "sample": sample,
    }))
    .into_response())
}

/// Why a run cannot start now, if it cannot: the rig cannot be sampled (the last sampling
/// error), or its readbacks make an impossible box (the plate pair, the distance, the limits).
/// Not listed: a daemon that has not tried its first sample yet (a run queued then waits for
/// it), and a tripped or e-stopped rig (the operator's reset is all it needs).
pub fn not_ready_reason(snap: &crate::control::Snapshot) -> Option<String> {
    if let biax_rig::supervisor::SupervisorState::NotReady { reason } = &snap.supervisor {
        return Some(format!("the rig is not ready: {reason}"));
    }
    snap.last_error.clone()
}

/// The real backend's Modbus links and their health (empty for the simulators): per link its
/// address, whether it is up, answers, exceptions, timeouts, damaged answers, lost-link tries,
/// reconnects, round trip, the last failure, and the devices on it.
fn links(state: &AppState) -> Vec<serde_json::Value> {
    // The daemon checked the section when it started the real backend; a simulator has none.
    let real = biax_modbus::config::RealConfig::of(&state.rig)
        .ok()
        .flatten();
    state
        .links
        .0
        .iter()
        .map(|(name, bus)| {
            let mut devices: Vec<serde_json::Value> = Vec::new();
            if let Some(real) = &real {
                for (plate, d) in real.plates.iter().filter(|(_, d)| &d.link == name) {
                    devices.push(json!({ "unit": d.unit, "device": format!("{plate} drive") }));
                }
                for (cell, c) in &real.load_cells {
                    if c.link.as_deref() == Some(name.as_str()) {
                        devices
                            .push(json!({ "unit": c.unit, "device": format!("{cell} amplifier") }));
                    }
                }
            }
            let mut v =
                serde_json::to_value(bus.stats().health(bus.link())).unwrap_or_else(|_| json!({}));
            v["name"] = json!(name);
            v["devices"] = json!(devices);
            v
        })
        .collect()
}

/// `POST /rig/estop`: anyone may press it; no token needed. Bypasses every queue.
#[utoipa::path(
    post,
    path = "/rig/estop",
    tag = "rig",
    responses(
        (status = 200, description = "Stopped", body = Object),
        (status = 202, description = "Requested, not yet confirmed by the control loop", body = Object),
        BadInput,
        (
            status = 503,
            description = "estop_failed: the stop did not reach the drives (motion is refused from now on); use the hardware e-stop",
            body = crate::http_error::ErrorEnvelope
        ),
    ),
)]
pub async fn estop(State(state): State<AppState>) -> Response {
    let done = state.control.estop.trigger(Duration::from_secs(2)).await;
    if let Some(why) = done.then(|| state.control.estop.failure()).flatten() {
        // The supervisor refuses motion from now on, but the drives did not get the stop.
        return ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "estop_failed", why)
            .details(json!({ "estopped": false }))
            .into_response();
    }
    if done {
        Json(json!({ "estopped": true, "message": "emergency stop: all plates stopped; POST /api/v1/rig/reset to clear" }))
            .into_response()
    } else {
        (
            StatusCode::ACCEPTED,
            Json(json!({ "estopped": false, "message": "emergency stop requested; the control loop has not confirmed it yet" })),
        )
            .into_response()
    }
}

/// `POST /rig/reset`: clear an e-stop or a supervisor trip (operator holding control).
#[utoipa::path(
    post,
    path = "/rig/reset",
    tag = "rig",
    responses(
        (status = 200, description = "Reset", body = Object),
        AuthErrors,
        Conflict,
        Refused,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn reset(
    State(state): State<AppState>,
    Operator(caller): Operator,
) -> Result<Json<serde_json::Value>, ApiError> {
    state.lease.require(&caller)?;
    state.control.ask(Request::Reset).await?;
    Ok(Json(json!({ "reset": true })))
}

/// Body of `POST /rig/jog`.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JogBody {
    /// The plate: x_minus, x_plus, y_minus or y_plus.
    #[schema(value_type = String, pattern = "^(x_minus|x_plus|y_minus|y_plus)$")]
    pub plate: PlateId,
    /// Signed velocity along its axis (m/s).
    pub velocity_m_per_s: f64,
    /// How long (s, at most 10).
    #[schema(exclusive_minimum = 0, maximum = 10)]
    pub duration_s: f64,
}

/// Longest jog accepted (s).
pub const MAX_JOG_S: f64 = 10.0;

/// `POST /rig/jog`: one plate, a velocity, a bounded duration.
#[utoipa::path(
    post,
    path = "/rig/jog",
    tag = "rig",
    request_body = JogBody,
    responses(
        (status = 200, description = "Jogging", body = Object),
        BadInput,
        AuthErrors,
        Conflict,
        BodyErrors,
        Refused,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn jog(
    State(state): State<AppState>,
    Operator(caller): Operator,
    ApiJson(body): ApiJson<JogBody>,
) -> Result<Json<serde_json::Value>, ApiError> {
    state.lease.require(&caller)?;
    if !(body.duration_s.is_finite() && body.duration_s > 0.0 && body.duration_s <= MAX_JOG_S) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_value",
            format!(
                "duration_s = {} s must be in (0, {MAX_JOG_S}] s",
                body.duration_s
            ),
        )
        .field("duration_s"));
    }
    let max = state.ctx.limits.plate(body.plate).max_speed_m_per_s;
    if !(body.velocity_m_per_s.is_finite() && body.velocity_m_per_s.abs() <= max) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_value",
            format!(
                "velocity_m_per_s = {} exceeds plate {}'s speed limit {max} m/s",
                body.velocity_m_per_s, body.plate
            ),
        )
        .field("velocity_m_per_s"));
    }
    state
        .control
        .ask(|r| Request::Jog(body.plate, body.velocity_m_per_s, body.duration_s, r))
        .await?;
    Ok(Json(
        json!({ "jogging": body.plate, "velocity_m_per_s": body.velocity_m_per_s, "duration_s": body.duration_s }),
    ))
}

/// `POST /rig/stop`: stop all plates (aborts a running run). **Decision:** any operator may
/// stop, lease or not — stopping is a safety action, like the e-stop (which anyone may
/// press), and one operator must be able to stop another's run that they see going wrong.
/// It is audited with the caller's name, and the run's abort reason names them.
#[utoipa::path(
    post,
    path = "/rig/stop",
    tag = "rig",
    responses(
        (status = 200, description = "Stopped", body = Object),
        AuthErrors,
        Conflict,
        Refused,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn stop(
    State(state): State<AppState>,
    Operator(caller): Operator,
) -> Result<Json<serde_json::Value>, ApiError> {
    let holder = state.lease.current().map(|l| l.holder);
    state
        .control
        .ask(|r| Request::Stop(caller.name.clone(), r))
        .await?;
    Ok(Json(
        json!({ "stopped": true, "by": caller.name, "control_holder": holder }),
    ))
}

/// Body of `POST /rig/tare`.
#[derive(Debug, Deserialize, Default, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TareBody {
    /// Cells to tare: lc1, lc2, lc3 (default all).
    #[serde(default)]
    #[schema(value_type = Option<Vec<String>>)]
    pub cells: Option<Vec<LoadCellId>>,
}

/// `POST /rig/tare`: zero the load cells (recorded in the audit log and the run).
#[utoipa::path(
    post,
    path = "/rig/tare",
    tag = "rig",
    request_body(content = Option<TareBody>, content_type = "application/json"),
    responses(
        (status = 200, description = "Tared", body = Object),
        BadInput,
        AuthErrors,
        Conflict,
        BodyErrors,
        Refused,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn tare(
    State(state): State<AppState>,
    Operator(caller): Operator,
    req: axum::extract::Request,
) -> Result<Json<serde_json::Value>, ApiError> {
    state.lease.require(&caller)?;
    let body: TareBody = optional_json(req, state.config.max_body_bytes).await?;
    let cells = body.cells.unwrap_or_else(|| LoadCellId::ALL.to_vec());
    let records = state.control.ask(|r| Request::Tare(cells, r)).await?;
    Ok(Json(json!({ "tared": records })))
}

/// Body of `POST /rig/control`.
#[derive(Debug, Deserialize, Default, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ControlBody {
    /// How long to hold control (s, default from the config).
    #[serde(default)]
    #[schema(exclusive_minimum = 0, maximum = 86400)]
    pub ttl_s: Option<f64>,
}

/// `POST /rig/control`: take (or renew) control; 409 naming the holder if someone else has it.
#[utoipa::path(
    post,
    path = "/rig/control",
    tag = "rig",
    request_body(content = Option<ControlBody>, content_type = "application/json"),
    responses(
        (status = 200, description = "Control taken or renewed", body = Object),
        BadInput,
        AuthErrors,
        Conflict,
        BodyErrors,
        Refused,
    ),
    security(("token" = [])),
)]
pub async fn take_control(
    State(state): State<AppState>,
    Operator(caller): Operator,
    req: axum::extract::Request,
) -> Result<Json<serde_json::Value>, ApiError> {
    let body: ControlBody = optional_json(req, state.config.max_body_bytes).await?;
    let ttl = body.ttl_s.unwrap_or(state.config.control_lease_s);
    if !(ttl.is_finite() && ttl > 0.0 && ttl <= 86_400.0) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_value",
            format!("ttl_s = {ttl} must be in (0, 86400] s"),
        )
        .field("ttl_s"));
    }
    let lease = state
        .lease
        .take(&caller.name, Duration::from_secs_f64(ttl))?;
    Ok(Json(json!({ "control": lease })))
}

/// `DELETE /rig/control`: give control back.
#[utoipa::path(
    delete,
    path = "/rig/control",
    tag = "rig",
    responses(
        (status = 200, description = "Released", body = Object),
        AuthErrors,
        Conflict,
    ),
    security(("token" = [])),
)]
pub async fn release_control(
    State(state): State<AppState>,
    Operator(caller): Operator,
) -> Result<Json<serde_json::Value>, ApiError> {
    state.lease.release(&caller)?;
    Ok(Json(json!({ "control": null })))
}

/// `GET /rig/control`: who holds control.
#[utoipa::path(
    get,
    path = "/rig/control",
    tag = "rig",
    responses(
        (status = 200, description = "Who holds control", body = Object),
        AuthErrors,
    ),
    security(("token" = [])),
)]
pub async fn get_control(
    State(state): State<AppState>,
    Viewer(_): Viewer,
) -> Json<serde_json::Value> {
    Json(json!({ "control": state.lease.current() }))
}
