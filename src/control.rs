//! The control task: the one task that owns the rig. Each tick it samples, ticks the running
//! protocol's executor, applies its commands through the safety supervisor, hands recorded
//! samples to the store's writer (a non-blocking push into a bounded queue), publishes the
//! snapshot and the stream — and never awaits the store or a client. Requests (jog, tare, run
//! control) are served between ticks; the e-stop has its own signal that wakes the loop at once.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use biax_protocols::executor::{ExecEvent, ExecState, Executor, ExecutorConfig, RigRequest};
use biax_protocols::plan::{Plan, RigContext};
use biax_rig::calibration::TareRecord;
use biax_rig::supervisor::{SupervisedRig, SupervisorState};
use biax_rig::{AxisCommand, LoadCellId, PlateCommand, PlateId, Rig, Sample, SpecimenMass};
use serde::Serialize;
use serde_json::json;
use tokio::sync::{Notify, broadcast, mpsc, oneshot, watch};
use tracing::{error, info, warn};

use crate::metrics::Metrics;
use crate::store::{RunEvent, RunId, RunState, RunStop, RunWriter, Store, WriterConfig};
use crate::stream::{StreamBody, StreamMsg};

/// Why the control task refused a request.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlError {
    /// Not now (a run is active, the rig is stopped by the supervisor, ...): 409.
    Conflict(String),
    /// No such run: 404.
    NotFound(String),
    /// The rig refused (limits, faults): 422 with the rig's message.
    Rig(String),
    /// The control task is gone: 503.
    Unavailable,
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

/// The e-stop: a flag and a wake-up that bypass the request queue.
#[derive(Debug, Default)]
pub struct EstopSignal {
    pending: AtomicBool,
    notify: Notify,
    requested_at: std::sync::Mutex<Option<Instant>>,
    /// Bumped each time an e-stop has been carried out.
    done: AtomicU64,
    done_notify: Notify,
}

impl EstopSignal {
    /// Ask for an emergency stop; returns once it has been commanded (or after `wait`).
    pub async fn trigger(&self, wait: Duration) -> bool {
        let before = self.done.load(Ordering::Acquire);
        {
            let mut at = self.requested_at.lock().unwrap_or_else(|e| e.into_inner());
            at.get_or_insert_with(Instant::now);
        }
        self.pending.store(true, Ordering::Release);
        self.notify.notify_one();
        let deadline = tokio::time::Instant::now() + wait;
        loop {
            let notified = self.done_notify.notified();
            if self.done.load(Ordering::Acquire) != before {
                return true;
            }
            if tokio::time::timeout_at(deadline, notified).await.is_err() {
                return self.done.load(Ordering::Acquire) != before;
            }
        }
    }
}

/// The active run, as the snapshot shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunStatus {
    /// The run.
    pub id: i64,
    /// The executor's state.
    pub state: ExecState,
    /// Index of the current step.
    pub step: Option<usize>,
    /// Its label.
    pub step_label: Option<String>,
    /// Samples handed to the store.
    pub samples_recorded: u64,
}

/// Log that a run ended and tell the stream's clients.
fn announce_end(run: RunId, stop: &RunStop, publish: &mut impl FnMut(StreamBody)) {
    info!(message = "Run ended.", run = run.0, state = ?stop.state, reason = %stop.reason);
    publish(StreamBody::Event(
        "run",
        Arc::new(
            json!({ "run_id": run.0, "state": stop.state, "reason": stop.reason, "fault": stop.fault }),
        ),
    ));
}

/// What the control task publishes after every tick.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// The latest sample.
    pub sample: Option<Arc<Sample>>,
    /// The supervisor's state.
    pub supervisor: SupervisorState,
    /// The running run.
    pub run: Option<RunStatus>,
    /// Runs waiting, in order.
    pub queue: Vec<i64>,
    /// Ticks so far.
    pub ticks: u64,
    /// The last sampling error.
    pub last_error: Option<String>,
    /// Why the next queued run does not start (the rig is tripped, e-stopped or not ready:
    /// the queue waits for a reset; or not where the run's protocol must start: it waits for
    /// a new specimen).
    pub queue_waiting: Option<String>,
    /// The specimen in the box (None: an empty box, or on the real rig none recorded yet).
    pub specimen: Option<SpecimenInBox>,
    /// Stalls of the control loop.
    pub loop_health: LoopHealth,
}

/// The specimen in the box, as the daemon knows it: what filled it and how many runs have
/// compacted it since. An idle rig shows this, so a value that stays is explained.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpecimenInBox {
    /// What it is: the protocol it was made for, or the rig file's simulated powder.
    pub name: String,
    /// The protocol's `powder`.
    pub powder: Option<String>,
    /// The run that filled it (None: filled when the daemon started).
    pub filled_by_run: Option<i64>,
    /// Runs that compacted it since it was filled.
    pub runs_since_filled: u32,
    /// One line for operators.
    pub summary: String,
    /// Its mass and particle density where known (void ratio).
    #[serde(skip)]
    pub mass: Option<SpecimenMass>,
}

impl SpecimenInBox {
    /// Filled by run `run` for protocol `plan`.
    fn filled(run: RunId, plan: &Plan, mass: SpecimenMass) -> Self {
        let p = &plan.protocol;
        // A new-specimen run is named after the protocol it made the specimen for.
        let name = &p.metadata.name;
        let name = name.strip_prefix(NEW_SPECIMEN_PREFIX).unwrap_or(name);
        let mut s = SpecimenInBox {
            name: name.to_string(),
            powder: Some(p.specimen.powder.clone()),
            filled_by_run: Some(run.0),
            runs_since_filled: 0,
            summary: String::new(),
            mass: Some(mass),
        };
        s.describe();
        s
    }

    /// The rig file's simulated powder, in the box when a simulator starts.
    pub fn at_start_up(name: &str) -> Self {
        let mut s = SpecimenInBox {
            name: name.to_string(),
            powder: None,
            filled_by_run: None,
            runs_since_filled: 0,
            summary: String::new(),
            mass: None,
        };
        s.describe();
        s
    }

