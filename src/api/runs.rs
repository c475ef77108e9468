//! `/runs`: start or queue a protocol, list and read runs, control the running one, events,
//! soft delete (the samples' export is [`super::samples`]).

use axum::Json;
use axum::extract::{Path, Query, Request, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use biax_protocols::plan::parse_and_validate;
use serde::Deserialize;
use serde_json::json;
use utoipa::IntoParams;

use super::AppState;
use super::responses::{
    AuthErrors, BadInput, BodyErrors, Conflict, NoSuchRun, Refused, Unavailable,
};
use crate::auth::{Admin, Operator, Viewer};
use crate::control::{Request as ControlRequest, RunAction};
use crate::http_error::{ApiError, ErrorEnvelope, body_text, to_json};
use crate::store::{RunFilter, RunId, RunStart, RunState};

/// Run a blocking store call off the async threads.
pub async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, crate::store::StoreError> + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::internal(format!("store task failed: {e}")))?
        .map_err(ApiError::from)
}

/// [`check_protocol`] on the heavy-work pool ([`super::HeavyWork`]): never on the async
/// workers, whose time the e-stop's answer needs.
pub async fn validate_protocol(
    state: &AppState,
    text: String,
) -> Result<biax_protocols::plan::Plan, ApiError> {
    let st = state.clone();
    state.heavy.run(move || check_protocol(&st, &text)).await?
}

/// Validate protocol JSON against the rig: 400 for malformed JSON or unknown fields, 422 for
/// a protocol the rig cannot run — with every problem in `details`.
pub fn check_protocol(
    state: &AppState,
    text: &str,
) -> Result<biax_protocols::plan::Plan, ApiError> {
    parse_and_validate(text, &state.ctx).map_err(|errors| {
        let first = errors.0.first().cloned();
        let syntax = biax_protocols::document::parse(text).is_err();
        let (status, code) = if syntax {
            (StatusCode::BAD_REQUEST, "invalid_protocol")
        } else {
            (StatusCode::UNPROCESSABLE_ENTITY, "protocol_violates_limits")
        };
        let mut e = ApiError::new(status, code, errors.to_string());
        match to_json("the protocol's problems", &errors.0) {
            Ok(details) => e = e.details(details),
            Err(encoding) => return encoding,
        }
        if let Some(f) = first {
            e = e.field(f.path);
        }
        e
    })
}

/// `POST /runs`: the body is a protocol; it is validated, stored and started (or queued
/// behind the running one). 201 with the run's id.
#[utoipa::path(
    post,
    path = "/runs",
    tag = "runs",
    request_body(
        content = super::openapi::ProtocolBody,
        description = super::openapi::PROTOCOL_BODY,
        content_type = "application/json",
    ),
    responses(
        (status = 201, description = "Run created and queued", body = Object),
        BadInput,
        AuthErrors,
        Conflict,
        BodyErrors,
        Refused,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn create(
    State(state): State<AppState>,
    Operator(caller): Operator,
    req: Request,
) -> Result<Response, ApiError> {
    state.lease.require(&caller)?;
    let text = body_text(req, state.config.max_body_bytes).await?;
    let plan = validate_protocol(&state, text).await?;
    queue_plan(&state, &caller, plan, false).await
}

/// Refuse a run the rig cannot start now, when nothing runs or waits (behind a running run it
/// is queued, and the queue waits, visibly, saying why).
fn refuse_on_this_rig(
    state: &AppState,
    snap: &crate::control::Snapshot,
    plan: &biax_protocols::plan::Plan,
) -> Result<(), ApiError> {
    // Refused before it exists: a run on readbacks that cannot be true would fail at its
    // first command.
    if let Some(why) = super::rig::not_ready_reason(snap) {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "rig_not_ready",
            why,
        ));
    }
    if snap.run.is_some() || !snap.queue.is_empty() {
        return Ok(());
    }
    // A run posted to a stopped rig would only wait for a reset the caller may not know is
    // needed: refused, naming the trip.
    use biax_rig::supervisor::SupervisorState;
    let why = match &snap.supervisor {
        SupervisorState::Tripped { reason } => Some(format!(
            "the safety supervisor has stopped the rig ({reason}): reset it (the Reset button, or POST /api/v1/rig/reset) before starting a run"
        )),
        SupervisorState::EmergencyStopped => Some(
            "the rig is emergency-stopped: reset it (the Reset button, or POST /api/v1/rig/reset) before starting a run".to_string(),
        ),
        SupervisorState::Overloaded { reason } => Some(format!(
            "a load cell is over its range ({reason}): jog the plates outward to take the load off, then start"
        )),
        _ => None,
    };
    if let Some(why) = why {
        return Err(ApiError::new(StatusCode::CONFLICT, "rig_stopped", why));
    }
    // Nor a run whose protocol needs a start the rig is not at (a closed box, a used
    // specimen): it would wait for a new specimen nobody asked for.
    let contents = crate::control::SpecimenInBox::contents(&snap.specimen);
    let unmet = biax_protocols::start::unmet(plan, &state.ctx, snap.sample.as_deref(), contents);
    if !unmet.is_empty() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "rig_not_at_start",
            biax_protocols::start::describe(&unmet),
        )
        .field("start")
        .details(json!(unmet)));
    }
    Ok(())
}

