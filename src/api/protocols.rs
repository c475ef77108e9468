//! `/protocols`: the examples and saved protocols, validation and dry runs.

use axum::Json;
use axum::extract::{Query, Request, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};

use super::AppState;
use super::responses::{
    AuthErrors, BadInput, BodyErrors, Conflict, Refused, Unauthenticated, Unavailable,
};
use super::runs::validate_protocol;
use crate::http_error::{ApiError, ErrorEnvelope, body_text};
use biax_protocols::executor::ExecState;

use crate::auth::{Operator, Role, Viewer};

/// The example protocols shipped with biax, by name.
pub const EXAMPLES: [(&str, &str); 4] = [
    (
        "uniaxial_x",
        include_str!("../../protocols/examples/uniaxial_x.json"),
    ),
    (
        "uniaxial_x_precompacted_z",
        include_str!("../../protocols/examples/uniaxial_x_precompacted_z.json"),
    ),
    (
        "stress_steps_with_holds",
        include_str!("../../protocols/examples/stress_steps_with_holds.json"),
    ),
    (
        "volume_preserving_shear",
        include_str!("../../protocols/examples/volume_preserving_shear.json"),
    ),
];

/// Query of `POST /protocols`.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SaveQuery {
    /// 1-64 letters, digits, _ or -.
    #[param(value_type = String, required = true, pattern = "^[A-Za-z0-9_-]{1,64}$")]
    name: Option<String>,
}

fn saved_dir(state: &AppState) -> std::path::PathBuf {
    state.config.data_dir.join("protocols")
}

/// `GET /protocols`: the examples plus saved ones.
#[utoipa::path(
    get,
    path = "/protocols",
    tag = "protocols",
    responses(
        (status = 200, description = "Examples and saved protocols", body = Object),
        AuthErrors,
    ),
    security(("token" = [])),
)]
pub async fn list(
    State(state): State<AppState>,
    Viewer(_): Viewer,
) -> Result<Json<Value>, ApiError> {
    let mut items: Vec<Value> = EXAMPLES
        .iter()
        .map(|(name, text)| {
            let protocol: Value = serde_json::from_str(text).unwrap_or(Value::Null);
            json!({ "name": name, "source": "example", "protocol": protocol })
        })
        .collect();
    let dir = saved_dir(&state);
    let saved = tokio::task::spawn_blocking(move || -> Vec<Value> {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return Vec::new();
        };
        let mut out: Vec<Value> = entries
            .flatten()
            .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
            .filter_map(|e| {
                let name = e.path().file_stem()?.to_string_lossy().to_string();
                let protocol: Value =
                    serde_json::from_str(&std::fs::read_to_string(e.path()).ok()?).ok()?;
                Some(json!({ "name": name, "source": "saved", "protocol": protocol }))
            })
            .collect();
        out.sort_by(|a, b| a["name"].as_str().cmp(&b["name"].as_str()));
        out
    })
    .await
    .unwrap_or_default();
    items.extend(saved);
    Ok(Json(json!({ "items": items })))
}

/// `POST /protocols?name=NAME`: validate and save a protocol under a name.
#[utoipa::path(
    post,
    path = "/protocols",
    tag = "protocols",
    params(SaveQuery),
    request_body(
        content = super::openapi::ProtocolBody,
        description = super::openapi::PROTOCOL_BODY,
        content_type = "application/json",
    ),
    responses(
        (status = 201, description = "Saved", body = Object),
        BadInput,
        AuthErrors,
        Conflict,
        BodyErrors,
        Refused,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn save(
    State(state): State<AppState>,
    Operator(_): Operator,
    req: Request,
) -> Result<Response, ApiError> {
    let name = Query::<SaveQuery>::try_from_uri(req.uri())
        .ok()
        .and_then(|q| q.0.name)
        .ok_or_else(|| {
            ApiError::bad_request("give the protocol a name: POST /api/v1/protocols?name=NAME")
                .field("name")
        })?;
    if name.is_empty()
        || name.len() > 64
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(ApiError::bad_request(format!(
            "name = `{name}`: use 1-64 letters, digits, `_` or `-`"
        ))
        .field("name"));
    }
    if EXAMPLES.iter().any(|(n, _)| *n == name) {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "name_taken",
            format!("`{name}` is an example's name"),
        )
        .field("name"));
    }
    let text = body_text(req, state.config.max_body_bytes).await?;
    let plan = validate_protocol(&state, text.clone()).await?;
    let dir = saved_dir(&state);
    let pretty = serde_json::to_string_pretty(&plan.protocol).unwrap_or(text);
    let path = dir.join(format!("{name}.json"));
    tokio::task::spawn_blocking(move || {
        std::fs::create_dir_all(&dir)?;
        std::fs::write(&path, pretty)
    })
    .await
    .map_err(|e| ApiError::internal(e.to_string()))?
    .map_err(|e| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "storage_failed",
            format!("saving the protocol failed: {e}"),
        )
    })?;
    Ok((
        StatusCode::CREATED,
        Json(json!({ "name": name, "saved": true })),
    )
        .into_response())
}