    fn describe(&mut self) {
        let by = match self.filled_by_run {
            Some(r) => format!("filled by run {r}"),
            None => "filled at start-up".to_string(),
        };
        let used = match self.runs_since_filled {
            0 => "fresh (no run has compacted it)".to_string(),
            n => format!("compacted by {n} run(s) since"),
        };
        let powder = self
            .powder
            .as_deref()
            .map(|p| format!(" ({p})"))
            .unwrap_or_default();
        self.summary = format!("{}{powder}, {by}; {used}", self.name);
    }

    /// What a protocol's start requirements see of the box.
    pub fn contents(specimen: &Option<SpecimenInBox>) -> biax_protocols::start::BoxContents {
        use biax_protocols::start::BoxContents;
        match specimen {
            Some(s) if s.runs_since_filled == 0 => BoxContents::Fresh,
            Some(s) => BoxContents::Used(s.runs_since_filled),
            None => BoxContents::Unknown,
        }
    }

    /// A run's start may replace it with the run's own specimen: nothing is in the box, or only
    /// the start-up powder no run has touched (it stands for "whatever the protocol says").
    fn replaceable(specimen: &Option<SpecimenInBox>) -> bool {
        specimen
            .as_ref()
            .is_none_or(|s| s.filled_by_run.is_none() && s.runs_since_filled == 0)
    }
}

/// The name of a new-specimen run (`POST /rig/specimen`) starts with this.
pub const NEW_SPECIMEN_PREFIX: &str = "New specimen: ";

/// How long the control loop went without a tick, against the supervisor's watchdog.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LoopHealth {
    /// The supervisor's largest allowed gap between samples (s).
    pub watchdog_s: f64,
    /// Gaps longer than that since the daemon started.
    pub stalls: u64,
    /// The last such gap (s).
    pub last_stall_s: Option<f64>,
    /// How long ago it was (s).
    pub last_stall_ago_s: Option<f64>,
    /// For operators, while the last stall is recent (10 min): how long, and why it matters.
    pub message: Option<String>,
    #[serde(skip)]
    last_stall_at: Option<Instant>,
}

/// A stall is shown to operators for this long after it happened.
const STALL_SHOWN_FOR: Duration = Duration::from_secs(600);

impl LoopHealth {
    fn record_gap(&mut self, gap_s: f64, at: Instant) {
        if self.watchdog_s > 0.0 && gap_s > self.watchdog_s {
            self.stalls += 1;
            self.last_stall_s = Some(gap_s);
            self.last_stall_at = Some(at);
        }
    }

    fn refresh(&mut self) {
        let ago = self.last_stall_at.map(|t| t.elapsed());
        self.last_stall_ago_s = ago.map(|d| d.as_secs_f64());
        self.message = match (self.last_stall_s, ago) {
            (Some(gap), Some(ago)) if ago < STALL_SHOWN_FOR => Some(format!(
                "The control loop stalled for {gap:.2} s {:.0} s ago (the watchdog allows {:.2} s; {} stall(s) since start). For that long nothing watched the loads or corrected the plates: during a run the supervisor stops the rig. The machine is too busy for the control loop: run the release build (cargo run --release), stop other heavy work, or give the daemon real-time priority (CAP_SYS_NICE).",
                ago.as_secs_f64(),
                self.watchdog_s,
                self.stalls
            )),
            _ => None,
        };
    }
}

/// What the loop keeps besides the rig and the runs, for the snapshot.
#[derive(Debug, Default)]
struct LoopStatus {
    ticks: u64,
    last_error: Option<String>,
    specimen: Option<SpecimenInBox>,
    health: LoopHealth,
}

/// How a backend fills the box: the preparation of each run's specimen, and what is in the
/// box when the daemon starts.
pub struct Filling {
    /// Prepares a run's specimen (None: the real rig, filled by hand).
    pub prepare: Option<RunPrepare>,
    /// Takes the specimen out of the box (None: the real rig, emptied by hand).
    pub empty: Option<Arc<dyn Fn() + Send + Sync>>,
    /// The specimen in the box at start-up.
    pub initial: Option<SpecimenInBox>,
}

impl std::fmt::Debug for Filling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Filling")
            .field("prepare", &self.prepare.is_some())
            .field("empty", &self.empty.is_some())
            .field("initial", &self.initial)
            .finish()
    }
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

/// A tick that starts later than this fraction of the period after its deadline is counted
/// as late (`biax_loop_ticks_late_total`): 1 ms at 100 Hz.
const LATE_FRACTION: f64 = 0.1;

/// A plate whose readback is slower than this is at rest (for the e-stop's time to rest).
const AT_REST_M_PER_S: f64 = 1e-6;

/// tokio's timer grain: the loop wakes this long before a deadline and sleeps the rest precisely.
const TIMER_GRAIN: Duration = Duration::from_millis(2);

/// Prepares a run's specimen off the control loop, while its writer starts (simulated backends
/// fill the box here; the twin builds and precompacts a DEM packing, which takes seconds). An
/// error faults the run with its message before any motion.
pub type RunPrepare = Arc<dyn Fn(RunId, &Plan) -> Result<PreparedRun, String> + Send + Sync>;

/// What [`RunPrepare`] made, applied on the loop when the run starts.
pub struct PreparedRun {
    /// Fills the box (quick: swaps the prepared specimen in).
    pub install: Box<dyn FnOnce() + Send>,
    /// The mass of powder in the box where the backend determines it (the twin's packing),
    /// instead of the protocol's stated mass.
    pub mass: Option<SpecimenMass>,
    /// Events for the run's record: (kind, message, value).
    pub events: Vec<(String, String, serde_json::Value)>,
}

impl std::fmt::Debug for PreparedRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PreparedRun")
            .field("mass", &self.mass)
            .field("events", &self.events)
            .finish_non_exhaustive()
    }
}

struct ActiveRun {
    id: RunId,
    exec: Executor,
    writer: RunWriter,
    recorded: u64,
    /// Who aborted it and how ("by olga", "stop pressed by otto"), for the stop record.
    abort_reason: Option<String>,
    /// The prepared specimen a `new_specimen` step fills in when it asks.
    fill: Option<PreparedRun>,
    /// The mass the protocol states, for a box filled by hand.
    stated_mass: SpecimenMass,
    /// Whether a step other than `new_specimen` ran: the specimen was compacted.
    used_specimen: bool,
}