/// Store a validated plan as a new run and queue it (`first`: ahead of the waiting runs).
async fn queue_plan(
    state: &AppState,
    caller: &crate::auth::Caller,
    plan: biax_protocols::plan::Plan,
    first: bool,
) -> Result<Response, ApiError> {
    let snap = state.control.snapshot.borrow().clone();
    refuse_on_this_rig(state, &snap, &plan)?;
    let calibration_ids = match &snap.sample {
        Some(s) => s
            .load_cells
            .iter()
            .map(|r| format!("{} (tares: {})", r.calibration_id, r.tare_count))
            .collect(),
        None => state
            .rig
            .load_cells
            .iter()
            .map(|(c, _)| c.calibration.id.clone())
            .collect(),
    };
    let p = &plan.protocol;
    let start = RunStart {
        name: p.metadata.name.clone(),
        operator: if p.metadata.operator.is_empty() {
            caller.name.clone()
        } else {
            format!("{} (token {})", p.metadata.operator, caller.name)
        },
        tags: p.metadata.tags.clone(),
        backend: format!("{:?}", state.backend).to_lowercase(),
        software_version: format!("biax {}", env!("CARGO_PKG_VERSION")),
        // The run's provenance: a part that cannot be encoded refuses the run rather than
        // storing a run that cannot say what it ran.
        protocol: to_json("the run's protocol", p)?,
        rig_description: to_json("the rig description", &state.rig.description)?,
        calibration_ids,
        specimen: to_json("the run's specimen", &p.specimen)?,
    };
    let store = state.store.clone();
    let id = blocking(move || store.create_run(&start)).await?;
    let position = state
        .control
        .ask(|r| ControlRequest::Enqueue(id, Box::new(plan), first, r))
        .await?;
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, format!("/api/v1/runs/{}", id.0))],
        Json(
            json!({ "id": id.0, "state": "queued", "queue_position": position, "links": {
            "self": format!("/api/v1/runs/{}", id.0),
            "samples": format!("/api/v1/runs/{}/samples", id.0),
            "events": format!("/api/v1/runs/{}/events", id.0),
        } }),
        ),
    )
        .into_response())
}

/// The protocol of the newest run, for a new specimen asked for without one.
async fn last_protocol(state: &AppState) -> Result<biax_protocols::spec::Protocol, ApiError> {
    let store = state.store.clone();
    let newest = blocking(move || {
        store.list_runs(&RunFilter {
            limit: 1,
            ..RunFilter::default()
        })
    })
    .await?;
    let Some(run) = newest.items.first() else {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "no_specimen_known",
            "no run yet to take the specimen from: send the protocol whose specimen to fill (the body of POST /api/v1/rig/specimen)",
        ));
    };
    let id = run.id;
    let store = state.store.clone();
    let record = blocking(move || store.get_run(id)).await?;
    serde_json::from_value(record.start.protocol).map_err(|e| {
        ApiError::internal(format!(
            "the stored protocol of run {} cannot be read: {e}",
            id.0
        ))
    })
}

