//! The executor: a pure state machine ticked at the control rate with the latest sample,
//! answering with plate commands. No I/O, no clock of its own: time comes with the sample.
//!
//! States: idle → running/holding → done, or aborted (abort, halt) or faulted (a stop condition
//! of the rig, a plate that does not move, a refused command). Pause stops motion — except that
//! the stress loop of an active hold keeps holding — and freezes the step's clock.
//!
//! Motion is commanded as *bounded* velocity commands re-issued every tick (each runs for
//! `deadman_s` and then stops by itself), so a stalled control loop stops the plates without
//! anybody's help; positions are commanded as moves, which the rig sends to drives that run on
//! their own in bounded segments refreshed every tick (`biax_rig::segments`), so the same
//! holds for them. A zero velocity is sent as a stop (or nothing at rest), never as a command
//! with zero speed.
//!
//! Here: the states, requests and the tick. Beside it, one job each: `observation` (what a
//! sample says), `steps` (a step's tick, by its [`Action`]; the position steps),
//! `stress_steps` (compact, unload), `new_specimen`, `until` (stop conditions),
//! `axis_control` (per-axis control to plate commands) and `no_move` (commanded motion must
//! show in the readback).

use biax_rig::{AxisCommand, PlateCommand, PlateId, Sample};
use serde::Serialize;

use crate::control::StressPidController;
use crate::plan::{Action, Plan, RigContext};

use axis_control::{AxisControl, PlateActivity};
use no_move::MotionWatch;
use observation::Observation;
use steps::{StepOutput, StepPhase, StepProgress};

mod axis_control;
mod new_specimen;
mod no_move;
mod observation;
mod steps;
mod stress_steps;
mod until;

/// The executor's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExecState {
    /// Not started.
    Idle,
    /// Executing a step.
    Running,
    /// Executing a hold step.
    Holding,
    /// Paused by the operator.
    Paused,
    /// All steps done.
    Done,
    /// Stopped by the operator (abort or halt); data kept.
    Aborted,
    /// Stopped by a fault.
    Faulted,
}

impl ExecState {
    /// True once the executor will not command motion again.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            ExecState::Done | ExecState::Aborted | ExecState::Faulted
        )
    }
}

/// Something that happened, for the run's event log.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ExecEvent {
    /// The state changed.
    StateChanged {
        /// Time (s, rig clock).
        time_s: f64,
        /// Old state.
        from: ExecState,
        /// New state.
        to: ExecState,
        /// Why.
        reason: String,
    },
    /// A step started.
    StepStarted {
        /// Time (s).
        time_s: f64,
        /// Index in the plan.
        index: usize,
        /// Path in the protocol.
        path: String,
        /// Label.
        label: String,
    },
    /// A step ended.
    StepFinished {
        /// Time (s).
        time_s: f64,
        /// Index in the plan.
        index: usize,
        /// Why it ended (which condition).
        reason: String,
    },
    /// Worth knowing, not a fault.
    Warning {
        /// Time (s).
        time_s: f64,
        /// What.
        message: String,
    },
}

/// What one tick asks for.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TickOutput {
    /// Commands for the rig (through the supervisor).
    pub commands: Vec<PlateCommand>,
    /// Whether this sample should be recorded (the step's sample rate).
    pub record: bool,
    /// Halt: stop everything now, as an emergency stop.
    pub emergency_stop: bool,
    /// Events since the last tick.
    pub events: Vec<ExecEvent>,
    /// What the executor needs the control loop to do on the rig besides motion (a
    /// `new_specimen` step's tare and fill); answered with [`Executor::rig_request_done`].
    pub rig_requests: Vec<RigRequest>,
}

/// Work on the rig that is not plate motion, asked of the control loop by a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RigRequest {
    /// Take the old specimen out (a simulated backend empties its box at once; on the real
    /// rig the loop pauses the run until the operator has emptied it).
    EmptyBox,
    /// Tare every load cell (the box is empty).
    TareLoadCells,
    /// Fill the box with the protocol's specimen (a simulated backend does it at once; on the
    /// real rig the loop pauses the run until the operator has filled it).
    FillSpecimen,
}