impl ActiveRun {
    fn abort(&mut self, reason: String) {
        self.exec.abort(reason.clone());
        self.abort_reason.get_or_insert(reason);
    }
}

/// How the control loop runs.
#[derive(Debug, Clone, Copy)]
pub struct LoopSettings {
    /// Ticks per second.
    pub rate_hz: f64,
    /// Messages the stream buffers per client.
    pub stream_capacity: usize,
    /// SCHED_FIFO priority of the loop's thread (None: normal scheduling).
    pub realtime_priority: Option<u8>,
}

/// Start the control task.
pub fn spawn<R: Rig + 'static>(
    rig: SupervisedRig<R>,
    settings: LoopSettings,
    writer_config: WriterConfig,
    store: Store,
    metrics: Arc<Metrics>,
    filling: Filling,
) -> (ControlHandle, std::thread::JoinHandle<()>) {
    let Filling {
        prepare,
        empty,
        initial: initial_specimen,
    } = filling;
    let LoopSettings {
        rate_hz,
        stream_capacity,
        realtime_priority,
    } = settings;
    let initial = Snapshot {
        sample: None,
        supervisor: rig.state().clone(),
        run: None,
        queue: Vec::new(),
        ticks: 0,
        last_error: None,
        queue_waiting: None,
        specimen: initial_specimen.clone(),
        loop_health: LoopHealth::default(),
    };
    let (snap_tx, snap_rx) = watch::channel(initial);
    let (req_tx, mut req_rx) = mpsc::channel::<Request>(256);
    let (stream_tx, _) = broadcast::channel(stream_capacity);
    let estop = Arc::new(EstopSignal::default());
    *metrics.rate_hz.lock().unwrap_or_else(|e| e.into_inner()) = rate_hz;
    let handle = ControlHandle {
        snapshot: snap_rx,
        requests: req_tx,
        estop: estop.clone(),
        stream: stream_tx.clone(),
    };
    let ctx = RigContext::from_rig(rig.description());
    let backend = format!("{:?}", rig.description().description.rig.backend).to_lowercase();
    // The loop gets a thread and a runtime of its own: HTTP handlers and stream clients on the
    // daemon's runtime can never delay a tick by occupying its workers.
    let thread = std::thread::Builder::new().name("biax-control".into());
    let body = async move {
        let mut rig = rig;
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        // Ticks are scheduled on absolute deadlines. tokio's timer has a 1 ms grain, so the
        // loop sleeps on it until just before the deadline and then on the OS clock (tens of
        // µs) for the rest; a missed deadline is skipped, not caught up.
        let mut next_tick = Instant::now() + period;
        let mut seq = 0u64;
        let mut publish = |body: StreamBody| {
            seq += 1;
            let _ = stream_tx.send(StreamMsg { seq, body });
        };
        let mut queue: VecDeque<(RunId, Box<Plan>)> = VecDeque::new();
        type Started = Result<(RunWriter, Option<PreparedRun>), String>;
        let mut starting: Option<(RunId, Box<Plan>, oneshot::Receiver<Started>)> = None;
        let mut active: Option<ActiveRun> = None;
        // An operator's pause or abort that arrived while the run's writer was being started:
        // applied as soon as the executor exists.
        let mut pending: Option<(RunId, RunAction, String)> = None;
        let mut finishing: Vec<tokio::task::JoinHandle<()>> = Vec::new();
        let mut status = LoopStatus {
            specimen: initial_specimen,
            health: LoopHealth {
                watchdog_s: rig
                    .description()
                    .description
                    .control
                    .supervisor
                    .max_sample_gap_s,
                ..LoopHealth::default()
            },
            ..LoopStatus::default()
        };
        let mut last_tick_at: Option<Instant> = None;
        let mut last_sample: Option<Arc<Sample>> = None;
        // When the e-stop being carried out was requested, until every plate reads at rest.
        let mut estop_rest_pending: Option<Instant> = None;
        // The wait of the next queued run last announced, so it is said once.
        let mut announced_wait: Option<String> = None;
        info!(message = "Control task started.", rate_hz, backend = %backend);

        // Close a run in the store off the loop (flushing may take a moment).
        let finish = |mut run: ActiveRun,
                      stop: RunStop,
                      finishing: &mut Vec<tokio::task::JoinHandle<()>>| {
            let id = run.id;
            finishing.push(tokio::task::spawn_blocking(move || {
                if let Err(e) = run.writer.finish(stop) {
                    error!(message = "Closing the run in the store failed.", run = id.0, error = %e);
                }
            }));
        };

        loop {
            let scheduled = tokio::select! {
                biased;
                _ = estop.notify.notified() => None,
                req = req_rx.recv() => {
                    let Some(req) = req else { break };
                    if let Request::Shutdown(reply) = req {
                        // Motion first, then the run, then the store.
                        let stops: Vec<PlateCommand> = PlateId::ALL.iter().map(|&plate| PlateCommand { plate, command: AxisCommand::Stop }).collect();
                        if let Err(e) = rig.apply(&stops).await {
                            warn!(message = "Stopping the plates at shutdown failed.", error = %e);
                        }
                        let mut closed = None;
                        if let Some(run) = active.take() {
                            if let Some(s) = &last_sample {
                                let _ = run.writer.push((**s).clone());
                            }
                            let _ = run.writer.push_event(RunEvent::now(s_time(&last_sample), "shutdown", "daemon shut down: motion stopped, run closed", serde_json::Value::Null));
                            closed = Some(run.id.0);
                            finish(run, RunStop { state: RunState::Aborted, reason: "shutdown".into(), fault: None }, &mut finishing);
                        }
                        let dequeued: Vec<i64> = queue.iter().map(|(id, _)| id.0).collect();
                        for (id, _) in queue.drain(..) {
                            let st = store.clone();
                            finishing.push(tokio::task::spawn_blocking(move || {
                                let _ = st.stop_run(id, &RunStop { state: RunState::Aborted, reason: "shutdown before it started".into(), fault: None });
                            }));
                        }
                        for h in finishing.drain(..) {
                            let _ = h.await;
                        }
                        match closed {
                            Some(run) => info!(message = "Control task stopped: motion halted, the running run closed as aborted (shutdown), store flushed.", run, queued_runs_closed = ?dequeued),
                            None => info!(message = "Control task stopped: motion halted, no run was running, store flushed.", queued_runs_closed = ?dequeued),
                        }
                        let _ = reply.send(Ok(()));
                        return;
                    }
                    let starting_id = starting.as_ref().map(|s| s.0);
                    handle_request(req, &mut rig, &mut queue, &mut active, &mut publish, &store, (starting_id, &mut pending)).await;
                    // What a request changed (a reset, a queued run) is in the snapshot before
                    // its answer is read, not a tick later.
                    snap_publish(&snap_tx, &last_sample, &rig, &active, (&queue, starting.as_ref().map(|s| s.0)), &mut status, &ctx);
                    continue;
                }
                _ = tokio::time::sleep_until(tokio::time::Instant::from_std(next_tick.checked_sub(TIMER_GRAIN).unwrap_or(next_tick))) => {
                    let now = Instant::now();
                    if next_tick > now {
                        std::thread::sleep(next_tick - now);
                    }
                    let scheduled = next_tick;
                    next_tick += period;
                    let now = Instant::now();
                    if next_tick <= now {
                        // Deadlines that passed while this tick was late are skipped, not
                        // caught up: counted, so a stall shows in the metrics.
                        let missed = ((now - next_tick).as_secs_f64() / period.as_secs_f64())
                            .floor() as u64
                            + 1;
                        metrics.ticks_skipped.fetch_add(missed, Ordering::Relaxed);
                        next_tick = now + period;
                    }
                    Some(scheduled)
                }
            };

            // The e-stop, however we were woken.
            if estop.pending.swap(false, Ordering::AcqRel) {
                let r = rig.emergency_stop().await;
                let requested = estop
                    .requested_at
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .take();
                if let Some(at) = requested {
                    metrics.estop_latency.record_s(at.elapsed().as_secs_f64());
                    estop_rest_pending.get_or_insert(at);
                }
                // The snapshot says `estopped` before the e-stop's answer goes out: a client
                // that reads the rig right after its 200 must not see the old state.
                snap_publish(
                    &snap_tx,
                    &last_sample,
                    &rig,
                    &active,
                    (&queue, starting.as_ref().map(|s| s.0)),
                    &mut status,
                    &ctx,
                );
                estop.done.fetch_add(1, Ordering::AcqRel);
                estop.done_notify.notify_waiters();
                warn!(message = "Emergency stop.", ok = r.is_ok());
                publish(StreamBody::Event(
                    "alarm",
                    Arc::new(
                        json!({ "alarm": "emergency_stop", "message": "emergency stop: all plates stopped" }),
                    ),
                ));
                if let Some(run) = active.as_mut() {
                    run.exec.fault("emergency stop");
                }
            }
            let Some(scheduled) = scheduled else { continue };
            let lag_s = scheduled.elapsed().as_secs_f64();
            metrics.loop_lag.record_s(lag_s);
            metrics.loop_lag_recent.record_s(lag_s);
            if lag_s > period.as_secs_f64() * LATE_FRACTION {
                metrics.ticks_late.fetch_add(1, Ordering::Relaxed);
            }
            metrics.ticks.fetch_add(1, Ordering::Relaxed);
            status.ticks += 1;
            let tick_at = Instant::now();
            if let Some(prev) = last_tick_at.replace(tick_at) {
                status
                    .health
                    .record_gap((tick_at - prev).as_secs_f64(), tick_at);
            }

            let sample = match rig.sample().await {
                Ok(s) => {
                    status.last_error = None;
                    Arc::new(s)
                }
                Err(e) => {
                    metrics.sample_errors.fetch_add(1, Ordering::Relaxed);
                    let msg = format!("sampling the rig failed: {e}");
                    if status.last_error.as_deref() != Some(msg.as_str()) {
                        warn!(message = "Sampling failed.", error = %e);
                    }
                    status.last_error = Some(msg.clone());
                    // A run cannot go on without samples, and the executor only takes a fault
                    // with the next sample, which a lost link may never bring: close the run
                    // as faulted here, with the reason.
                    if let Some(mut run) = active.take() {
                        run.exec.fault(msg.clone());
                        let reason = msg;
                        let stop = RunStop {
                            state: RunState::Faulted,
                            reason: reason.clone(),
                            fault: Some(reason),
                        };
                        announce_end(run.id, &stop, &mut publish);
                        specimen_used(&mut status.specimen, &run, &mut publish);
                        finish(run, stop, &mut finishing);
                    }
                    snap_publish(
                        &snap_tx,
                        &last_sample,
                        &rig,
                        &active,
                        (&queue, starting.as_ref().map(|s| s.0)),
                        &mut status,
                        &ctx,
                    );
                    continue;
                }
            };
            if let Some(at) = estop_rest_pending
                && sample
                    .axes
                    .iter()
                    .all(|a| a.velocity_m_per_s.abs() < AT_REST_M_PER_S)
            {
                metrics
                    .estop_rest_latency
                    .record_s(at.elapsed().as_secs_f64());
                estop_rest_pending = None;
            }
            for ev in rig.take_events() {
                publish(StreamBody::Event(
                    "supervisor",
                    Arc::new(serde_json::to_value(&ev).unwrap_or_default()),
                ));
                let trips = ev.kind.stops_the_rig();
                if trips {
                    warn!(message = "The safety supervisor stopped the rig.", kind = ?ev.kind, reason = %ev.reason);
                    publish(StreamBody::Event(
                        "alarm",
                        Arc::new(json!({ "alarm": ev.kind, "message": ev.reason })),
                    ));
                }
                if let Some(run) = active.as_mut() {
                    let _ = run.writer.push_event(RunEvent::now(
                        ev.time_s,
                        "supervisor",
                        ev.reason.clone(),
                        serde_json::to_value(&ev).unwrap_or_default(),
                    ));
                    if trips {
                        run.exec.fault(format!("safety supervisor: {}", ev.reason));
                    }
                }
            }

            // The running protocol.
            let mut ended = None;
            if let Some(run) = active.as_mut() {
                // A writer that failed between pushes (a full disk during a commit) faults the
                // run now, before another tick of motion.
                if let Some(e) = run.writer.error() {
                    run.exec.fault(format!("the run store failed: {e}"));
                }
                let out = run.exec.tick(&sample);
                if out.record {
                    match run.writer.push((*sample).clone()) {
                        Ok(()) => {
                            run.recorded += 1;
                            metrics.samples_stored.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => run.exec.fault(format!("the run store failed: {e}")),
                    }
                }
                for ev in &out.events {
                    if let ExecEvent::StepStarted { index, .. } = ev
                        && !run.exec.plan().steps[*index].action.is_new_specimen()
                    {
                        run.used_specimen = true;
                    }
                    let value = serde_json::to_value(ev).unwrap_or_default();
                    let (kind, message, t) = describe(ev);
                    let _ = run
                        .writer
                        .push_event(RunEvent::now(t, kind, message, value.clone()));
                    publish(StreamBody::Event(
                        "run",
                        Arc::new(json!({ "run_id": run.id.0, "event": value })),
                    ));
                }
                for request in &out.rig_requests {
                    let answer = rig_request(
                        (*request, empty.as_deref()),
                        &mut rig,
                        run,
                        &mut status.specimen,
                        &mut publish,
                        sample.time_s,
                    )
                    .await;
                    run.exec.rig_request_done(answer);
                }
                if out.emergency_stop {
                    let _ = rig.emergency_stop().await;
                }
                if !out.commands.is_empty()
                    && let Err(e) = rig.apply(&out.commands).await
                {
                    run.exec.fault(format!("command refused: {}", e.message()));
                }
                if run.exec.state().is_final() && out.commands.is_empty() {
                    ended = Some(run.exec.state());
                }
            }
            if let Some(state) = ended
                && let Some(run) = active.take()
            {
                {
                    let stop = RunStop {
                        state: match state {
                            ExecState::Done => RunState::Done,
                            ExecState::Aborted => RunState::Aborted,
                            _ => RunState::Faulted,
                        },
                        reason: match state {
                            ExecState::Done => "all steps done".to_string(),
                            ExecState::Aborted => match &run.abort_reason {
                                Some(why) => format!("aborted {why}"),
                                None => "aborted".to_string(),
                            },
                            _ => run.exec.fault_reason().unwrap_or("fault").to_string(),
                        },
                        fault: (state == ExecState::Faulted)
                            .then(|| run.exec.fault_reason().unwrap_or("fault").to_string()),
                    };
                    announce_end(run.id, &stop, &mut publish);
                    specimen_used(&mut status.specimen, &run, &mut publish);
                    finish(run, stop, &mut finishing);
                }
            }
            finishing.retain(|h| !h.is_finished());

            // The next run: start its writer off the loop, then begin when it is ready.
            if active.is_none() {
                if let Some((_, _, rx)) = starting.as_mut() {
                    match rx.try_recv() {
                        Ok(result) => {
                            if let Some((id, plan, _)) = starting.take() {
                                match result {
                                    Ok((writer, prepared)) => {
                                        let specimen = &plan.protocol.specimen;
                                        let stated_mass = SpecimenMass {
                                            mass_kg: specimen.mass_kg,
                                            particle_density_kg_per_m3: specimen
                                                .particle_density_kg_per_m3,
                                        };
                                        let fills_itself = plan.fills_the_box();
                                        let t = s_time(&last_sample);
                                        let mut fill = None;
                                        match prepared {
                                            // Its `new_specimen` step fills it when the plates are home.
                                            Some(p) if fills_itself => fill = Some(p),
                                            Some(p) => {
                                                let mass = p.mass.unwrap_or(stated_mass);
                                                install_specimen(
                                                    p,
                                                    (id, &plan),
                                                    mass,
                                                    &writer,
                                                    t,
                                                    &mut status.specimen,
                                                    &mut publish,
                                                );
                                                rig.set_specimen(Some(mass));
                                            }
                                            None if fills_itself => {}
                                            None => {
                                                // The run goes on with what the box holds: its
                                                // mass where known, else the protocol's.
                                                let held = status.specimen.as_ref();
                                                let mass = held
                                                    .and_then(|s| s.mass)
                                                    .unwrap_or(stated_mass);
                                                rig.set_specimen(Some(mass));
                                                let message = match held {
                                                    Some(s) => format!("the run goes on with the specimen in the box: {}", s.summary),
                                                    None => "the run goes on with whatever the box holds (no specimen recorded; a new_specimen step or the New specimen action records one)".to_string(),
                                                };
                                                let _ = writer.push_event(RunEvent::now(
                                                    t,
                                                    "specimen",
                                                    &message,
                                                    serde_json::to_value(held).unwrap_or_default(),
                                                ));
                                            }
                                        }
                                        let mut exec = Executor::new(
                                            *plan,
                                            ctx.clone(),
                                            ExecutorConfig::default(),
                                        );
                                        exec.start();
                                        let mut pending_abort = None;
                                        if let Some((_, action, who)) =
                                            pending.take().filter(|p| p.0 == id)
                                        {
                                            match action {
                                                RunAction::Pause => exec.pause(),
                                                RunAction::Resume => exec.resume(),
                                                RunAction::Abort => {
                                                    let why = format!("by {who}");
                                                    exec.abort(why.clone());
                                                    pending_abort = Some(why);
                                                }
                                            }
                                        }
                                        info!(message = "Run started.", run = id.0);
                                        publish(StreamBody::Event(
                                            "run",
                                            Arc::new(json!({ "run_id": id.0, "state": "running" })),
                                        ));
                                        active = Some(ActiveRun {
                                            id,
                                            exec,
                                            writer,
                                            recorded: 0,
                                            abort_reason: pending_abort,
                                            fill,
                                            stated_mass,
                                            used_specimen: false,
                                        });
                                    }
                                    Err(e) => {
                                        error!(message = "Starting the run's writer failed.", run = id.0, error = %e);
                                        let st = store.clone();
                                        let reason = e;
                                        publish(StreamBody::Event(
                                            "run",
                                            Arc::new(
                                                json!({ "run_id": id.0, "state": "faulted", "reason": reason }),
                                            ),
                                        ));
                                        finishing.push(tokio::task::spawn_blocking(move || {
                                            let _ = st.stop_run(
                                                id,
                                                &RunStop {
                                                    state: RunState::Faulted,
                                                    reason: reason.clone(),
                                                    fault: Some(reason),
                                                },
                                            );
                                        }));
                                    }
                                }
                            }
                        }
                        Err(oneshot::error::TryRecvError::Empty) => {}
                        Err(oneshot::error::TryRecvError::Closed) => starting = None,
                    }
                } else if let Some(why) = queue_waits(
                    rig.state(),
                    &active,
                    &queue,
                    (Some(&*sample), &ctx, &status.specimen),
                ) {
                    // Said once per wait (the snapshot carries it all along).
                    if announced_wait.as_deref() != Some(why.as_str()) {
                        info!(message = "A queued run waits for the rig.", reason = %why);
                        publish(StreamBody::Event(
                            "run",
                            Arc::new(
                                json!({ "run_id": queue.front().map(|q| q.0.0), "state": "waiting", "reason": why }),
                            ),
                        ));
                        announced_wait = Some(why);
                    }
                } else if let Some((id, plan)) = queue.pop_front() {
                    announced_wait = None;
                    let (tx, rx) = oneshot::channel();
                    let st = store.clone();
                    let wc = writer_config.clone();
                    // A specimen is prepared when the run fills the box (its `new_specimen`
                    // step) or finds it empty or holding only the start-up powder; otherwise
                    // the run goes on with the specimen in the box, as on the real rig.
                    let fills_itself = plan.fills_the_box();
                    let prep = prepare
                        .clone()
                        .filter(|_| fills_itself || SpecimenInBox::replaceable(&status.specimen));
                    let plan_for_prep = plan.clone();
                    tokio::task::spawn_blocking(move || {
                        let started = RunWriter::start(&st, id, wc)
                            .map_err(|e| format!("the store could not start the run: {e}"))
                            .and_then(|mut writer| match prep {
                                None => Ok((writer, None)),
                                Some(p) => match p(id, &plan_for_prep) {
                                    Ok(prepared) => Ok((writer, Some(prepared))),
                                    Err(e) => {
                                        let reason = format!("preparing the specimen failed: {e}");
                                        let _ = writer.finish(RunStop {
                                            state: RunState::Faulted,
                                            reason: reason.clone(),
                                            fault: Some(reason.clone()),
                                        });
                                        Err(reason)
                                    }
                                },
                            });
                        let _ = tx.send(started);
                    });
                    starting = Some((id, plan, rx));
                }
            }

            publish(StreamBody::Sample(
                sample.clone(),
                active.as_ref().map(|r| r.id.0),
            ));
            last_sample = Some(sample);
            snap_publish(
                &snap_tx,
                &last_sample,
                &rig,
                &active,
                (&queue, starting.as_ref().map(|s| s.0)),
                &mut status,
                &ctx,
            );
        }
    };
    let realtime = realtime_priority;
    let task = thread
        .spawn(move || {
            crate::realtime::raise_current_thread(realtime);
            match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt.block_on(body),
                Err(e) => error!(message = "Cannot start the control loop's runtime.", error = %e),
            }
        })
        .unwrap_or_else(|e| panic!("cannot start the control thread: {e}"));
    (handle, task)
}