/// `POST /protocols/validate`: 200 with a summary, or the errors (400/422).
#[utoipa::path(
    post,
    path = "/protocols/validate",
    tag = "protocols",
    request_body(
        content = super::openapi::ProtocolBody,
        description = super::openapi::PROTOCOL_BODY,
        content_type = "application/json",
    ),
    responses(
        (status = 200, description = "Valid", body = Object),
        BadInput,
        AuthErrors,
        BodyErrors,
        Refused,
    ),
    security(("token" = [])),
)]
pub async fn validate(
    State(state): State<AppState>,
    Viewer(_): Viewer,
    req: Request,
) -> Result<Json<Value>, ApiError> {
    let text = body_text(req, state.config.max_body_bytes).await?;
    let plan = validate_protocol(&state, text).await?;
    Ok(Json(json!({
        "valid": true,
        "name": plan.protocol.metadata.name,
        "steps": plan.protocol.steps.len(),
        "expanded_steps": plan.steps.len(),
        "labels": plan.steps.iter().map(|s| s.label.clone()).collect::<Vec<_>>(),
    })))
}

/// `POST /protocols/dry-run`: run it on the kinematic simulator (stepped clock) and report
/// predicted duration, peak stresses, final void ratio and limit hits.
#[utoipa::path(
    post,
    path = "/protocols/dry-run",
    tag = "protocols",
    request_body(
        content = super::openapi::ProtocolBody,
        description = super::openapi::PROTOCOL_BODY,
        content_type = "application/json",
    ),
    responses(
        (
            status = 200,
            description = "Predicted outcome on the kinematic simulator",
            body = Object,
        ),
        BadInput,
        Unauthenticated,
        (
            status = 403,
            description = "The token's role is not enough, or (`dry_run_too_long`) a caller below operator asked for a dry run longer than 600 s of rig time",
            body = ErrorEnvelope,
        ),
        BodyErrors,
        Refused,
        (
            status = 429,
            description = "`dry_runs_busy`: 2 dry runs are simulating already; retry when one has finished",
            body = ErrorEnvelope,
        ),
    ),
    security(("token" = [])),
)]
pub async fn dry_run(
    State(state): State<AppState>,
    Viewer(caller): Viewer,
    req: Request,
) -> Result<Json<Value>, ApiError> {
    // Taken before anything else, and held by the simulation itself (not by this request: a
    // client that goes away must not free its slot while its dry run still simulates).
    let slot = state.dry_runs.clone().try_acquire_owned().map_err(|_| {
        ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "dry_runs_busy",
            format!(
                "{DRY_RUN_CONCURRENCY} dry runs are simulating already; retry when one has finished"
            ),
        )
    })?;
    let max_s = dry_run_max_s(caller.role);
    let text = body_text(req, state.config.max_body_bytes).await?;
    let plan = validate_protocol(&state, text).await?;
    let rig = state.rig.clone();
    let report = state
        .heavy
        .run(move || {
            let _slot = slot;
            biax_dry_run::dry_run(&rig, plan, max_s)
        })
        .await?
        .map_err(|e| {
            ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "dry_run_failed",
                e.message().to_string(),
            )
        })?;
    let stopped_at_the_cap = report.final_state == ExecState::Aborted && report.duration_s >= max_s;
    if stopped_at_the_cap && max_s < DRY_RUN_MAX_S {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "dry_run_too_long",
            format!(
                "this protocol runs longer than the {VIEWER_DRY_RUN_MAX_S} s of rig time a viewer's dry run may simulate; an operator's token dry-runs up to {DRY_RUN_MAX_S} s"
            ),
        ));
    }
    Ok(Json(crate::http_error::to_json(
        "the dry run's report",
        &report,
    )?))
}

/// Dry runs simulating at once, whoever posts them: each holds a heavy-work turn for as long
/// as it simulates, so more are refused at once (429) rather than queued behind them.
pub const DRY_RUN_CONCURRENCY: usize = 2;

/// The most rig time (s) a dry run simulates (an operator's, an admin's).
pub const DRY_RUN_MAX_S: f64 = 6.0 * 3600.0;

/// The most rig time (s) a viewer's dry run simulates: a role that cannot run a protocol
/// cannot occupy the machine with simulating one either.
pub const VIEWER_DRY_RUN_MAX_S: f64 = 600.0;

/// The rig time a dry run may simulate for a caller of `role`.
fn dry_run_max_s(role: Role) -> f64 {
    if role >= Role::Operator {
        DRY_RUN_MAX_S
    } else {
        VIEWER_DRY_RUN_MAX_S
    }
}

/// `GET /protocols/schema`: the JSON Schema of the protocol language.
#[utoipa::path(
    get,
    path = "/protocols/schema",
    tag = "protocols",
    responses(
        (status = 200, description = "JSON Schema of the protocol language", body = Object),
        AuthErrors,
    ),
    security(("token" = [])),
)]
pub async fn schema(Viewer(_): Viewer) -> Json<Value> {
    Json(biax_protocols::spec::json_schema())
}