/// Tuning of the executor.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutorConfig {
    /// How long each velocity command runs unless renewed (s): the loop's dead-man time.
    pub deadman_s: f64,
    /// Window over which commanded motion must show readback progress (s).
    pub no_move_window_s: f64,
    /// Fraction of the commanded displacement the readback must show in that window.
    pub no_move_fraction: f64,
    /// Commanded displacement below which the no-move check is skipped (m).
    pub no_move_min_expected_m: f64,
    /// A plate is "at" a position within this distance (m).
    pub position_tolerance_m: f64,
    /// Time constant of strain (position) following in paths (s).
    pub strain_time_constant_s: f64,
    /// Band and time for the end of stress ramps and unloads: within max(2 %, 50 Pa) for this long (s).
    pub ramp_settle_s: f64,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        ExecutorConfig {
            deadman_s: 0.05,
            no_move_window_s: 1.0,
            no_move_fraction: 0.2,
            no_move_min_expected_m: 20e-6,
            position_tolerance_m: 5e-6,
            strain_time_constant_s: 0.2,
            ramp_settle_s: 1.0,
        }
    }
}

/// The executor of one plan.
#[derive(Debug, Clone)]
pub struct Executor {
    plan: Plan,
    rig: RigContext,
    cfg: ExecutorConfig,
    state: ExecState,
    /// State to return to after a pause.
    resume_to: ExecState,
    /// The step being executed.
    current: Option<StepProgress>,
    /// Index of the step to enter next.
    next_step: usize,
    /// The stress controllers of x and y.
    stress_pid: [StressPidController; 2],
    /// What each plate was last told to do.
    plate_activity: [PlateActivity; 4],
    /// Box lengths Lx, Ly strains count from (m): the run's start, or its new specimen.
    run_start_length_m: Option<[f64; 2]>,
    /// The last tick's time (s).
    last_time_s: Option<f64>,
    paused_since_s: Option<f64>,
    last_record_s: Option<f64>,
    events: Vec<ExecEvent>,
    stop_all_pending: bool,
    estop_pending: bool,
    record_final: bool,
    motion_watch: MotionWatch,
    fault_reason: Option<String>,
    requested: Option<Request>,
    rig_requests: Vec<RigRequest>,
    /// The control loop's answer to the last rig request, until the step takes it.
    rig_answer: Option<Result<(), String>>,
}

#[derive(Debug, Clone, PartialEq)]
enum Request {
    Start,
    Pause(String),
    Resume,
    Abort(String),
    Halt(String),
    Fault(String),
}

impl Executor {
    /// An executor for a plan on a rig, idle until [`Executor::start`].
    pub fn new(plan: Plan, rig: RigContext, cfg: ExecutorConfig) -> Self {
        let stress_pid = [
            StressPidController::new(rig.pid),
            StressPidController::new(rig.pid),
        ];
        Executor {
            plan,
            rig,
            cfg,
            state: ExecState::Idle,
            resume_to: ExecState::Running,
            current: None,
            next_step: 0,
            stress_pid,
            plate_activity: [PlateActivity::Idle; 4],
            run_start_length_m: None,
            last_time_s: None,
            paused_since_s: None,
            last_record_s: None,
            events: Vec::new(),
            stop_all_pending: false,
            estop_pending: false,
            record_final: false,
            motion_watch: MotionWatch::new(),
            fault_reason: None,
            requested: None,
            rig_requests: Vec::new(),
            rig_answer: None,
        }
    }

    /// The plan.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The current state.
    pub fn state(&self) -> ExecState {
        self.state
    }

    /// Index of the step being executed, if any.
    pub fn current_step(&self) -> Option<usize> {
        self.current.as_ref().map(|s| s.index)
    }

    /// Why the executor faulted, if it did.
    pub fn fault_reason(&self) -> Option<&str> {
        self.fault_reason.as_deref()
    }

    /// Start at the next tick.
    pub fn start(&mut self) {
        self.requested = Some(Request::Start);
    }

    /// Pause at the next tick.
    pub fn pause(&mut self) {
        self.requested = Some(Request::Pause("paused by operator".into()));
    }

    /// Pause at the next tick, saying why (the run waits for the operator, e.g. to fill the
    /// box); resumed like an operator's pause.
    pub fn pause_for(&mut self, reason: impl Into<String>) {
        self.requested = Some(Request::Pause(reason.into()));
    }

    /// Resume at the next tick.
    pub fn resume(&mut self) {
        self.requested = Some(Request::Resume);
    }