/// Swap a prepared specimen into the box: the run's record, the log and the stream say so.
fn install_specimen(
    p: PreparedRun,
    (id, plan): (RunId, &Plan),
    mass: SpecimenMass,
    writer: &RunWriter,
    t: f64,
    specimen: &mut Option<SpecimenInBox>,
    publish: &mut impl FnMut(StreamBody),
) {
    (p.install)();
    for (kind, message, value) in p.events {
        let _ = writer.push_event(RunEvent::now(t, &kind, &message, value));
    }
    announce_specimen(
        SpecimenInBox::filled(id, plan, mass),
        writer,
        t,
        specimen,
        publish,
    );
}

/// The box holds `now`: recorded in the run, logged, streamed, and kept for the snapshot.
fn announce_specimen(
    now: SpecimenInBox,
    writer: &RunWriter,
    t: f64,
    specimen: &mut Option<SpecimenInBox>,
    publish: &mut impl FnMut(StreamBody),
) {
    let message = format!("a fresh specimen is in the box: {}", now.summary);
    let _ = writer.push_event(RunEvent::now(
        t,
        "specimen",
        &message,
        serde_json::to_value(&now).unwrap_or_default(),
    ));
    info!(message = "A fresh specimen is in the box.", specimen = %now.summary);
    publish(StreamBody::Event(
        "specimen",
        Arc::new(json!({ "message": message, "specimen": now })),
    ));
    *specimen = Some(now);
}

