//! The control task: the one task that owns the rig. Each tick it samples, ticks the running
//! protocol's executor, applies its commands through the safety supervisor, hands recorded
//! samples to the store's writer (a non-blocking push into a bounded queue), publishes the
//! snapshot and the stream — and never awaits the store or a client. Requests (jog, tare, run
//! control) are served between ticks; the e-stop has its own signal that wakes the loop at once.
//!
//! The loop's state is one [`loop_::ControlLoop`] value; each of its jobs has a module of its
//! own: the loop and its ticks ([`loop_`]), operators' requests ([`requests`]), the e-stop
//! ([`estop`]), the running run ([`run`]), the queue and the start of the next run
//! ([`queue`]), the specimen in the box ([`specimen`]) and a new specimen's rig requests
//! ([`rig_requests`]), the snapshot ([`snapshot`]) and the loop's stalls ([`health`]).

mod error;
mod estop;
mod health;
mod loop_;
mod queue;
mod requests;
mod rig_requests;
mod run;
mod snapshot;
mod specimen;

use std::sync::Arc;
use std::time::Duration;

use biax_protocols::plan::Plan;
use biax_rig::calibration::TareRecord;
use biax_rig::supervisor::SupervisedRig;
use biax_rig::{LoadCellId, PlateId, Rig};
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tracing::error;

use crate::metrics::Metrics;
use crate::store::{RunId, Store, WriterConfig};
use crate::stream::StreamMsg;

pub use error::ControlError;
pub use estop::EstopSignal;
pub use health::LoopHealth;
pub use snapshot::{RunStatus, Snapshot};
pub use specimen::{Filling, NEW_SPECIMEN_PREFIX, PreparedRun, RunPrepare, SpecimenInBox};

/// An event's details as JSON for the stream and the run's events. A value serde cannot encode
/// is logged and recorded as such, never as a silent `null`: the control loop must go on.
pub(crate) fn event_details<T: serde::Serialize + ?Sized>(
    what: &str,
    value: &T,
) -> serde_json::Value {
    serde_json::to_value(value).unwrap_or_else(|e| {
        let message = format!("{what} cannot be encoded as JSON: {e}");
        error!(message = %message, "An event's details were lost.");
        serde_json::json!({ "encoding_error": message })
    })
}

/// What an operator can do to a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunAction {
    /// Pause.
    Pause,
    /// Resume.
    Resume,
    /// Abort (stop, keep data).
    Abort,
}

type Reply<T> = oneshot::Sender<Result<T, ControlError>>;

/// A request to the control task.
#[derive(Debug)]
pub enum Request {
    /// Queue a validated run (already created in the store); `true` puts it first in line
    /// (a new specimen goes before the runs waiting for it).
    Enqueue(RunId, Box<Plan>, bool, Reply<usize>),
    /// Pause, resume or abort a run.
    Run(RunId, RunAction, String, Reply<()>),
    /// Move one plate at a velocity for a bounded time (no run may be active).
    Jog(PlateId, f64, f64, Reply<()>),
    /// Stop all plates, aborting a running run (who pressed it, for the run's reason).
    Stop(String, Reply<()>),
    /// Reset the supervisor after a trip or an e-stop.
    Reset(Reply<()>),
    /// Tare load cells.
    Tare(Vec<LoadCellId>, Reply<Vec<(LoadCellId, TareRecord)>>),
    /// Stop motion, close the run as aborted ("shutdown"), flush, end the task.
    Shutdown(Reply<()>),
}

/// Handles to the control task.
#[derive(Debug, Clone)]
pub struct ControlHandle {
    /// The latest snapshot.
    pub snapshot: watch::Receiver<Snapshot>,
    /// Requests.
    pub requests: mpsc::Sender<Request>,
    /// The e-stop.
    pub estop: Arc<EstopSignal>,
    /// The stream.
    pub stream: broadcast::Sender<StreamMsg>,
}

