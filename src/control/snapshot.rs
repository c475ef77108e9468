//! What the loop publishes: the snapshot after every tick and request, and the stream's
//! numbered messages.

use std::sync::Arc;

use biax_protocols::executor::ExecState;
use biax_rig::supervisor::SupervisorState;
use biax_rig::{Rig, Sample};
use serde::Serialize;
use tokio::sync::broadcast;

use super::health::LoopHealth;
use super::loop_::ControlLoop;
use super::specimen::SpecimenInBox;
use crate::stream::{StreamBody, StreamMsg};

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
    /// The last e-stop did not reach the drives: why (None once an e-stop or a reset has
    /// succeeded). The plates may still be moving: an operator must use the hardware e-stop.
    pub estop_failure: Option<String>,
    /// The clock the rig runs on, and its pace.
    pub clock: ClockStatus,
}

/// Which clock the rig's time is, and how fast it runs against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClockStatus {
    /// "wall": rig time is real time; "twin": the twin's own simulated time, advanced one
    /// control period per tick, never faster than real time.
    pub kind: ClockKind,
    /// Rig seconds per wall second over the last second or so (1 on the wall clock; below 1
    /// while the twin's specimen simulates slower than real time).
    pub rig_time_per_wall_time: f64,
}

/// See [`ClockStatus::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockKind {
    Wall,
    Twin,
}

impl Default for ClockStatus {
    fn default() -> Self {
        ClockStatus {
            kind: ClockKind::Wall,
            rig_time_per_wall_time: 1.0,
        }
    }
}

impl Snapshot {
    /// Before the first tick: nothing sampled, nothing queued.
    pub(super) fn at_start(supervisor: SupervisorState, specimen: Option<SpecimenInBox>) -> Self {
        Snapshot {
            sample: None,
            supervisor,
            run: None,
            queue: Vec::new(),
            ticks: 0,
            last_error: None,
            queue_waiting: None,
            specimen,
            loop_health: LoopHealth::default(),
            estop_failure: None,
            clock: ClockStatus::default(),
        }
    }
}

/// What the loop keeps besides the rig and the runs, for the snapshot.
#[derive(Debug, Default)]
pub(super) struct LoopStatus {
    pub ticks: u64,
    pub last_error: Option<String>,
    pub specimen: Option<SpecimenInBox>,
    pub health: LoopHealth,
    /// Why the last e-stop failed, until an e-stop or a reset succeeds.
    pub estop_failure: Option<String>,
    pub clock: ClockStatus,
}

/// The stream's sender, numbering its messages.
pub(super) struct Publisher {
    seq: u64,
    tx: broadcast::Sender<StreamMsg>,
}

impl Publisher {
    pub(super) fn new(tx: broadcast::Sender<StreamMsg>) -> Self {
        Publisher { seq: 0, tx }
    }

    /// Send to every stream client (none listening is fine).
    pub(super) fn send(&mut self, body: StreamBody) {
        self.seq += 1;
        let _ = self.tx.send(StreamMsg {
            seq: self.seq,
            body,
        });
    }
}

impl<R: Rig> ControlLoop<R> {
    /// The snapshot of now.
    pub(super) fn snapshot_now(&mut self) -> Snapshot {
        let starting = self.starting.as_ref().map(|s| s.id);
        self.status.health.refresh();
        Snapshot {
            sample: self.last_sample.clone(),
            supervisor: self.rig.state().clone(),
            run: self.active.as_ref().map(|r| RunStatus {
                id: r.id.0,
                state: r.exec.state(),
                step: r.exec.current_step(),
                step_label: r
                    .exec
                    .current_step()
                    .map(|i| r.exec.plan().steps[i].label.clone()),
                samples_recorded: r.recorded,
            }),
            // A run whose writer and specimen are being prepared is still waiting: it leads
            // the queue, so nothing reads the rig as idle in between.
            queue: starting
                .iter()
                .map(|id| id.0)
                .chain(self.queue.iter().map(|(id, _)| id.0))
                .collect(),
            ticks: self.status.ticks,
            last_error: self.status.last_error.clone(),
            queue_waiting: starting
                .is_none()
                .then(|| self.queue_waits(self.last_sample.as_deref()))
                .flatten(),
            specimen: self.status.specimen.clone(),
            loop_health: self.status.health.clone(),
            estop_failure: self.status.estop_failure.clone(),
            clock: self.status.clock,
        }
    }
}