/// A run that compacted the specimen ended: the box's specimen counts one more run.
fn specimen_used(
    specimen: &mut Option<SpecimenInBox>,
    run: &ActiveRun,
    publish: &mut impl FnMut(StreamBody),
) {
    let Some(s) = specimen.as_mut().filter(|_| run.used_specimen) else {
        return;
    };
    s.runs_since_filled += 1;
    s.describe();
    publish(StreamBody::Event(
        "specimen",
        Arc::new(json!({
            "message": format!("run {} compacted the specimen in the box: {}", run.id.0, s.summary),
            "specimen": s,
        })),
    ));
}

/// Carry out a step's [`RigRequest`] (a new specimen's tare and fill).
async fn rig_request<R: Rig>(
    (request, empty): (RigRequest, Option<&(dyn Fn() + Send + Sync)>),
    rig: &mut SupervisedRig<R>,
    run: &mut ActiveRun,
    specimen: &mut Option<SpecimenInBox>,
    publish: &mut impl FnMut(StreamBody),
    t: f64,
) -> Result<(), String> {
    match request {
        RigRequest::EmptyBox => {
            let message = match empty {
                Some(empty) => {
                    empty();
                    "the old specimen is out, the box is empty (new specimen)".to_string()
                }
                None => {
                    // The real rig: the operator empties the box; the run waits for Resume.
                    let why = "empty the box (take the old specimen out, clean the plates and membranes), then press Resume: the load cells are tared next";
                    run.exec
                        .pause_for(format!("waiting for the operator: {why}"));
                    format!("waiting for the operator to {why}")
                }
            };
            if specimen.take().is_some() {
                publish(StreamBody::Event(
                    "specimen",
                    Arc::new(json!({ "message": message, "specimen": null })),
                ));
            }
            let _ = run.writer.push_event(RunEvent::now(
                t,
                "specimen",
                &message,
                serde_json::Value::Null,
            ));
            Ok(())
        }
        RigRequest::TareLoadCells => {
            let records = rig
                .tare(&LoadCellId::ALL)
                .await
                .map_err(|e| e.message().to_string())?;
            let _ = run.writer.push_event(RunEvent::now(
                t,
                "tare",
                "tared lc1, lc2, lc3 with the box empty (new specimen)",
                serde_json::to_value(&records).unwrap_or_default(),
            ));
            Ok(())
        }
        RigRequest::FillSpecimen => {
            if let Some(p) = run.fill.take() {
                let mass = p.mass.unwrap_or(run.stated_mass);
                install_specimen(
                    p,
                    (run.id, run.exec.plan()),
                    mass,
                    &run.writer,
                    t,
                    specimen,
                    publish,
                );
                rig.set_specimen(Some(mass));
                return Ok(());
            }
            // The real rig: the operator fills the box; the run waits for Resume.
            let sp = &run.exec.plan().protocol.specimen;
            let why = format!(
                "fill the box with {} ({} kg) as the protocol's preparation says, then press Resume",
                sp.powder, sp.mass_kg
            );
            let mut now = SpecimenInBox::filled(run.id, run.exec.plan(), run.stated_mass);
            now.summary = format!("{} (filled by hand)", now.summary);
            rig.set_specimen(Some(run.stated_mass));
            announce_specimen(now, &run.writer, t, specimen, publish);
            run.exec
                .pause_for(format!("waiting for the operator: {why}"));
            Ok(())
        }
    }
}