/// `POST /rig/specimen`: a fresh specimen, ahead of the waiting runs. The body is optional: a
/// protocol whose specimen and preparation are used (default: the newest run's). A short run
/// named "New specimen: …" takes the plates to the filling position, empties the box, tares
/// the load cells and fills the box (the simulated backends do both and make the protocol's
/// specimen; on the real rig the run pauses for the operator to empty the box, then to fill
/// it, each time going on with Resume).
#[utoipa::path(
    post,
    path = "/rig/specimen",
    tag = "rig",
    request_body(
        content = Object,
        description = "Optional: a protocol (JSON) whose specimen to fill",
        content_type = "application/json",
    ),
    responses(
        (status = 201, description = "The new-specimen run, queued first", body = Object),
        (status = 400, description = "Bad input: malformed JSON, unknown field", body = ErrorEnvelope),
        AuthErrors,
        (
            status = 409,
            description = "Conflict: control held by someone else or not taken, the rig stopped",
            body = ErrorEnvelope,
        ),
        BodyErrors,
        (
            status = 422,
            description = "The protocol is invalid, or there is no protocol to take the specimen from",
            body = ErrorEnvelope,
        ),
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn new_specimen(
    State(state): State<AppState>,
    Operator(caller): Operator,
    req: Request,
) -> Result<Response, ApiError> {
    state.lease.require(&caller)?;
    let text = body_text(req, state.config.max_body_bytes).await?;
    let source = if text.trim().is_empty() {
        last_protocol(&state).await?
    } else {
        // Checked whole (the rig's limits too): a specimen from a protocol that cannot run is
        // most likely not the one meant.
        validate_protocol(&state, text).await?.protocol
    };
    let fill = biax_protocols::spec::Protocol {
        metadata: biax_protocols::spec::Metadata {
            name: format!(
                "{}{}",
                crate::control::NEW_SPECIMEN_PREFIX,
                source.metadata.name
            ),
            operator: source.metadata.operator.clone(),
            notes: "plates to the filling position, load cells tared with the box empty, box filled as the specimen's preparation says".into(),
            tags: vec!["new_specimen".into()],
        },
        specimen: source.specimen,
        steps: vec![biax_protocols::spec::Step {
            label: Some("new specimen".into()),
            new_specimen: Some(biax_protocols::spec::NewSpecimen::default_tared()),
            ..Default::default()
        }],
        start: Default::default(),
    };
    let text = serde_json::to_string(&fill)
        .map_err(|e| ApiError::internal(format!("new specimen protocol: {e}")))?;
    let plan = validate_protocol(&state, text).await?;
    queue_plan(&state, &caller, plan, true).await
}

/// Query of `GET /runs`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Only runs in this state.
    #[param(value_type = Option<RunState>)]
    state: Option<String>,
    /// Only runs with this tag.
    tag: Option<String>,
    /// Substring of the powder name.
    specimen: Option<String>,
    /// Created at or after (YYYY-MM-DD or RFC 3339).
    from: Option<String>,
    /// Created before (YYYY-MM-DD or RFC 3339).
    to: Option<String>,
    /// Runs per page.
    #[param(minimum = 1, maximum = 1000)]
    limit: Option<u32>,
    /// Runs to skip.
    #[param(minimum = 0)]
    offset: Option<i64>,
    /// Deleted runs too.
    include_deleted: Option<bool>,
}

/// The run id in a path (`/runs/{id}`); checked by [`run_id`], which names the field.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Path)]
pub struct RunPath {
    /// Run id.
    #[param(value_type = i64, minimum = 1)]
    pub(super) id: String,
}

fn parse_time(field: &str, s: &str) -> Result<chrono::DateTime<chrono::Utc>, ApiError> {
    if let Ok(t) = chrono::DateTime::parse_from_rfc3339(s) {
        return Ok(t.with_timezone(&chrono::Utc));
    }
    if let Ok(d) = chrono::NaiveDate::parse_from_str(s, "%Y-%m-%d")
        && let Some(t) = d.and_hms_opt(0, 0, 0)
    {
        return Ok(t.and_utc());
    }
    Err(ApiError::bad_request(format!(
        "{field} = `{s}` is not a date (YYYY-MM-DD) or an RFC 3339 time"
    ))
    .field(field))
}

