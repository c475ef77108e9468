//! The queue and the start of the next run: why it waits (said once per wait), its writer and
//! specimen prepared off the loop, and its executor started once they are ready.

use std::sync::Arc;

use biax_protocols::executor::{Executor, ExecutorConfig};
use biax_protocols::plan::Plan;
use biax_rig::supervisor::SupervisorState;
use biax_rig::{Rig, Sample, SpecimenMass};
use serde_json::json;
use tokio::sync::oneshot;
use tracing::{error, info};

use super::RunAction;
use super::loop_::ControlLoop;
use super::run::ActiveRun;
use super::specimen::{PreparedRun, SpecimenInBox, install_specimen};
use crate::store::{RunEvent, RunId, RunStop, RunWriter};
use crate::stream::StreamBody;

/// What starting a run off the loop gives: its writer and the specimen prepared for it, or why
/// it could not start.
type Started = Result<(RunWriter, Option<PreparedRun>), String>;

/// The next run while its writer (and specimen) are prepared off the loop.
pub(super) struct Starting {
    pub(super) id: RunId,
    plan: Box<Plan>,
    ready: oneshot::Receiver<Started>,
}

impl<R: Rig> ControlLoop<R> {
    /// No run is active: begin the one whose writer is ready, or start the next queued one's
    /// writer, or say (once) why the next one waits.
    pub(super) fn advance_queue(&mut self, sample: &Sample) {
        if let Some(starting) = self.starting.as_mut() {
            match starting.ready.try_recv() {
                Ok(result) => {
                    if let Some(Starting { id, plan, .. }) = self.starting.take() {
                        match result {
                            Ok((writer, prepared)) => self.begin_run(id, plan, writer, prepared),
                            Err(e) => self.run_did_not_start(id, e),
                        }
                    }
                }
                Err(oneshot::error::TryRecvError::Empty) => {}
                Err(oneshot::error::TryRecvError::Closed) => self.starting = None,
            }
        } else if let Some(why) = self.queue_waits(Some(sample)) {
            // Said once per wait (the snapshot carries it all along).
            if self.announced_wait.as_deref() != Some(why.as_str()) {
                info!(message = "A queued run waits for the rig.", reason = %why);
                self.stream.send(StreamBody::Event(
                    "run",
                    Arc::new(
                        json!({ "run_id": self.queue.front().map(|q| q.0.0), "state": "waiting", "reason": why }),
                    ),
                ));
                self.announced_wait = Some(why);
            }
        } else if let Some((id, plan)) = self.queue.pop_front() {
            self.announced_wait = None;
            self.start_writer(id, plan);
        }
    }

    /// Start the run's writer off the loop, and prepare its specimen there when the run fills
    /// the box (its `new_specimen` step) or finds it empty or holding only the start-up
    /// powder; otherwise the run goes on with the specimen in the box, as on the real rig.
    fn start_writer(&mut self, id: RunId, plan: Box<Plan>) {
        let (tx, rx) = oneshot::channel();
        let st = self.store.clone();
        let wc = self.writer_config.clone();
        let fills_itself = plan.fills_the_box();
        let prep = self
            .prepare
            .clone()
            .filter(|_| fills_itself || SpecimenInBox::replaceable(&self.status.specimen));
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
                            let _ = writer.finish(RunStop::faulted(reason.clone()));
                            Err(reason)
                        }
                    },
                });
            let _ = tx.send(started);
        });
        self.starting = Some(Starting {
            id,
            plan,
            ready: rx,
        });
    }

    /// The run's writer (and specimen) are ready: fill the box, start the executor, apply an
    /// operator's action that came meanwhile.
    fn begin_run(
        &mut self,
        id: RunId,
        plan: Box<Plan>,
        writer: RunWriter,
        prepared: Option<PreparedRun>,
    ) {
        let specimen = &plan.protocol.specimen;
        let stated_mass = SpecimenMass {
            mass_kg: specimen.mass_kg,
            particle_density_kg_per_m3: specimen.particle_density_kg_per_m3,
        };
        let fills_itself = plan.fills_the_box();
        let t = self.last_sample.as_ref().map_or(0.0, |s| s.time_s);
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
                    &mut self.status.specimen,
                    &mut self.stream,
                );
                self.rig.set_specimen(Some(mass));
            }
            None if fills_itself => {}
            None => self.goes_on_with_the_box(&writer, stated_mass, t),
        }
        let mut exec = Executor::new(*plan, self.ctx.clone(), ExecutorConfig::default());
        exec.start();
        let mut pending_abort = None;
        if let Some((_, action, who)) = self.pending.take().filter(|p| p.0 == id) {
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
        self.stream.send(StreamBody::Event(
            "run",
            Arc::new(json!({ "run_id": id.0, "state": "running" })),
        ));
        self.active = Some(ActiveRun {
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

    /// The run goes on with what the box holds: its mass where known, else the protocol's.
    fn goes_on_with_the_box(&mut self, writer: &RunWriter, stated_mass: SpecimenMass, t: f64) {
        let held = self.status.specimen.as_ref();
        let mass = held.and_then(|s| s.mass).unwrap_or(stated_mass);
        self.rig.set_specimen(Some(mass));
        let message = match held {
            Some(s) => format!("the run goes on with the specimen in the box: {}", s.summary),
            None => "the run goes on with whatever the box holds (no specimen recorded; a new_specimen step or the New specimen action records one)".to_string(),
        };
        let _ = writer.push_event(RunEvent::now(
            t,
            "specimen",
            &message,
            super::event_details("the specimen in the box", &held),
        ));
    }

    /// The run's writer or specimen could not be started: the run is faulted in the store.
    fn run_did_not_start(&mut self, id: RunId, reason: String) {
        error!(message = "Starting the run's writer failed.", run = id.0, error = %reason);
        self.stream.send(StreamBody::Event(
            "run",
            Arc::new(json!({ "run_id": id.0, "state": "faulted", "reason": reason })),
        ));
        let st = self.store.clone();
        self.finishing.push(tokio::task::spawn_blocking(move || {
            let _ = st.stop_run(id, &RunStop::faulted(reason));
        }));
    }

    /// Why the next queued run may not start now: a run never starts on a rig that the
    /// supervisor stopped; it waits for the reset (or, when not ready, for plausible
    /// readbacks); nor where its protocol's start requirements are not met.
    pub(super) fn queue_waits(&self, sample: Option<&Sample>) -> Option<String> {
        let (next, plan) = self.queue.front()?;
        if self.active.is_some() {
            return None;
        }
        let why = match self.rig.state() {
            SupervisorState::Armed => {
                let unmet = biax_protocols::start::unmet(
                    plan,
                    &self.ctx,
                    sample,
                    SpecimenInBox::contents(&self.status.specimen),
                );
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
                format!(
                    "the rig is not ready ({reason}); it starts once the readbacks are plausible"
                )
            }
            SupervisorState::Overloaded { reason } => {
                format!("the rig is overloaded ({reason}); it starts once the load is off")
            }
        };
        Some(format!("run {} waits: {why}", next.0))
    }
}
