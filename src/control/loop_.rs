//! The control loop itself: its state, the wait for the next tick, a request or the e-stop,
//! and each tick's sampling and supervision. The other jobs (requests, the e-stop, the running
//! run, the queue) are methods of [`ControlLoop`] in their own modules.

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use biax_protocols::plan::{Plan, RigContext};
use biax_rig::supervisor::SupervisedRig;
use biax_rig::{Rig, Sample};
use serde_json::json;
use tokio::sync::{broadcast, mpsc, watch};
use tracing::{info, warn};

use super::estop::EstopSignal;
use super::health::LoopHealth;
use super::queue::Starting;
use super::run::ActiveRun;
use super::snapshot::{ClockKind, ClockStatus, LoopStatus, Publisher, Snapshot};
use super::specimen::{Filling, RunPrepare};
use super::{AT_REST_M_PER_S, LATE_FRACTION, Request, RunAction, TIMER_GRAIN};
use crate::metrics::Metrics;
use crate::store::{RunId, RunStop, Store, WriterConfig};
use crate::stream::{StreamBody, StreamMsg};

/// The loop's ends of the channels to the rest of the daemon.
pub(super) struct Channels {
    pub requests: mpsc::Receiver<Request>,
    pub estop: Arc<EstopSignal>,
    pub snapshot: watch::Sender<Snapshot>,
    pub stream: broadcast::Sender<StreamMsg>,
}

/// What the loop uses besides the rig: the store, the metrics, the writers' settings.
pub(super) struct Services {
    pub store: Store,
    pub metrics: Arc<Metrics>,
    pub writer_config: WriterConfig,
}

/// The control loop's state: the rig, the runs (queued, starting, running, being closed),
/// what it publishes, and its timing.
pub(super) struct ControlLoop<R: Rig> {
    pub(super) rig: SupervisedRig<R>,
    /// The rig as protocols see it.
    pub(super) ctx: RigContext,
    pub(super) store: Store,
    pub(super) metrics: Arc<Metrics>,
    pub(super) writer_config: WriterConfig,
    /// Prepares a run's specimen (None: the real rig, filled by hand).
    pub(super) prepare: Option<RunPrepare>,
    /// Takes the specimen out of the box (None: the real rig, emptied by hand).
    pub(super) empty: Option<Arc<dyn Fn() + Send + Sync>>,

    requests: mpsc::Receiver<Request>,
    pub(super) estop: Arc<EstopSignal>,
    snapshot: watch::Sender<Snapshot>,
    pub(super) stream: Publisher,

    /// Ticks are scheduled on absolute deadlines: the next one.
    next_tick: Instant,
    period: Duration,
    last_tick_at: Option<Instant>,
    /// The rig's own clock, advanced one period per tick (the twin's); None: the wall clock.
    rig_clock: Option<biax_rig::Clock>,
    /// Since when, and over how many ticks, the rig clock's pace is being measured.
    pace_window: (Instant, u32),

    /// Runs waiting, in order.
    pub(super) queue: VecDeque<(RunId, Box<Plan>)>,
    /// The next run while its writer (and specimen) are prepared off the loop.
    pub(super) starting: Option<Starting>,
    pub(super) active: Option<ActiveRun>,
    /// An operator's pause or abort that arrived while the run's writer was being started:
    /// applied as soon as the executor exists.
    pub(super) pending: Option<(RunId, RunAction, String)>,
    /// Runs being closed in the store off the loop.
    pub(super) finishing: Vec<tokio::task::JoinHandle<()>>,

    pub(super) status: LoopStatus,
    pub(super) last_sample: Option<Arc<Sample>>,
    /// When the e-stop being carried out was requested, until every plate reads at rest.
    pub(super) estop_rest_pending: Option<Instant>,
    /// The wait of the next queued run last announced, so it is said once.
    pub(super) announced_wait: Option<String>,
}

/// What woke the loop.
enum Wake {
    Estop,
    Request(Request),
    Tick,
}