/// `GET /runs`: filter by state, tag, specimen, date; paginated.
#[utoipa::path(
    get,
    path = "/runs",
    tag = "runs",
    params(ListQuery),
    responses(
        (status = 200, description = "A page of runs", body = Object),
        BadInput,
        AuthErrors,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn list(
    State(state): State<AppState>,
    Viewer(_): Viewer,
    q: Result<Query<ListQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::bad_request(e.body_text()))?;
    let run_state = match &q.state {
        None => None,
        Some(s) => Some(
            RunState::ALL
                .into_iter()
                .find(|st| st.key() == s)
                .ok_or_else(|| {
                    ApiError::bad_request(format!(
                        "state = `{s}` is not a run state: expected one of {}",
                        RunState::ALL.map(|s| s.key()).join(", ")
                    ))
                    .field("state")
                })?,
        ),
    };
    let limit = q.limit.unwrap_or(50);
    if limit == 0 || limit > RunFilter::MAX_LIMIT {
        return Err(ApiError::bad_request(format!(
            "limit = {limit} must be in 1..={}",
            RunFilter::MAX_LIMIT
        ))
        .field("limit"));
    }
    let filter = RunFilter {
        state: run_state,
        tag: q.tag,
        specimen: q.specimen,
        created_from: q
            .from
            .as_deref()
            .map(|s| parse_time("from", s))
            .transpose()?,
        created_to: q.to.as_deref().map(|s| parse_time("to", s)).transpose()?,
        include_deleted: q.include_deleted.unwrap_or(false),
        limit,
        offset: u64::try_from(q.offset.unwrap_or(0))
            .map_err(|_| ApiError::bad_request("offset must be ≥ 0").field("offset"))?,
    };
    let store = state.store.clone();
    let page = blocking(move || store.list_runs(&filter)).await?;
    Ok(Json(to_json("the page of runs", &page)?))
}

pub(super) fn run_id(id: &str) -> Result<RunId, ApiError> {
    id.parse::<i64>()
        .ok()
        .filter(|v| *v > 0)
        .map(RunId)
        .ok_or_else(|| {
            ApiError::bad_request(format!("`{id}` is not a run id (a positive integer)"))
                .field("id")
        })
}