impl ControlHandle {
    /// Send a request and wait for its answer.
    pub async fn ask<T>(&self, make: impl FnOnce(Reply<T>) -> Request) -> Result<T, ControlError> {
        let (tx, rx) = oneshot::channel();
        self.requests
            .send(make(tx))
            .await
            .map_err(|_| ControlError::Unavailable)?;
        rx.await.map_err(|_| ControlError::Unavailable)?
    }
}

/// How the control loop runs.
#[derive(Debug, Clone)]
pub struct LoopSettings {
    /// Ticks per second.
    pub rate_hz: f64,
    /// Messages the stream buffers per client.
    pub stream_capacity: usize,
    /// SCHED_FIFO priority of the loop's thread (None: normal scheduling).
    pub realtime_priority: Option<u8>,
    /// The rig's own clock, which the loop advances by one period at every tick: the twin's,
    /// whose time is the simulated time (the plates move only as far as the specimen has been
    /// simulated, so its loads never lag them). The loop then paces itself to real time only
    /// where the rig is faster. None: the rig reads the wall clock.
    pub rig_clock: Option<biax_rig::Clock>,
}

/// A tick that starts later than this fraction of the period after its deadline is counted
/// as late (`biax_loop_ticks_late_total`): 1 ms at 100 Hz.
const LATE_FRACTION: f64 = 0.1;

/// A plate whose readback is slower than this is at rest (for the e-stop's time to rest).
const AT_REST_M_PER_S: f64 = 1e-6;

/// tokio's timer grain: the loop wakes this long before a deadline and sleeps the rest precisely.
const TIMER_GRAIN: Duration = Duration::from_millis(2);

/// Start the control task.
pub fn spawn<R: Rig + 'static>(
    rig: SupervisedRig<R>,
    settings: LoopSettings,
    writer_config: WriterConfig,
    store: Store,
    metrics: Arc<Metrics>,
    filling: Filling,
) -> (ControlHandle, std::thread::JoinHandle<()>) {
    let (snap_tx, snap_rx) = watch::channel(Snapshot::at_start(
        rig.state().clone(),
        filling.initial.clone(),
    ));
    let (req_tx, req_rx) = mpsc::channel::<Request>(256);
    let (stream_tx, _) = broadcast::channel(settings.stream_capacity);
    let estop = Arc::new(EstopSignal::default());
    *metrics.rate_hz.lock().unwrap_or_else(|e| e.into_inner()) = settings.rate_hz;
    let handle = ControlHandle {
        snapshot: snap_rx,
        requests: req_tx,
        estop: estop.clone(),
        stream: stream_tx.clone(),
    };
    let control = loop_::ControlLoop::new(
        rig,
        loop_::Channels {
            requests: req_rx,
            estop,
            snapshot: snap_tx,
            stream: stream_tx,
        },
        loop_::Services {
            store,
            metrics,
            writer_config,
        },
        filling,
        settings.rate_hz,
        settings.rig_clock,
    );
    // The loop gets a thread and a runtime of its own: HTTP handlers and stream clients on the
    // daemon's runtime can never delay a tick by occupying its workers.
    let realtime = settings.realtime_priority;
    let task = std::thread::Builder::new()
        .name("biax-control".into())
        .spawn(move || {
            crate::realtime::raise_current_thread(realtime);
            match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt.block_on(control.run()),
                Err(e) => error!(message = "Cannot start the control loop's runtime.", error = %e),
            }
        })
        .unwrap_or_else(|e| panic!("cannot start the control thread: {e}"));
    (handle, task)
}

#[cfg(test)]
mod details_tests {
    #[test]
    fn details_serde_cannot_encode_are_recorded_as_such_not_as_null() {
        let mut map = std::collections::BTreeMap::new();
        map.insert((1, 2), "a tuple as a key");
        let v = super::event_details("a map", &map);
        let message = v["encoding_error"].as_str().unwrap_or_default();
        assert!(
            message.starts_with("a map cannot be encoded as JSON"),
            "{v}"
        );
        let ok = super::event_details("a number", &1.5);
        assert_eq!(ok, serde_json::json!(1.5));
    }
}