fn s_time(s: &Option<Arc<Sample>>) -> f64 {
    s.as_ref().map_or(0.0, |s| s.time_s)
}

fn describe(ev: &ExecEvent) -> (&'static str, String, f64) {
    match ev {
        ExecEvent::StateChanged {
            time_s,
            from,
            to,
            reason,
        } => ("state", format!("{from:?} → {to:?}: {reason}"), *time_s),
        ExecEvent::StepStarted {
            time_s,
            index,
            path,
            label,
        } => (
            "step_started",
            format!("step {index} ({label}) started [{path}]"),
            *time_s,
        ),
        ExecEvent::StepFinished {
            time_s,
            index,
            reason,
        } => (
            "step_finished",
            format!("step {index} finished: {reason}"),
            *time_s,
        ),
        ExecEvent::Warning { time_s, message } => ("warning", message.clone(), *time_s),
    }
}

fn snap_publish<R: Rig>(
    tx: &watch::Sender<Snapshot>,
    sample: &Option<Arc<Sample>>,
    rig: &SupervisedRig<R>,
    active: &Option<ActiveRun>,
    (queue, starting): (&VecDeque<(RunId, Box<Plan>)>, Option<RunId>),
    status: &mut LoopStatus,
    ctx: &RigContext,
) {
    status.health.refresh();
    tx.send_replace(Snapshot {
        sample: sample.clone(),
        supervisor: rig.state().clone(),
        run: active.as_ref().map(|r| RunStatus {
            id: r.id.0,
            state: r.exec.state(),
            step: r.exec.current_step(),
            step_label: r
                .exec
                .current_step()
                .map(|i| r.exec.plan().steps[i].label.clone()),
            samples_recorded: r.recorded,
        }),
        // A run whose writer and specimen are being prepared is still waiting: it leads the
        // queue, so nothing reads the rig as idle in between.
        queue: starting
            .iter()
            .map(|id| id.0)
            .chain(queue.iter().map(|(id, _)| id.0))
            .collect(),
        ticks: status.ticks,
        last_error: status.last_error.clone(),
        queue_waiting: starting
            .is_none()
            .then(|| {
                queue_waits(
                    rig.state(),
                    active,
                    queue,
                    (sample.as_deref(), ctx, &status.specimen),
                )
            })
            .flatten(),
        specimen: status.specimen.clone(),
        loop_health: status.health.clone(),
    });
}

