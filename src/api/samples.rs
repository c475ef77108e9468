//! `GET /runs/{id}/samples`: a run's stored samples, streamed as CSV (units in the header)
//! or JSON while the store reads them, never buffered whole.

use std::io::Write;

use axum::body::Body;
use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use tokio::sync::mpsc;
use utoipa::IntoParams;

use super::AppState;
use super::responses::{AuthErrors, BadInput, NoSuchRun, Unavailable};
use super::runs::{RunPath, blocking, run_id};
use crate::auth::Viewer;
use crate::http_error::ApiError;
use crate::store::SampleRange;

/// Export formats of `GET /runs/{id}/samples`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, utoipa::ToSchema)]
#[schema(rename_all = "snake_case")]
pub enum ExportFormat {
    /// CSV with units in the header.
    Csv,
    /// One JSON document.
    Json,
}

impl ExportFormat {
    /// The format a `format=` value names (default CSV), or a 400 naming the field.
    fn from_query(value: Option<&str>) -> Result<ExportFormat, ApiError> {
        match value.unwrap_or("csv") {
            "csv" => Ok(ExportFormat::Csv),
            "json" => Ok(ExportFormat::Json),
            other => Err(ApiError::bad_request(format!(
                "format = `{other}`: expected csv or json"
            ))
            .field("format")),
        }
    }
}

/// Query of `GET /runs/{id}/samples`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct SamplesQuery {
    /// csv (default) or json.
    #[param(value_type = Option<ExportFormat>)]
    format: Option<String>,
    /// From this time into the run (s, relative to its first sample).
    from: Option<f64>,
    /// To this time into the run (s).
    to: Option<f64>,
    /// Keep every n-th sample.
    #[param(minimum = 1)]
    every: Option<i64>,
}

/// A `Write` that sends chunks into a channel: the response body streams while the store
/// reads, so an export of any length uses constant memory.
struct ChannelWriter {
    tx: mpsc::Sender<Result<Vec<u8>, std::io::Error>>,
    buf: Vec<u8>,
}

impl Write for ChannelWriter {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.buf.extend_from_slice(data);
        if self.buf.len() >= 64 * 1024 {
            self.flush()?;
        }
        Ok(data.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        if !self.buf.is_empty() {
            let chunk = std::mem::take(&mut self.buf);
            self.tx.blocking_send(Ok(chunk)).map_err(|_| {
                std::io::Error::new(std::io::ErrorKind::BrokenPipe, "client went away")
            })?;
        }
        Ok(())
    }
}

/// `GET /runs/{id}/samples?format=csv|json&from=&to=&every=`: streamed.
#[utoipa::path(
    get,
    path = "/runs/{id}/samples",
    tag = "runs",
    params(RunPath, SamplesQuery),
    responses(
        (
            status = 200,
            description = "The samples, streamed (CSV with units in the header, or JSON)",
            content_type = "text/csv",
            body = String,
        ),
        BadInput,
        AuthErrors,
        NoSuchRun,
        Unavailable,
    ),
    security(("token" = [])),
)]
pub async fn samples(
    State(state): State<AppState>,
    Viewer(_): Viewer,
    Path(RunPath { id }): Path<RunPath>,
    q: Result<Query<SamplesQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::bad_request(e.body_text()))?;
    let id = run_id(&id)?;
    let format = ExportFormat::from_query(q.format.as_deref())?;
    let every = q.every.unwrap_or(1);
    let Ok(every) = u64::try_from(every) else {
        return Err(ApiError::bad_request("every must be ≥ 1").field("every"));
    };
    if every == 0 {
        return Err(
            ApiError::bad_request("every = 0: keep every n-th sample, n ≥ 1").field("every"),
        );
    }
    for (name, v) in [("from", q.from), ("to", q.to)] {
        if let Some(v) = v
            && !v.is_finite()
        {
            return Err(
                ApiError::bad_request(format!("{name} = {v} is not a number of seconds"))
                    .field(name),
            );
        }
    }
    let store = state.store.clone();
    let record = blocking(move || store.get_run(id)).await?;
    let t0 = record.first_sample_time_s.unwrap_or(0.0);
    let range = SampleRange {
        from_time_s: q.from.map(|f| t0 + f),
        to_time_s: q.to.map(|t| t0 + t),
        from_sequence: None,
        to_sequence: None,
    };
    let (tx, rx) = mpsc::channel::<Result<Vec<u8>, std::io::Error>>(8);
    let store = state.store.clone();
    let json = format == ExportFormat::Json;
    tokio::task::spawn_blocking(move || {
        let mut w = ChannelWriter {
            tx: tx.clone(),
            buf: Vec::with_capacity(64 * 1024),
        };
        let r = if json {
            store.write_json(id, range, every, &mut w)
        } else {
            store.write_csv(id, range, every, &mut w)
        };
        let r = r
            .map_err(|e| std::io::Error::other(e.to_string()))
            .and_then(|_| w.flush());
        if let Err(e) = r {
            let _ = tx.blocking_send(Err(e));
        }
    });
    let stream = tokio_stream::wrappers::ReceiverStream::new(rx);
    let (ctype, ext) = if json {
        ("application/json", "json")
    } else {
        ("text/csv; charset=utf-8", "csv")
    };
    Ok((
        [
            (header::CONTENT_TYPE, ctype.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"run-{}.{ext}\"", id.0),
            ),
        ],
        Body::from_stream(stream),
    )
        .into_response())
}