    /// The control loop's answer to the step's last [`RigRequest`]: an error faults the run.
    pub fn rig_request_done(&mut self, result: Result<(), String>) {
        self.rig_answer = Some(result);
    }

    /// Stop motion and end the run as aborted (data kept).
    pub fn abort(&mut self, reason: impl Into<String>) {
        self.requested = Some(Request::Abort(reason.into()));
    }

    /// Stop now (emergency stop), no further motion, end as aborted.
    pub fn halt(&mut self, reason: impl Into<String>) {
        self.requested = Some(Request::Halt(reason.into()));
    }

    /// Something outside (the rig, the supervisor, the store) failed: stop and end as faulted.
    pub fn fault(&mut self, reason: impl Into<String>) {
        let reason = reason.into();
        // A fault wins over any pending operator request.
        self.requested = Some(Request::Fault(reason));
    }

    fn set_state(&mut self, t: f64, to: ExecState, reason: impl Into<String>) {
        if self.state != to {
            self.events.push(ExecEvent::StateChanged {
                time_s: t,
                from: self.state,
                to,
                reason: reason.into(),
            });
            self.state = to;
        }
    }

    fn finish(&mut self, t: f64, to: ExecState, reason: String) {
        if self.state.is_final() {
            return;
        }
        if let Some(step) = self.current.take() {
            self.events.push(ExecEvent::StepFinished {
                time_s: t,
                index: step.index,
                reason: format!("run ended: {reason}"),
            });
        }
        if to == ExecState::Faulted {
            self.fault_reason = Some(reason.clone());
        }
        self.stop_all_pending = true;
        self.record_final = true;
        self.set_state(t, to, reason);
    }

    /// One control tick.
    pub fn tick(&mut self, sample: &Sample) -> TickOutput {
        let o = self.observe(sample);
        let dt = self.last_time_s.map_or(0.0, |t| (o.time_s - t).max(0.0));
        self.last_time_s = Some(o.time_s);
        let mut commands = Vec::new();

        if let Some(req) = self.requested.take() {
            self.handle_request(&o, req);
        }
        if !self.state.is_final()
            && self.state != ExecState::Idle
            && let Some(reason) = self.check_no_move(&o)
        {
            self.finish(o.time_s, ExecState::Faulted, reason);
        }

        match self.state {
            ExecState::Running | ExecState::Holding => self.run_steps(&o, dt, &mut commands),
            ExecState::Paused => self.paused_tick(&o, dt, &mut commands),
            _ => {}
        }
        if self.stop_all_pending {
            self.stop_all_pending = false;
            commands.clear();
            for plate in PlateId::ALL {
                commands.push(PlateCommand {
                    plate,
                    command: AxisCommand::Stop,
                });
                self.plate_activity[plate.index()] = PlateActivity::Idle;
            }
        }
        self.note_commands(&o, &commands);
        let record = self.should_record(o.time_s);
        TickOutput {
            commands,
            record,
            emergency_stop: std::mem::take(&mut self.estop_pending),
            events: std::mem::take(&mut self.events),
            rig_requests: std::mem::take(&mut self.rig_requests),
        }
    }

    fn should_record(&mut self, t: f64) -> bool {
        if self.record_final {
            self.record_final = false;
            self.last_record_s = Some(t);
            return true;
        }
        if !matches!(
            self.state,
            ExecState::Running | ExecState::Holding | ExecState::Paused
        ) {
            return false;
        }
        let rate = self
            .current
            .as_ref()
            .and_then(|s| self.plan.steps[s.index].sample_rate_hz);
        let due = match (rate, self.last_record_s) {
            (None, _) | (_, None) => true,
            (Some(r), Some(last)) => t - last >= 1.0 / r - 1e-9,
        };
        if due {
            self.last_record_s = Some(t);
        }
        due
    }

