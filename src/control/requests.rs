//! Operators' requests, served between ticks: queue a run, pause/resume/abort one, jog, stop,
//! reset, tare, and the daemon's shutdown.

use std::ops::ControlFlow;
use std::sync::Arc;

use biax_protocols::plan::Plan;
use biax_rig::{AxisCommand, LoadCellId, PlateCommand, PlateId, Rig};
use serde_json::json;
use tracing::{error, info, warn};

use super::loop_::ControlLoop;
use super::{ControlError, Reply, Request, RunAction};
use crate::store::{RunEvent, RunId, RunStop};
use crate::stream::StreamBody;

/// A stop for every plate.
fn stop_all_plates() -> Vec<PlateCommand> {
    PlateId::ALL
        .iter()
        .map(|&plate| PlateCommand {
            plate,
            command: AxisCommand::Stop,
        })
        .collect()
}

impl<R: Rig> ControlLoop<R> {
    /// Serve one request; `Break` once the loop must end (shutdown).
    pub(super) async fn handle_request(&mut self, req: Request) -> ControlFlow<()> {
        match req {
            Request::Enqueue(id, plan, first, reply) => self.enqueue(id, plan, first, reply),
            Request::Run(id, action, who, reply) => {
                let r = self.run_action(id, action, who);
                let _ = reply.send(r);
            }
            Request::Jog(plate, v, duration, reply) => {
                let r = self.jog(plate, v, duration).await;
                let _ = reply.send(r);
            }
            Request::Stop(who, reply) => {
                if let Some(run) = self.active.as_mut() {
                    run.abort(format!("(stop pressed by {who})"));
                }
                let r = self.rig.apply(&stop_all_plates()).await;
                let _ = reply.send(r.map_err(ControlError::from));
            }
            Request::Reset(reply) => {
                let r = self.rig.reset().await;
                if r.is_ok() {
                    // The drives answered: an e-stop that did not reach them is history.
                    self.status.estop_failure = None;
                }
                let _ = reply.send(r.map_err(ControlError::from));
            }
            Request::Tare(cells, reply) => {
                let r = self.tare(&cells).await;
                let _ = reply.send(r);
            }
            Request::Shutdown(reply) => {
                self.shutdown().await;
                let _ = reply.send(Ok(()));
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    }

    /// Queue a run (first in line for a new specimen); answers how many runs are ahead of it.
    fn enqueue(&mut self, id: RunId, plan: Box<Plan>, first: bool, reply: Reply<usize>) {
        if first {
            self.queue.push_front((id, plan));
        } else {
            self.queue.push_back((id, plan));
        }
        self.stream.send(StreamBody::Event(
            "run",
            Arc::new(json!({ "run_id": id.0, "state": "queued" })),
        ));
        // Runs ahead of it: the active one and those before it in the queue.
        let ahead = if first { 0 } else { self.queue.len() - 1 };
        let running = self.active.is_some() || self.starting.is_some();
        let _ = reply.send(Ok(ahead + usize::from(running)));
    }

    /// Pause, resume or abort a run: the running one, the one starting (applied once it
    /// exists), or a queued one (abort only: it leaves the queue).
    fn run_action(
        &mut self,
        id: RunId,
        action: RunAction,
        who: String,
    ) -> Result<(), ControlError> {
        match self.active.as_mut() {
            Some(run) if run.id == id => {
                match action {
                    RunAction::Pause => run.exec.pause(),
                    RunAction::Resume => run.exec.resume(),
                    RunAction::Abort => run.abort(format!("by {who}")),
                }
                return Ok(());
            }
            _ if self.starting.as_ref().map(|s| s.id) == Some(id) => {
                self.pending = Some((id, action, who));
                return Ok(());
            }
            _ => {}
        }
        let Some(pos) = self.queue.iter().position(|(q, _)| *q == id) else {
            return Err(ControlError::Conflict(format!(
                "run {} is neither running nor queued",
                id.0
            )));
        };
        if action != RunAction::Abort {
            return Err(ControlError::Conflict(format!(
                "run {} is queued, not running: it can only be aborted",
                id.0
            )));
        }
        self.queue.remove(pos);
        // The run never started: close its document in the store, off the loop.
        let st = self.store.clone();
        let reason = format!("removed from the queue by {who}");
        tokio::task::spawn_blocking(move || {
            if let Err(e) = st.stop_run(id, &RunStop::aborted(reason)) {
                error!(message = "Closing a dequeued run failed.", run = id.0, error = %e);
            }
        });
        self.stream.send(StreamBody::Event(
            "run",
            Arc::new(
                json!({ "run_id": id.0, "state": "aborted", "reason": format!("removed from the queue by {who}") }),
            ),
        ));
        Ok(())
    }

    /// Move one plate at `v` for `duration_s`, between runs only.
    async fn jog(&mut self, plate: PlateId, v: f64, duration_s: f64) -> Result<(), ControlError> {
        if self.active.is_some() {
            return Err(ControlError::Conflict(
                "a run is active: jogging is only possible between runs".into(),
            ));
        }
        let lim = biax_rig::limits::Limits::from_rig(self.rig.description());
        let a = lim.plate(plate).max_acceleration_m_per_s2;
        self.rig
            .apply(&[PlateCommand {
                plate,
                command: AxisCommand::Velocity {
                    velocity_m_per_s: v,
                    duration_s,
                    acceleration_m_per_s2: a,
                },
            }])
            .await
            .map_err(ControlError::from)
    }

    /// Tare `cells`; a running run records it.
    async fn tare(
        &mut self,
        cells: &[LoadCellId],
    ) -> Result<Vec<(LoadCellId, biax_rig::calibration::TareRecord)>, ControlError> {
        let r = self.rig.tare(cells).await.map_err(ControlError::from);
        if let (Ok(records), Some(run)) = (&r, self.active.as_mut()) {
            let _ = run.writer.push_event(RunEvent::now(
                records.first().map_or(0.0, |(_, t)| t.time_s),
                "tare",
                format!(
                    "tared {}",
                    cells.iter().map(|c| c.key()).collect::<Vec<_>>().join(", ")
                ),
                super::event_details("the tare records", &records),
            ));
        }
        r
    }

    /// The daemon shuts down: motion first, then the run, then the store.
    async fn shutdown(&mut self) {
        if let Err(e) = self.rig.apply(&stop_all_plates()).await {
            warn!(message = "Stopping the plates at shutdown failed.", error = %e);
        }
        let mut closed = None;
        if let Some(run) = self.active.take() {
            if let Some(s) = &self.last_sample {
                let _ = run.writer.push((**s).clone());
            }
            let t = self.last_sample.as_ref().map_or(0.0, |s| s.time_s);
            let _ = run.writer.push_event(RunEvent::now(
                t,
                "shutdown",
                "daemon shut down: motion stopped, run closed",
                serde_json::Value::Null,
            ));
            closed = Some(run.id.0);
            self.finish(run, RunStop::aborted("shutdown"));
        }
        let dequeued: Vec<i64> = self.queue.iter().map(|(id, _)| id.0).collect();
        for (id, _) in self.queue.drain(..) {
            let st = self.store.clone();
            self.finishing.push(tokio::task::spawn_blocking(move || {
                let _ = st.stop_run(id, &RunStop::aborted("shutdown before it started"));
            }));
        }
        for h in self.finishing.drain(..) {
            let _ = h.await;
        }
        match closed {
            Some(run) => {
                info!(message = "Control task stopped: motion halted, the running run closed as aborted (shutdown), store flushed.", run, queued_runs_closed = ?dequeued)
            }
            None => {
                info!(message = "Control task stopped: motion halted, no run was running, store flushed.", queued_runs_closed = ?dequeued)
            }
        }
    }
}