/// Why the next queued run may not start now: a run never starts on a rig that the supervisor
/// stopped; it waits for the reset (or, when not ready, for plausible readbacks).
fn queue_waits(
    supervisor: &SupervisorState,
    active: &Option<ActiveRun>,
    queue: &VecDeque<(RunId, Box<Plan>)>,
    (sample, ctx, specimen): (Option<&Sample>, &RigContext, &Option<SpecimenInBox>),
) -> Option<String> {
    let (next, plan) = queue.front()?;
    if active.is_some() {
        return None;
    }
    let why = match supervisor {
        SupervisorState::Armed => {
            let unmet =
                biax_protocols::start::unmet(plan, ctx, sample, SpecimenInBox::contents(specimen));
            if unmet.is_empty() {
                return None;
            }
            biax_protocols::start::describe(&unmet)
        }
        SupervisorState::Tripped { reason } => {
            format!("the safety supervisor stopped the rig ({reason}); reset it to start")
        }
        SupervisorState::EmergencyStopped => {
            "the rig is emergency-stopped; reset it to start".to_string()
        }
        SupervisorState::NotReady { reason } => {
            format!("the rig is not ready ({reason}); it starts once the readbacks are plausible")
        }
        SupervisorState::Overloaded { reason } => {
            format!("the rig is overloaded ({reason}); it starts once the load is off")
        }
    };
    Some(format!("run {} waits: {why}", next.0))
}

