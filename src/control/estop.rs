//! The e-stop: its signal, which bypasses the request queue, and the loop's side, which stops
//! every plate and never drops a failure to do so (logged at error level, an alarm on the
//! stream, an event in the running run, and the rig's state and the API say so).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use biax_rig::Rig;
use serde_json::json;
use tokio::sync::Notify;
use tracing::{error, warn};

use super::loop_::ControlLoop;
use super::run::ActiveRun;
use crate::store::RunEvent;
use crate::stream::StreamBody;

/// The e-stop: a flag and a wake-up that bypass the request queue.
#[derive(Debug, Default)]
pub struct EstopSignal {
    pub(super) pending: AtomicBool,
    pub(super) notify: Notify,
    pub(super) requested_at: std::sync::Mutex<Option<Instant>>,
    /// Bumped each time an e-stop has been carried out.
    done: AtomicU64,
    done_notify: Notify,
    /// Why the last e-stop carried out failed (None: it reached the drives).
    failure: std::sync::Mutex<Option<String>>,
}

impl EstopSignal {
    /// Ask for an emergency stop; returns once it has been commanded (or after `wait`): true
    /// when it was carried out, which may have failed ([`EstopSignal::failure`]).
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

    /// Why the last e-stop carried out did not reach the drives (None: it did, or none has
    /// been carried out yet).
    pub fn failure(&self) -> Option<String> {
        self.failure
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// The loop has carried out an e-stop (`failure`: why it did not reach the drives): wake
    /// whoever waits in [`EstopSignal::trigger`].
    fn carried_out(&self, failure: Option<String>) {
        *self.failure.lock().unwrap_or_else(|e| e.into_inner()) = failure;
        self.done.fetch_add(1, Ordering::AcqRel);
        self.done_notify.notify_waiters();
    }
}

impl<R: Rig> ControlLoop<R> {
    /// An operator's e-stop, if one is pending: every plate is stopped, the snapshot says so
    /// before the answer goes out, and the running run is faulted.
    pub(super) async fn carry_out_estop(&mut self) {
        if !self.estop.pending.swap(false, Ordering::AcqRel) {
            return;
        }
        let result = self.rig.emergency_stop().await;
        let requested = self
            .estop
            .requested_at
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        if let Some(at) = requested {
            self.metrics
                .estop_latency
                .record_s(at.elapsed().as_secs_f64());
            self.estop_rest_pending.get_or_insert(at);
        }
        let failure = result.as_ref().err().map(failure_message);
        self.status.estop_failure = failure.clone();
        // The snapshot says `estopped` before the e-stop's answer goes out: a client that
        // reads the rig right after its 200 must not see the old state.
        self.publish_snapshot();
        self.estop.carried_out(failure);
        match result {
            Ok(()) => {
                warn!(message = "Emergency stop.", ok = true);
                self.stream.send(StreamBody::Event(
                    "alarm",
                    Arc::new(
                        json!({ "alarm": "emergency_stop", "message": "emergency stop: all plates stopped" }),
                    ),
                ));
            }
            Err(e) => {
                let t = self.last_sample.as_ref().map_or(0.0, |s| s.time_s);
                let run = self.active.take();
                self.estop_failed(&e, run.as_ref(), t);
                self.active = run;
            }
        }
        if let Some(run) = self.active.as_mut() {
            run.exec.fault("emergency stop");
        }
    }

    /// The running protocol asked for an e-stop (`run`, taken out of the loop while it ticks).
    pub(super) async fn estop_for_run(&mut self, run: &ActiveRun, t: f64) {
        match self.rig.emergency_stop().await {
            Ok(()) => self.status.estop_failure = None,
            Err(e) => self.estop_failed(&e, Some(run), t),
        }
    }

    /// An e-stop did not reach the drives: an operator must know. Logged at error level,
    /// raised as an alarm, recorded in the running run, kept for the snapshot.
    fn estop_failed(&mut self, e: &biax_rig::Error, run: Option<&ActiveRun>, t: f64) {
        let message = failure_message(e);
        error!(message = "The emergency stop did not reach the drives.", kind = e.kind().key(), error = %e);
        let alarm =
            json!({ "alarm": "emergency_stop_failed", "message": message, "kind": e.kind().key() });
        if let Some(run) = run {
            let _ = run
                .writer
                .push_event(RunEvent::now(t, "alarm", &message, alarm.clone()));
        }
        self.stream
            .send(StreamBody::Event("alarm", Arc::new(alarm)));
        self.status.estop_failure = Some(message);
    }
}

/// What operators read of an e-stop that failed.
fn failure_message(e: &biax_rig::Error) -> String {
    format!(
        "emergency stop failed: the stop did not reach the drives ({e}); the plates may still be moving: use the hardware emergency stop"
    )
}