    fn handle_request(&mut self, o: &Observation, req: Request) {
        match req {
            Request::Start => {
                if self.state == ExecState::Idle {
                    self.run_start_length_m = Some(o.length_m);
                    self.reset_watch_windows(o);
                    self.set_state(o.time_s, ExecState::Running, "started");
                }
            }
            Request::Pause(reason) => {
                if matches!(self.state, ExecState::Running | ExecState::Holding) {
                    self.resume_to = self.state;
                    self.paused_since_s = Some(o.time_s);
                    self.set_state(o.time_s, ExecState::Paused, reason);
                }
            }
            Request::Resume => {
                if self.state == ExecState::Paused {
                    if let (Some(since), Some(step)) =
                        (self.paused_since_s.take(), self.current.as_mut())
                    {
                        step.paused_s += o.time_s - since;
                    }
                    self.reset_watch_windows(o);
                    let to = self.resume_to;
                    self.set_state(o.time_s, to, "resumed by operator");
                }
            }
            Request::Abort(reason) => {
                self.finish(o.time_s, ExecState::Aborted, format!("aborted: {reason}"))
            }
            Request::Halt(reason) => {
                if !self.state.is_final() {
                    self.estop_pending = true;
                }
                self.finish(o.time_s, ExecState::Aborted, format!("halted: {reason}"));
            }
            Request::Fault(reason) => self.finish(o.time_s, ExecState::Faulted, reason),
        }
    }

    /// The next step starts (or, after the last, the run is done); false when none is left.
    fn enter_step(&mut self, o: &Observation) -> bool {
        if self.next_step >= self.plan.steps.len() {
            self.finish(o.time_s, ExecState::Done, "all steps done".into());
            return false;
        }
        let index = self.next_step;
        self.next_step += 1;
        let ps = &self.plan.steps[index];
        self.events.push(ExecEvent::StepStarted {
            time_s: o.time_s,
            index,
            path: ps.path.clone(),
            label: ps.label.clone(),
        });
        let phase = StepPhase::first(&ps.action, o.time_s);
        let to = if matches!(ps.action, Action::Hold(_)) {
            ExecState::Holding
        } else {
            ExecState::Running
        };
        self.set_state(o.time_s, to, format!("step {index} ({})", ps.label));
        for pid in &mut self.stress_pid {
            pid.reset();
        }
        self.current = Some(StepProgress {
            index,
            started_s: o.time_s,
            paused_s: 0.0,
            start: *o,
            peak_stress_pa: o.stress_pa,
            phase,
            entered: false,
        });
        // A new step records its first sample whatever its rate.
        self.last_record_s = None;
        true
    }

    fn run_steps(&mut self, o: &Observation, dt: f64, commands: &mut Vec<PlateCommand>) {
        // Plates that a finished step left moving: stopped unless the next step commands them.
        let mut to_stop = [false; 4];
        // Several steps may end within one tick (zero-length moves, conditions already met);
        // bound the chain so one tick stays cheap.
        for _ in 0..16 {
            if self.current.is_none() && !self.enter_step(o) {
                break;
            }
            let Some(mut progress) = self.current.take() else {
                break;
            };
            let StepOutput {
                control,
                moves,
                done,
                warnings,
            } = self.step_tick(&mut progress, o);
            self.events.extend(warnings);
            if let Some(reason) = done {
                self.events.push(ExecEvent::StepFinished {
                    time_s: o.time_s,
                    index: progress.index,
                    reason,
                });
                commands.clear();
                for p in PlateId::ALL {
                    if self.plate_activity[p.index()] != PlateActivity::Idle {
                        to_stop[p.index()] = true;
                        self.plate_activity[p.index()] = PlateActivity::Idle;
                    }
                }
                continue;
            }
            for m in &moves {
                self.plate_activity[m.plate.index()] = PlateActivity::Move;
            }
            commands.extend(moves);
            self.current = Some(progress);
            self.axis_commands(o, dt, &control, commands);
            break;
        }
        for p in PlateId::ALL {
            if to_stop[p.index()] && !commands.iter().any(|c| c.plate == p) {
                commands.push(PlateCommand {
                    plate: p,
                    command: AxisCommand::Stop,
                });
            }
        }
    }

    fn paused_tick(&mut self, o: &Observation, dt: f64, commands: &mut Vec<PlateCommand>) {
        // Motion stops; a hold's stress loop keeps holding.
        let action = self
            .current
            .as_ref()
            .map(|progress| &self.plan.steps[progress.index].action);
        let control = match action {
            Some(Action::Hold(h)) => [AxisControl::hold(&h.x), AxisControl::hold(&h.y)],
            _ => [AxisControl::Position, AxisControl::Position],
        };
        self.axis_commands(o, dt, &control, commands);
    }
}
