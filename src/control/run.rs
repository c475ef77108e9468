//! The running run: each tick its executor, the samples and events it records, the rig
//! requests and commands it makes; and its end (announced, closed in the store off the loop).

use std::sync::Arc;
use std::sync::atomic::Ordering;

use biax_protocols::executor::{ExecEvent, ExecState, Executor};
use biax_rig::{Rig, Sample, SpecimenMass};
use serde_json::json;
use tracing::{error, info};

use super::loop_::ControlLoop;
use super::rig_requests::rig_request;
use super::snapshot::Publisher;
use super::specimen::{PreparedRun, specimen_used};
use crate::store::{RunEvent, RunId, RunStop, RunWriter};
use crate::stream::StreamBody;

/// The running run: its executor, its writer and what the loop keeps about it.
pub(super) struct ActiveRun {
    pub(super) id: RunId,
    pub(super) exec: Executor,
    pub(super) writer: RunWriter,
    pub(super) recorded: u64,
    /// Who aborted it and how ("by olga", "stop pressed by otto"), for the stop record.
    pub(super) abort_reason: Option<String>,
    /// The prepared specimen a `new_specimen` step fills in when it asks.
    pub(super) fill: Option<PreparedRun>,
    /// The mass the protocol states, for a box filled by hand.
    pub(super) stated_mass: SpecimenMass,
    /// Whether a step other than `new_specimen` ran: the specimen was compacted.
    pub(super) used_specimen: bool,
}

impl ActiveRun {
    pub(super) fn abort(&mut self, reason: String) {
        self.exec.abort(reason.clone());
        self.abort_reason.get_or_insert(reason);
    }
}

impl<R: Rig> ControlLoop<R> {
    /// Tick the running run's executor on `sample`; the run ends here once it is final.
    pub(super) async fn tick_run(&mut self, sample: &Arc<Sample>) {
        let Some(mut run) = self.active.take() else {
            return;
        };
        // A writer that failed between pushes (a full disk during a commit) faults the run
        // now, before another tick of motion.
        if let Some(e) = run.writer.error() {
            run.exec.fault(format!("the run store failed: {e}"));
        }
        let out = run.exec.tick(sample);
        if out.record {
            match run.writer.push((**sample).clone()) {
                Ok(()) => {
                    run.recorded += 1;
                    self.metrics.samples_stored.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => run.exec.fault(format!("the run store failed: {e}")),
            }
        }
        for ev in &out.events {
            self.record_exec_event(&mut run, ev);
        }
        for request in &out.rig_requests {
            let answer = rig_request(
                (*request, self.empty.as_deref()),
                &mut self.rig,
                &mut run,
                (&mut self.status.specimen, &mut self.stream),
                sample.time_s,
            )
            .await;
            run.exec.rig_request_done(answer);
        }
        if out.emergency_stop {
            self.estop_for_run(&run, sample.time_s).await;
        }
        if !out.commands.is_empty()
            && let Err(e) = self.rig.apply(&out.commands).await
        {
            run.exec.fault(format!("command refused: {}", e.message()));
        }
        let state = run.exec.state();
        if state.is_final() && out.commands.is_empty() {
            let stop = match state {
                ExecState::Done => RunStop::done(),
                ExecState::Aborted => RunStop::aborted(match &run.abort_reason {
                    Some(why) => format!("aborted {why}"),
                    None => "aborted".to_string(),
                }),
                _ => RunStop::faulted(run.exec.fault_reason().unwrap_or("fault")),
            };
            self.end_run(run, stop);
        } else {
            self.active = Some(run);
        }
    }

    /// An executor's event: in the run's record and on the stream.
    fn record_exec_event(&mut self, run: &mut ActiveRun, ev: &ExecEvent) {
        if let ExecEvent::StepStarted { index, .. } = ev
            && !run.exec.plan().steps[*index].action.is_new_specimen()
        {
            run.used_specimen = true;
        }
        let value = super::event_details("the executor's event", ev);
        let (kind, message, t) = describe(ev);
        let _ = run
            .writer
            .push_event(RunEvent::now(t, kind, message, value.clone()));
        self.stream.send(StreamBody::Event(
            "run",
            Arc::new(json!({ "run_id": run.id.0, "event": value })),
        ));
    }

    /// The run ended (`stop`): announced, the specimen counts it, closed in the store off the
    /// loop (flushing may take a moment).
    pub(super) fn end_run(&mut self, run: ActiveRun, stop: RunStop) {
        announce_end(run.id, &stop, &mut self.stream);
        specimen_used(&mut self.status.specimen, &run, &mut self.stream);
        self.finish(run, stop);
    }

    /// Close a run in the store off the loop.
    pub(super) fn finish(&mut self, mut run: ActiveRun, stop: RunStop) {
        let id = run.id;
        self.finishing.push(tokio::task::spawn_blocking(move || {
            if let Err(e) = run.writer.finish(stop) {
                error!(message = "Closing the run in the store failed.", run = id.0, error = %e);
            }
        }));
    }
}

/// Log that a run ended and tell the stream's clients.
fn announce_end(run: RunId, stop: &RunStop, stream: &mut Publisher) {
    info!(message = "Run ended.", run = run.0, state = ?stop.state, reason = %stop.reason);
    stream.send(StreamBody::Event(
        "run",
        Arc::new(
            json!({ "run_id": run.0, "state": stop.state, "reason": stop.reason, "fault": stop.fault }),
        ),
    ));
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