impl<R: Rig> ControlLoop<R> {
    pub(super) fn new(
        rig: SupervisedRig<R>,
        channels: Channels,
        services: Services,
        filling: Filling,
        rate_hz: f64,
        rig_clock: Option<biax_rig::Clock>,
    ) -> Self {
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let ctx = RigContext::from_rig(rig.description());
        let watchdog_s = rig
            .description()
            .description
            .control
            .supervisor
            .max_sample_gap_s;
        ControlLoop {
            ctx,
            store: services.store,
            metrics: services.metrics,
            writer_config: services.writer_config,
            prepare: filling.prepare,
            empty: filling.empty,
            requests: channels.requests,
            estop: channels.estop,
            snapshot: channels.snapshot,
            stream: Publisher::new(channels.stream),
            next_tick: Instant::now() + period,
            period,
            last_tick_at: None,
            status: LoopStatus {
                specimen: filling.initial,
                health: LoopHealth::with_watchdog(watchdog_s),
                clock: ClockStatus {
                    kind: if rig_clock.is_some() {
                        ClockKind::Twin
                    } else {
                        ClockKind::Wall
                    },
                    ..ClockStatus::default()
                },
                ..LoopStatus::default()
            },
            rig_clock,
            pace_window: (Instant::now(), 0),
            queue: VecDeque::new(),
            starting: None,
            active: None,
            pending: None,
            finishing: Vec::new(),
            last_sample: None,
            estop_rest_pending: None,
            announced_wait: None,
            rig,
        }
    }

    /// Run until shut down (or until every request sender is gone).
    pub(super) async fn run(mut self) {
        let rate_hz = 1.0 / self.period.as_secs_f64();
        let backend =
            format!("{:?}", self.rig.description().description.rig.backend).to_lowercase();
        info!(message = "Control task started.", rate_hz, backend = %backend);
        loop {
            let wake = tokio::select! {
                biased;
                _ = self.estop.notify.notified() => Wake::Estop,
                req = self.requests.recv() => match req {
                    Some(req) => Wake::Request(req),
                    None => break,
                },
                _ = tokio::time::sleep_until(tokio::time::Instant::from_std(
                    self.next_tick.checked_sub(TIMER_GRAIN).unwrap_or(self.next_tick),
                )) => Wake::Tick,
            };
            let scheduled = match wake {
                Wake::Request(req) => {
                    if let ControlFlow::Break(()) = self.handle_request(req).await {
                        return;
                    }
                    // What a request changed (a reset, a queued run) is in the snapshot before
                    // its answer is read, not a tick later.
                    self.publish_snapshot();
                    continue;
                }
                Wake::Estop => None,
                Wake::Tick => Some(self.wait_for_deadline()),
            };
            // The e-stop, however we were woken.
            self.carry_out_estop().await;
            if let Some(scheduled) = scheduled {
                self.tick(scheduled).await;
            }
        }
    }

    /// tokio's timer woke the loop just before the deadline: sleep the rest on the OS clock
    /// (tens of µs) and schedule the next one; a missed deadline is skipped, not caught up.
    /// Returns the deadline of this tick.
    fn wait_for_deadline(&mut self) -> Instant {
        let now = Instant::now();
        if self.next_tick > now {
            std::thread::sleep(self.next_tick - now);
        }
        let scheduled = self.next_tick;
        self.next_tick += self.period;
        let now = Instant::now();
        if self.rig_clock.is_some() && self.next_tick <= now {
            // The rig's own clock waits for the loop: a tick later than its deadline skips no
            // rig time, so the next one is due at once (the twin slower than real time).
            self.next_tick = now;
        } else if self.next_tick <= now {
            // Deadlines that passed while this tick was late are skipped, not caught up:
            // counted, so a stall shows in the metrics.
            let missed = ((now - self.next_tick).as_secs_f64() / self.period.as_secs_f64()).floor()
                as u64
                + 1;
            self.metrics
                .ticks_skipped
                .fetch_add(missed, Ordering::Relaxed);
            self.next_tick = now + self.period;
        }
        scheduled
    }

    /// One tick: sample, supervise, tick the running run, move the queue, publish.
    async fn tick(&mut self, scheduled: Instant) {
        self.count_tick(scheduled);
        if let Some(clock) = &self.rig_clock {
            // Rig time moves one period per tick; the twin simulates its specimen up to it
            // inside this tick's sample, before anything reads its loads.
            clock.advance(self.period.as_secs_f64());
            self.measure_pace();
        }
        let sample = match self.rig.sample().await {
            Ok(s) => {
                self.status.last_error = None;
                Arc::new(s)
            }
            Err(e) => {
                self.sampling_failed(&e);
                self.publish_snapshot();
                return;
            }
        };
        if let Some(at) = self.estop_rest_pending
            && sample
                .axes
                .iter()
                .all(|a| a.velocity_m_per_s.abs() < AT_REST_M_PER_S)
        {
            self.metrics
                .estop_rest_latency
                .record_s(at.elapsed().as_secs_f64());
            self.estop_rest_pending = None;
        }
        self.supervise();
        self.tick_run(&sample).await;
        self.finishing.retain(|h| !h.is_finished());
        if self.active.is_none() {
            self.advance_queue(&sample);
        }
        self.stream.send(StreamBody::Sample(
            sample.clone(),
            self.active.as_ref().map(|r| r.id.0),
        ));
        self.last_sample = Some(sample);
        self.publish_snapshot();
    }

