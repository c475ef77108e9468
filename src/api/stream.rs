//! `GET /stream`: server-sent events. Samples are decimated to the client's rate (`rate_hz`,
//! default 10); run state changes, supervisor events and alarms always pass. A client that
//! falls behind gets a `dropped` message with the count and then resumes; it never slows the
//! control loop or the other clients.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use axum::extract::{Query, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use serde::Deserialize;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::BroadcastStream;
use tokio_stream::wrappers::errors::BroadcastStreamRecvError;
use utoipa::IntoParams;

use super::AppState;
use super::responses::{AuthErrors, BadInput};
use crate::auth::Viewer;
use crate::http_error::ApiError;
use crate::metrics::Metrics;
use crate::stream::StreamBody;

/// Query of `GET /stream`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct StreamQuery {
    /// Largest sample rate forwarded (Hz, 0 < rate ≤ 1000; default 10).
    #[param(exclusive_minimum = 0, maximum = 1000)]
    rate_hz: Option<f64>,
    /// Token, for EventSource (which cannot set headers).
    // Read by the authentication (`crate::auth::secret_of`) before the handler runs.
    #[allow(dead_code)]
    access_token: Option<String>,
}

/// Counts a connected client while it lives.
struct ClientGuard(Arc<Metrics>);

impl Drop for ClientGuard {
    fn drop(&mut self) {
        self.0.stream_clients.fetch_sub(1, Ordering::Relaxed);
    }
}

/// `GET /stream`.
#[utoipa::path(
    get,
    path = "/stream",
    tag = "stream",
    params(StreamQuery),
    responses(
        (
            status = 200,
            description = "Server-sent events: hello, sample, run, supervisor, alarm, dropped",
            content_type = "text/event-stream",
            body = String,
        ),
        BadInput,
        AuthErrors,
    ),
    security(("token" = [])),
)]
pub async fn stream(
    State(state): State<AppState>,
    Viewer(_): Viewer,
    q: Result<Query<StreamQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Sse<impl tokio_stream::Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::bad_request(e.body_text()))?;
    let rate = q.rate_hz.unwrap_or(10.0);
    if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
        return Err(
            ApiError::bad_request(format!("rate_hz = {rate}: must be in (0, 1000]"))
                .field("rate_hz"),
        );
    }
    let min_gap_s = 1.0 / rate;
    let metrics = state.metrics.clone();
    metrics.stream_clients.fetch_add(1, Ordering::Relaxed);
    let guard = ClientGuard(metrics.clone());
    let mut last_sample_t = f64::NEG_INFINITY;
    let rx = state.control.stream.subscribe();
    let hello = Event::default().event("hello").data(
        serde_json::json!({ "rate_hz": rate, "message": "biax live stream: sample, run, supervisor, alarm, dropped" }).to_string(),
    );
    let events = BroadcastStream::new(rx).filter_map(move |msg| {
        let _keep = &guard;
        match msg {
            Ok(m) => {
                if let StreamBody::Sample(s, _) = &m.body {
                    if s.time_s - last_sample_t < min_gap_s - 1e-9 {
                        return None;
                    }
                    last_sample_t = s.time_s;
                }
                Some(Ok(Event::default()
                    .event(m.kind())
                    .id(m.seq.to_string())
                    .data(m.data())))
            }
            Err(BroadcastStreamRecvError::Lagged(n)) => {
                metrics.stream_drops.fetch_add(n, Ordering::Relaxed);
                Some(Ok(Event::default()
                    .event("dropped")
                    .data(serde_json::json!({ "dropped": n }).to_string())))
            }
        }
    });
    let all = tokio_stream::once(Ok(hello)).chain(events);
    Ok(Sse::new(all).keep_alive(KeepAlive::default()))
}