/// `GET /runs/{id}`.
#[utoipa::path(
    get,
    path = "/runs/{id}",
    tag = "runs",
    params(RunPath),
    responses(
        (status = 200, description = "The run", body = Object),
        BadInput,
        AuthErrors,
        NoSuchRun,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn get_one(
    State(state): State<AppState>,
    Viewer(_): Viewer,
    Path(RunPath { id }): Path<RunPath>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let id = run_id(&id)?;
    let store = state.store.clone();
    let record = blocking(move || store.get_run(id)).await?;
    let live = state
        .control
        .snapshot
        .borrow()
        .run
        .clone()
        .filter(|r| r.id == id.0);
    let mut v = to_json("the run record", &record)?;
    v["live"] = to_json("the run's live state", &live)?;
    Ok(Json(v))
}

async fn control_run(
    state: AppState,
    caller: crate::auth::Caller,
    id: String,
    action: RunAction,
) -> Result<Json<serde_json::Value>, ApiError> {
    let id = run_id(&id)?;
    state.lease.require(&caller)?;
    let store = state.store.clone();
    // 404 for runs that do not exist, 409 for runs that exist but are not running.
    blocking(move || store.run_state(id)).await?;
    let who = caller.name.clone();
    state
        .control
        .ask(|r| ControlRequest::Run(id, action, who, r))
        .await?;
    Ok(Json(
        json!({ "id": id.0, "requested": format!("{action:?}").to_lowercase() }),
    ))
}

/// `POST /runs/{id}/pause`.
#[utoipa::path(
    post,
    path = "/runs/{id}/pause",
    tag = "runs",
    params(RunPath),
    responses(
        (status = 200, description = "Pause requested", body = Object),
        BadInput,
        AuthErrors,
        NoSuchRun,
        Conflict,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn pause(
    State(state): State<AppState>,
    Operator(c): Operator,
    Path(RunPath { id }): Path<RunPath>,
) -> Result<Json<serde_json::Value>, ApiError> {
    control_run(state, c, id, RunAction::Pause).await
}

/// `POST /runs/{id}/resume`.
#[utoipa::path(
    post,
    path = "/runs/{id}/resume",
    tag = "runs",
    params(RunPath),
    responses(
        (status = 200, description = "Resume requested", body = Object),
        BadInput,
        AuthErrors,
        NoSuchRun,
        Conflict,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn resume(
    State(state): State<AppState>,
    Operator(c): Operator,
    Path(RunPath { id }): Path<RunPath>,
) -> Result<Json<serde_json::Value>, ApiError> {
    control_run(state, c, id, RunAction::Resume).await
}

/// `POST /runs/{id}/abort`.
#[utoipa::path(
    post,
    path = "/runs/{id}/abort",
    tag = "runs",
    params(RunPath),
    responses(
        (status = 200, description = "Abort requested", body = Object),
        BadInput,
        AuthErrors,
        NoSuchRun,
        Conflict,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn abort(
    State(state): State<AppState>,
    Operator(c): Operator,
    Path(RunPath { id }): Path<RunPath>,
) -> Result<Json<serde_json::Value>, ApiError> {
    control_run(state, c, id, RunAction::Abort).await
}

/// `GET /runs/{id}/events`.
#[utoipa::path(
    get,
    path = "/runs/{id}/events",
    tag = "runs",
    params(RunPath),
    responses(
        (status = 200, description = "The run's events", body = Object),
        BadInput,
        AuthErrors,
        NoSuchRun,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn events(
    State(state): State<AppState>,
    Viewer(_): Viewer,
    Path(RunPath { id }): Path<RunPath>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let id = run_id(&id)?;
    let store = state.store.clone();
    let (events, time_zero_s) = blocking(move || {
        store.get_run(id)?;
        Ok((store.events(id)?, store.run_time_zero(id)?))
    })
    .await?;
    // Time into the run beside the rig clock: from the first sample (or, before one is
    // stored, the first event).
    let t0 = time_zero_s.or(events.first().map(|e| e.time_s));
    let events = events
        .into_iter()
        .map(|e| {
            let t_run_s = t0.map(|t0| e.time_s - t0);
            let mut v = to_json("a run event", &e)?;
            v["t_run_s"] = json!(t_run_s);
            Ok(v)
        })
        .collect::<Result<Vec<serde_json::Value>, ApiError>>()?;
    Ok(Json(
        json!({ "id": id.0, "time_zero_s": t0, "events": events }),
    ))
}

/// Query of `DELETE /runs/{id}`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct DeleteQuery {
    /// Why, for the audit log.
    reason: Option<String>,
}

/// `DELETE /runs/{id}` (admin): soft delete, audited; the data stays.
#[utoipa::path(
    delete,
    path = "/runs/{id}",
    tag = "runs",
    params(RunPath, DeleteQuery),
    responses(
        (status = 200, description = "Soft-deleted (audited)", body = Object),
        BadInput,
        AuthErrors,
        NoSuchRun,
        Conflict,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn delete(
    State(state): State<AppState>,
    Admin(caller): Admin,
    Path(RunPath { id }): Path<RunPath>,
    q: Result<Query<DeleteQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::bad_request(e.body_text()))?;
    let id = run_id(&id)?;
    if state
        .control
        .snapshot
        .borrow()
        .run
        .as_ref()
        .is_some_and(|r| r.id == id.0)
    {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "run_active",
            format!("run {} is running: abort it first", id.0),
        ));
    }
    let store = state.store.clone();
    let reason = q.reason.unwrap_or_else(|| "no reason given".into());
    blocking(move || store.soft_delete(id, &caller.name, &reason)).await?;
    Ok(Json(json!({ "id": id.0, "deleted": true })))
}