    /// The rig clock's pace: rig time per wall time over windows of about a second, in the
    /// snapshot and the metrics.
    fn measure_pace(&mut self) {
        let (since, ticks) = &mut self.pace_window;
        *ticks += 1;
        let wall_s = since.elapsed().as_secs_f64();
        if wall_s >= 1.0 {
            let pace = f64::from(*ticks) * self.period.as_secs_f64() / wall_s;
            self.pace_window = (Instant::now(), 0);
            self.status.clock.rig_time_per_wall_time = pace;
            *self
                .metrics
                .rig_time_per_wall_time
                .lock()
                .unwrap_or_else(|e| e.into_inner()) = Some(pace);
        }
    }

    /// The tick's lag and the gap since the last one, in the metrics and the loop's health.
    fn count_tick(&mut self, scheduled: Instant) {
        let lag_s = scheduled.elapsed().as_secs_f64();
        let metrics = &self.metrics;
        metrics.loop_lag.record_s(lag_s);
        metrics.loop_lag_recent.record_s(lag_s);
        if lag_s > self.period.as_secs_f64() * LATE_FRACTION {
            metrics.ticks_late.fetch_add(1, Ordering::Relaxed);
        }
        metrics.ticks.fetch_add(1, Ordering::Relaxed);
        self.status.ticks += 1;
        let tick_at = Instant::now();
        if let Some(prev) = self.last_tick_at.replace(tick_at) {
            // On the rig's own clock no rig time passes between ticks, however long the wall
            // gap: nothing moves unwatched, so the watchdog counts rig time.
            let gap_s = if self.rig_clock.is_some() {
                self.period.as_secs_f64()
            } else {
                (tick_at - prev).as_secs_f64()
            };
            self.status.health.record_gap(gap_s, tick_at);
        }
    }

    /// The rig could not be sampled: said once per message, and the running run is faulted.
    fn sampling_failed(&mut self, e: &biax_rig::Error) {
        self.metrics.sample_errors.fetch_add(1, Ordering::Relaxed);
        let msg = format!("sampling the rig failed: {e}");
        if self.status.last_error.as_deref() != Some(msg.as_str()) {
            warn!(message = "Sampling failed.", error = %e);
        }
        self.status.last_error = Some(msg.clone());
        // A run cannot go on without samples, and the executor only takes a fault with the
        // next sample, which a lost link may never bring: close the run as faulted here, with
        // the reason.
        if let Some(mut run) = self.active.take() {
            run.exec.fault(msg.clone());
            self.end_run(run, RunStop::faulted(msg));
        }
    }

    /// The safety supervisor's interventions since the last tick: streamed, alarms raised for
    /// those that stop the rig, recorded in the running run, which they fault.
    fn supervise(&mut self) {
        for ev in self.rig.take_events() {
            self.stream.send(StreamBody::Event(
                "supervisor",
                Arc::new(super::event_details("the supervisor's intervention", &ev)),
            ));
            let trips = ev.kind.stops_the_rig();
            if trips {
                warn!(message = "The safety supervisor stopped the rig.", kind = ?ev.kind, reason = %ev.reason);
                self.stream.send(StreamBody::Event(
                    "alarm",
                    Arc::new(json!({ "alarm": ev.kind, "message": ev.reason })),
                ));
            }
            if let Some(run) = self.active.as_mut() {
                let _ = run.writer.push_event(crate::store::RunEvent::now(
                    ev.time_s,
                    "supervisor",
                    ev.reason.clone(),
                    super::event_details("the supervisor's intervention", &ev),
                ));
                if trips {
                    run.exec.fault(format!("safety supervisor: {}", ev.reason));
                }
            }
        }
    }

    /// Publish the snapshot (after every tick, and after a request or an e-stop so its answer
    /// never reads the old state).
    pub(super) fn publish_snapshot(&mut self) {
        let snap = self.snapshot_now();
        self.snapshot.send_replace(snap);
    }
}