async fn handle_request<R: Rig>(
    req: Request,
    rig: &mut SupervisedRig<R>,
    queue: &mut VecDeque<(RunId, Box<Plan>)>,
    active: &mut Option<ActiveRun>,
    publish: &mut impl FnMut(StreamBody),
    store: &Store,
    (starting_id, pending): (Option<RunId>, &mut Option<(RunId, RunAction, String)>),
) {
    let rig_err = |e: biax_rig::Error| ControlError::Rig(e.message().to_string());
    match req {
        Request::Enqueue(id, plan, first, reply) => {
            if first {
                queue.push_front((id, plan));
            } else {
                queue.push_back((id, plan));
            }
            publish(StreamBody::Event(
                "run",
                Arc::new(json!({ "run_id": id.0, "state": "queued" })),
            ));
            // Runs ahead of it: the active one and those before it in the queue.
            let ahead = if first { 0 } else { queue.len() - 1 };
            let _ = reply.send(Ok(
                ahead + usize::from(active.is_some() || starting_id.is_some())
            ));
        }
        Request::Run(id, action, who, reply) => {
            let r = match active.as_mut() {
                Some(run) if run.id == id => {
                    match action {
                        RunAction::Pause => run.exec.pause(),
                        RunAction::Resume => run.exec.resume(),
                        RunAction::Abort => run.abort(format!("by {who}")),
                    }
                    Ok(())
                }
                _ if starting_id == Some(id) => {
                    *pending = Some((id, action, who));
                    Ok(())
                }
                _ => {
                    if let Some(pos) = queue.iter().position(|(q, _)| *q == id) {
                        if action == RunAction::Abort {
                            queue.remove(pos);
                            // The run never started: close its document in the store, off the loop.
                            let st = store.clone();
                            let reason = format!("removed from the queue by {who}");
                            tokio::task::spawn_blocking(move || {
                                if let Err(e) = st.stop_run(
                                    id,
                                    &RunStop {
                                        state: RunState::Aborted,
                                        reason,
                                        fault: None,
                                    },
                                ) {
                                    error!(message = "Closing a dequeued run failed.", run = id.0, error = %e);
                                }
                            });
                            publish(StreamBody::Event(
                                "run",
                                Arc::new(
                                    json!({ "run_id": id.0, "state": "aborted", "reason": format!("removed from the queue by {who}") }),
                                ),
                            ));
                            Ok(())
                        } else {
                            Err(ControlError::Conflict(format!(
                                "run {} is queued, not running: it can only be aborted",
                                id.0
                            )))
                        }
                    } else {
                        Err(ControlError::Conflict(format!(
                            "run {} is neither running nor queued",
                            id.0
                        )))
                    }
                }
            };
            let _ = reply.send(r);
        }
        Request::Jog(plate, v, duration, reply) => {
            let r = if active.is_some() {
                Err(ControlError::Conflict(
                    "a run is active: jogging is only possible between runs".into(),
                ))
            } else {
                let lim = biax_rig::limits::Limits::from_rig(rig.description());
                let a = lim.plate(plate).max_acceleration_m_per_s2;
                rig.apply(&[PlateCommand {
                    plate,
                    command: AxisCommand::Velocity {
                        velocity_m_per_s: v,
                        duration_s: duration,
                        acceleration_m_per_s2: a,
                    },
                }])
                .await
                .map_err(rig_err)
            };
            let _ = reply.send(r);
        }
        Request::Stop(who, reply) => {
            let stops: Vec<PlateCommand> = PlateId::ALL
                .iter()
                .map(|&plate| PlateCommand {
                    plate,
                    command: AxisCommand::Stop,
                })
                .collect();
            if let Some(run) = active.as_mut() {
                run.abort(format!("(stop pressed by {who})"));
            }
            let _ = reply.send(rig.apply(&stops).await.map_err(rig_err));
        }
        Request::Reset(reply) => {
            let _ = reply.send(rig.reset().await.map_err(rig_err));
        }
        Request::Tare(cells, reply) => {
            let r = rig.tare(&cells).await.map_err(rig_err);
            if let (Ok(records), Some(run)) = (&r, active.as_mut()) {
                let _ = run.writer.push_event(RunEvent::now(
                    records.first().map_or(0.0, |(_, t)| t.time_s),
                    "tare",
                    format!(
                        "tared {}",
                        cells.iter().map(|c| c.key()).collect::<Vec<_>>().join(", ")
                    ),
                    serde_json::to_value(records).unwrap_or_default(),
                ));
            }
            let _ = reply.send(r);
        }
        Request::Shutdown(reply) => {
            let _ = reply.send(Ok(()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_over_the_watchdog_is_counted_and_explained_while_recent() {
        let mut h = LoopHealth {
            watchdog_s: 0.25,
            ..LoopHealth::default()
        };
        h.record_gap(0.01, Instant::now());
        h.refresh();
        assert_eq!((h.stalls, h.message.as_deref()), (0, None));
        h.record_gap(0.517, Instant::now());
        h.refresh();
        assert_eq!(h.stalls, 1);
        assert_eq!(h.last_stall_s, Some(0.517));
        let m = h.message.clone().unwrap();
        assert!(
            m.contains("stalled for 0.52 s") && m.contains("watchdog allows 0.25 s"),
            "{m}"
        );
        assert!(m.contains("release build"), "says what to do: {m}");
        // An old stall is counted but no longer shown.
        h.last_stall_at = Instant::now().checked_sub(STALL_SHOWN_FOR + Duration::from_secs(1));
        h.refresh();
        assert_eq!((h.stalls, h.message.as_deref()), (1, None));
    }

    #[test]
    fn the_specimen_in_the_box_says_what_filled_it_and_how_often_it_was_compacted() {
        let mut s = SpecimenInBox::at_start_up("the rig file's simulated powder");
        assert!(SpecimenInBox::replaceable(&Some(s.clone())));
        assert!(
            s.summary.contains("filled at start-up; fresh"),
            "{}",
            s.summary
        );
        s.filled_by_run = Some(4);
        s.runs_since_filled = 2;
        s.describe();
        assert!(!SpecimenInBox::replaceable(&Some(s.clone())));
        assert!(
            s.summary
                .contains("filled by run 4; compacted by 2 run(s) since"),
            "{}",
            s.summary
        );
        assert!(
            SpecimenInBox::replaceable(&None),
            "an empty box is filled by the next run"
        );
    }
}
