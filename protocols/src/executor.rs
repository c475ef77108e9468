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

use biax_rig::motion::{self, Trajectory};
use biax_rig::{AxisCommand, BoxAxis, LoadCellId, PlateCommand, PlateId, Sample};
use serde::Serialize;

use crate::control::{StressPidController, crossed};
use crate::plan::{Plan, RigContext, axis_name};
use crate::spec::{AxisHold, AxisTarget, Drive, Sides, Step};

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

/// What the executor reads from a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Obs {
    t: f64,
    pos: [f64; 4],
    vel: [f64; 4],
    /// Lx, Ly (m).
    l: [f64; 2],
    /// σx, σy (Pa).
    sigma: [f64; 2],
    /// Normal force of LC2 (x) and LC3 (y) (N).
    force: [f64; 2],
    /// True strain of x and y since the run's start.
    eps: [f64; 2],
    void_ratio: f64,
}

fn ai(axis: BoxAxis) -> usize {
    match axis {
        BoxAxis::X => 0,
        BoxAxis::Y => 1,
    }
}

/// Per axis, what the step wants this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
enum AxisCtl {
    /// Plates stay (stopped once).
    Position,
    /// Leave the plates alone (a move is under way).
    Keep,
    /// Change the box length at dL/dt (m/s).
    Rate { dl_dt: f64, sides: Sides },
    /// Closed-loop stress.
    Stress { target_pa: f64, sides: Sides },
    /// Follow a strain (and its rate).
    Strain {
        eps: f64,
        eps_rate: f64,
        sides: Sides,
    },
}

/// What a step wants this tick.
struct StepTick {
    ctl: [AxisCtl; 2],
    moves: Vec<PlateCommand>,
    done: Option<String>,
    warnings: Vec<ExecEvent>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Active {
    Idle,
    Velocity,
    Move,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    None,
    /// Stress steps: current level, when it started, since when within the band, when settled.
    Level {
        i: usize,
        since_s: f64,
        in_band_since: Option<f64>,
        settled_at: Option<f64>,
    },
    /// End of a ramp: since when within the band.
    Settle {
        in_band_since: Option<f64>,
    },
    /// A new specimen: which part of it is under way.
    NewSpecimen(NewSpecimenStage),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum NewSpecimenStage {
    /// The plates on their way to the filling position.
    Homing,
    /// Waiting for the box to be emptied.
    Emptying,
    /// Waiting for the tare's answer.
    Taring,
    /// Waiting for the box to be filled.
    Filling,
}

#[derive(Debug, Clone, PartialEq)]
struct StepRt {
    index: usize,
    started_s: f64,
    paused_s: f64,
    start: Obs,
    peak: [f64; 2],
    phase: Phase,
    entered: bool,
}

#[derive(Debug, Clone, PartialEq)]
struct MoveWatch {
    traj: [Option<Trajectory>; 4],
    window_t0: [f64; 4],
    /// Readback position at the window's start (m).
    window_p0: [f64; 4],
    /// Signed displacement the commands asked for over the window (m): a move there and back
    /// asks for none, so readback noise is never mistaken for progress or for its absence.
    expected_m: [f64; 4],
    last_t: Option<f64>,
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
    step: Option<StepRt>,
    next_step: usize,
    pid: [StressPidController; 2],
    active: [Active; 4],
    run_l0: Option<[f64; 2]>,
    last_t: Option<f64>,
    paused_since: Option<f64>,
    last_record_t: Option<f64>,
    events: Vec<ExecEvent>,
    stop_all_pending: bool,
    estop_pending: bool,
    record_final: bool,
    watch: MoveWatch,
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
        let pid = [
            StressPidController::new(rig.pid),
            StressPidController::new(rig.pid),
        ];
        Executor {
            plan,
            rig,
            cfg,
            state: ExecState::Idle,
            resume_to: ExecState::Running,
            step: None,
            next_step: 0,
            pid,
            active: [Active::Idle; 4],
            run_l0: None,
            last_t: None,
            paused_since: None,
            last_record_t: None,
            events: Vec::new(),
            stop_all_pending: false,
            estop_pending: false,
            record_final: false,
            watch: MoveWatch {
                traj: [None, None, None, None],
                window_t0: [0.0; 4],
                window_p0: [0.0; 4],
                expected_m: [0.0; 4],
                last_t: None,
            },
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
        self.step.as_ref().map(|s| s.index)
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
        if let Some(step) = self.step.take() {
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

    fn observe(&mut self, s: &Sample) -> Obs {
        let d = &s.derived;
        let l = [d.lx_m, d.ly_m];
        let l0 = *self.run_l0.get_or_insert(l);
        let eps = [0, 1].map(|i| {
            if l[i] > 0.0 && l0[i] > 0.0 {
                (l0[i] / l[i]).ln()
            } else {
                0.0
            }
        });
        let void_ratio = if self.plan.solid_volume_m3 > 0.0 {
            d.volume_m3 / self.plan.solid_volume_m3 - 1.0
        } else {
            f64::NAN
        };
        Obs {
            t: s.time_s,
            pos: s.axes.map(|a| a.position_m),
            vel: s.axes.map(|a| a.velocity_m_per_s),
            l,
            sigma: [d.stress_x_pa, d.stress_y_pa],
            force: [
                s.load_cell(LoadCellId::Lc2).wrench.normal_force_n,
                s.load_cell(LoadCellId::Lc3).wrench.normal_force_n,
            ],
            eps,
            void_ratio,
        }
    }

    /// One control tick.
    pub fn tick(&mut self, sample: &Sample) -> TickOutput {
        let o = self.observe(sample);
        let dt = self.last_t.map_or(0.0, |t| (o.t - t).max(0.0));
        self.last_t = Some(o.t);
        let mut commands = Vec::new();

        if let Some(req) = self.requested.take() {
            self.handle_request(&o, req);
        }
        if !self.state.is_final()
            && self.state != ExecState::Idle
            && let Some(reason) = self.check_no_move(&o)
        {
            self.finish(o.t, ExecState::Faulted, reason);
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
                self.active[plate.index()] = Active::Idle;
            }
        }
        self.note_commands(&o, &commands);
        let record = self.should_record(o.t);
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
            self.last_record_t = Some(t);
            return true;
        }
        if !matches!(
            self.state,
            ExecState::Running | ExecState::Holding | ExecState::Paused
        ) {
            return false;
        }
        let rate = self
            .step
            .as_ref()
            .and_then(|s| self.plan.steps[s.index].step.sample_rate_hz);
        let due = match (rate, self.last_record_t) {
            (None, _) | (_, None) => true,
            (Some(r), Some(last)) => t - last >= 1.0 / r - 1e-9,
        };
        if due {
            self.last_record_t = Some(t);
        }
        due
    }

    fn handle_request(&mut self, o: &Obs, req: Request) {
        match req {
            Request::Start => {
                if self.state == ExecState::Idle {
                    self.run_l0 = Some(o.l);
                    self.reset_watch_windows(o);
                    self.set_state(o.t, ExecState::Running, "started");
                }
            }
            Request::Pause(reason) => {
                if matches!(self.state, ExecState::Running | ExecState::Holding) {
                    self.resume_to = self.state;
                    self.paused_since = Some(o.t);
                    self.set_state(o.t, ExecState::Paused, reason);
                }
            }
            Request::Resume => {
                if self.state == ExecState::Paused {
                    if let (Some(since), Some(step)) =
                        (self.paused_since.take(), self.step.as_mut())
                    {
                        step.paused_s += o.t - since;
                    }
                    self.reset_watch_windows(o);
                    let to = self.resume_to;
                    self.set_state(o.t, to, "resumed by operator");
                }
            }
            Request::Abort(reason) => {
                self.finish(o.t, ExecState::Aborted, format!("aborted: {reason}"))
            }
            Request::Halt(reason) => {
                if !self.state.is_final() {
                    self.estop_pending = true;
                }
                self.finish(o.t, ExecState::Aborted, format!("halted: {reason}"));
            }
            Request::Fault(reason) => self.finish(o.t, ExecState::Faulted, reason),
        }
    }

    fn reset_watch_windows(&mut self, o: &Obs) {
        for i in 0..4 {
            self.watch.window_t0[i] = o.t;
            self.watch.window_p0[i] = o.pos[i];
            self.watch.expected_m[i] = 0.0;
        }
    }

    /// "No silent no-move": commanded motion must show up in the readback.
    fn check_no_move(&mut self, o: &Obs) -> Option<String> {
        let w = &mut self.watch;
        let last = w.last_t.replace(o.t);
        for p in PlateId::ALL {
            let i = p.index();
            if let (Some(tr), Some(t0)) = (&w.traj[i], last) {
                w.expected_m[i] += tr.state_at(o.t).0 - tr.state_at(t0).0;
            }
            if o.t - w.window_t0[i] >= self.cfg.no_move_window_s {
                let expected = w.expected_m[i].abs();
                // Progress in the commanded direction (negative if it went the other way).
                let moved = (o.pos[i] - w.window_p0[i]) * w.expected_m[i].signum();
                let span = o.t - w.window_t0[i];
                w.window_t0[i] = o.t;
                w.window_p0[i] = o.pos[i];
                w.expected_m[i] = 0.0;
                if expected >= self.cfg.no_move_min_expected_m
                    && moved < self.cfg.no_move_fraction * expected
                {
                    return Some(format!(
                        "plate {p} did not move: commanded {:.3} mm over the last {span:.2} s, readback moved {:.3} mm",
                        expected * 1e3,
                        moved * 1e3
                    ));
                }
            }
        }
        None
    }

    fn note_commands(&mut self, o: &Obs, commands: &[PlateCommand]) {
        for c in commands {
            let i = c.plate.index();
            let (p, v) = (o.pos[i], o.vel[i]);
            let a_max = self.rig.limits.plates[i].max_acceleration_m_per_s2;
            self.watch.traj[i] = Some(motion::plan_command(o.t, p, v, &c.command, a_max));
        }
    }

    fn enter_step(&mut self, o: &Obs) -> bool {
        if self.next_step >= self.plan.steps.len() {
            self.finish(o.t, ExecState::Done, "all steps done".into());
            return false;
        }
        let index = self.next_step;
        self.next_step += 1;
        let ps = &self.plan.steps[index];
        self.events.push(ExecEvent::StepStarted {
            time_s: o.t,
            index,
            path: ps.path.clone(),
            label: ps.label.clone(),
        });
        let phase = match ps.step.compact.as_ref().map(|c| &c.drive) {
            Some(Drive::StressSteps { .. }) => Phase::Level {
                i: 0,
                since_s: o.t,
                in_band_since: None,
                settled_at: None,
            },
            Some(Drive::StressRamp { .. }) => Phase::Settle {
                in_band_since: None,
            },
            _ if ps.step.unload.is_some() => Phase::Settle {
                in_band_since: None,
            },
            _ if ps.step.new_specimen.is_some() => Phase::NewSpecimen(NewSpecimenStage::Homing),
            _ => Phase::None,
        };
        let to = if ps.step.hold.is_some() {
            ExecState::Holding
        } else {
            ExecState::Running
        };
        self.set_state(o.t, to, format!("step {index} ({})", ps.label));
        for pid in &mut self.pid {
            pid.reset();
        }
        self.step = Some(StepRt {
            index,
            started_s: o.t,
            paused_s: 0.0,
            start: *o,
            peak: o.sigma,
            phase,
            entered: false,
        });
        // A new step records its first sample whatever its rate.
        self.last_record_t = None;
        true
    }

    fn run_steps(&mut self, o: &Obs, dt: f64, commands: &mut Vec<PlateCommand>) {
        // Plates that a finished step left moving: stopped unless the next step commands them.
        let mut to_stop = [false; 4];
        // Several steps may end within one tick (zero-length moves, conditions already met);
        // bound the chain so one tick stays cheap.
        for _ in 0..16 {
            if self.step.is_none() && !self.enter_step(o) {
                break;
            }
            let Some(mut rt) = self.step.take() else {
                break;
            };
            let StepTick {
                ctl,
                moves,
                done,
                warnings,
            } = self.step_logic(&mut rt, o);
            self.events.extend(warnings);
            if let Some(reason) = done {
                self.events.push(ExecEvent::StepFinished {
                    time_s: o.t,
                    index: rt.index,
                    reason,
                });
                commands.clear();
                for p in PlateId::ALL {
                    if self.active[p.index()] != Active::Idle {
                        to_stop[p.index()] = true;
                        self.active[p.index()] = Active::Idle;
                    }
                }
                continue;
            }
            for m in &moves {
                self.active[m.plate.index()] = Active::Move;
            }
            commands.extend(moves);
            self.step = Some(rt);
            self.axis_commands(o, dt, &ctl, commands);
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

    fn paused_tick(&mut self, o: &Obs, dt: f64, commands: &mut Vec<PlateCommand>) {
        // Motion stops; a hold's stress loop keeps holding.
        let mut ctl = [AxisCtl::Position, AxisCtl::Position];
        if let Some(rt) = &self.step
            && let Some(h) = &self.plan.steps[rt.index].step.hold
        {
            for (i, hold) in [h.x, h.y].iter().enumerate() {
                if let AxisHold::Stress { stress_pa } = hold {
                    ctl[i] = AxisCtl::Stress {
                        target_pa: *stress_pa,
                        sides: Sides::Symmetric,
                    };
                }
            }
        }
        self.axis_commands(o, dt, &ctl, commands);
    }

    fn hold_ctl(h: &AxisHold) -> AxisCtl {
        match h {
            AxisHold::Position => AxisCtl::Position,
            AxisHold::Stress { stress_pa } => AxisCtl::Stress {
                target_pa: *stress_pa,
                sides: Sides::Symmetric,
            },
        }
    }

    /// The step's wishes for this tick: per-axis control, one-shot moves, and whether it ended.
    fn step_logic(&mut self, rt: &mut StepRt, o: &Obs) -> StepTick {
        let first = !rt.entered;
        if let Some(n) = self.plan.steps[rt.index].step.new_specimen {
            rt.entered = true;
            let mut moves = Vec::new();
            let done = self.new_specimen_tick(rt, o, n, first, &mut moves);
            if done.is_some() {
                // Strains count from the freshly filled box, not from where the run began.
                self.run_l0 = Some(o.l);
            }
            return StepTick {
                ctl: [AxisCtl::Keep, AxisCtl::Keep],
                moves,
                done,
                warnings: Vec::new(),
            };
        }
        let step: &Step = &self.plan.steps[rt.index].step;
        let elapsed = o.t - rt.started_s - rt.paused_s;
        rt.entered = true;
        let mut ctl = [AxisCtl::Position, AxisCtl::Position];
        let mut moves = Vec::new();
        let mut done: Option<String> = None;
        let mut warnings = Vec::new();
        let tol = self.cfg.position_tolerance_m;
        let main_axis = step
            .compact
            .as_ref()
            .map(|c| c.axis)
            .or(step.unload.as_ref().map(|u| u.axis));
        for i in 0..2 {
            rt.peak[i] = rt.peak[i].max(o.sigma[i]);
        }
        let direction = self.loading_direction(step, rt);

        if let Some(a) = &step.approach {
            let mut axes_moving = [false; 2];
            for &p in &a.plates {
                let i = p.index();
                if let Some(target) = a.positions_m.as_ref().and_then(|m| m.get(&p)) {
                    if first {
                        moves.push(PlateCommand {
                            plate: p,
                            command: AxisCommand::MoveTo {
                                position_m: *target,
                                velocity_m_per_s: a.speed_m_per_s,
                                acceleration_m_per_s2: self.rig.limits.plates[i]
                                    .max_acceleration_m_per_s2,
                            },
                        });
                    }
                } else {
                    axes_moving[ai(p.axis())] = true;
                }
            }
            // Plates without a target close in at the speed, per axis.
            for axis in [BoxAxis::X, BoxAxis::Y] {
                let k = ai(axis);
                if axes_moving[k] {
                    let plates: Vec<PlateId> = a
                        .plates
                        .iter()
                        .copied()
                        .filter(|p| p.axis() == axis)
                        .collect();
                    let sides = if plates.len() == 2 {
                        Sides::Symmetric
                    } else {
                        Sides::OneSided { plate: plates[0] }
                    };
                    let n = plates.len() as f64;
                    ctl[k] = AxisCtl::Rate {
                        dl_dt: -a.speed_m_per_s * n,
                        sides,
                    };
                } else if a.plates.iter().any(|p| p.axis() == axis) {
                    ctl[k] = AxisCtl::Keep;
                }
            }
            if let Some(f) = a.contact_force_n {
                for axis in [BoxAxis::X, BoxAxis::Y] {
                    if a.plates.iter().any(|p| p.axis() == axis) && o.force[ai(axis)] >= f {
                        done = Some(format!(
                            "contact felt on {}: {:.2} N ≥ {f} N",
                            axis_name(axis),
                            o.force[ai(axis)]
                        ));
                    }
                }
            }
            if let Some(targets) = &a.positions_m
                && !first
                && targets
                    .iter()
                    .all(|(p, x)| (o.pos[p.index()] - x).abs() <= tol && o.vel[p.index()] == 0.0)
            {
                done = Some("plates at their positions".into());
            }
        } else if let Some(m) = &step.move_to {
            if first {
                for (p, x) in &m.positions_m {
                    moves.push(PlateCommand {
                        plate: *p,
                        command: AxisCommand::MoveTo {
                            position_m: *x,
                            velocity_m_per_s: m.speed_m_per_s,
                            acceleration_m_per_s2: self.rig.limits.plates[p.index()]
                                .max_acceleration_m_per_s2,
                        },
                    });
                }
            }
            ctl = [AxisCtl::Keep, AxisCtl::Keep];
            let at = m
                .positions_m
                .iter()
                .all(|(p, x)| (o.pos[p.index()] - x).abs() <= tol && o.vel[p.index()] == 0.0);
            if at && !first {
                done = Some("plates at their positions".into());
            } else if at
                && first
                && m.positions_m
                    .iter()
                    .all(|(p, x)| (o.pos[p.index()] - x).abs() <= tol)
            {
                moves.clear();
                done = Some("plates already at their positions".into());
            }
        } else if let Some(c) = &step.compact {
            let k = ai(c.axis);
            ctl[1 - k] = Self::hold_ctl(&c.other_axis);
            match &c.drive {
                Drive::Velocity { speed_m_per_s } => {
                    ctl[k] = AxisCtl::Rate {
                        dl_dt: -speed_m_per_s,
                        sides: c.sides,
                    }
                }
                Drive::StrainRate { rate_per_s } => {
                    ctl[k] = AxisCtl::Rate {
                        dl_dt: -rate_per_s * o.l[k],
                        sides: c.sides,
                    }
                }
                Drive::StressRamp {
                    rate_pa_per_s,
                    target_stress_pa,
                } => {
                    let s0 = rt.start.sigma[k];
                    let dir = if *target_stress_pa >= s0 { 1.0 } else { -1.0 };
                    let ramp = s0 + dir * rate_pa_per_s * elapsed;
                    let ramp_done = (ramp - target_stress_pa) * dir >= 0.0;
                    let target = if ramp_done { *target_stress_pa } else { ramp };
                    ctl[k] = AxisCtl::Stress {
                        target_pa: target,
                        sides: c.sides,
                    };
                    if ramp_done && self.settled(&mut rt.phase, o, k, *target_stress_pa) {
                        done = Some(format!("stress ramp reached {target_stress_pa} Pa"));
                    }
                }
                Drive::StressSteps { levels_pa, settle } => {
                    if let Phase::Level {
                        i,
                        since_s,
                        in_band_since,
                        settled_at,
                    } = &mut rt.phase
                    {
                        let level = levels_pa[*i];
                        ctl[k] = AxisCtl::Stress {
                            target_pa: level,
                            sides: c.sides,
                        };
                        let band = level.abs() * settle.tolerance_pct / 100.0;
                        let in_band = (o.sigma[k] - level).abs() <= band;
                        if settled_at.is_none() {
                            if in_band {
                                let since = *in_band_since.get_or_insert(o.t);
                                if o.t - since >= settle.within_s {
                                    *settled_at = Some(o.t);
                                }
                            } else {
                                *in_band_since = None;
                            }
                        }
                        let timed_out = o.t - *since_s >= settle.max_wait_s;
                        let advance = match settled_at {
                            Some(at) => o.t - *at >= settle.hold_s,
                            None => timed_out,
                        };
                        if timed_out && settled_at.is_none() {
                            warnings.push(ExecEvent::Warning {
                                time_s: o.t,
                                message: format!(
                                    "stress level {level} Pa did not settle within {} s (σ = {:.0} Pa); going on",
                                    settle.max_wait_s, o.sigma[k]
                                ),
                            });
                        }
                        if advance {
                            if *i + 1 < levels_pa.len() {
                                *i += 1;
                                *since_s = o.t;
                                *in_band_since = None;
                                *settled_at = None;
                            } else {
                                done = Some(format!("all {} stress levels done", levels_pa.len()));
                            }
                        }
                    }
                }
            }
        } else if let Some(h) = &step.hold {
            ctl = [Self::hold_ctl(&h.x), Self::hold_ctl(&h.y)];
            if elapsed >= h.duration_s {
                done = Some(format!("held for {} s", h.duration_s));
            }
        } else if let Some(u) = &step.unload {
            let k = ai(u.axis);
            ctl[1 - k] = Self::hold_ctl(&u.other_axis);
            let s0 = rt.start.sigma[k];
            let ramp = (s0 - u.rate_pa_per_s * elapsed).max(u.to_stress_pa);
            ctl[k] = AxisCtl::Stress {
                target_pa: ramp,
                sides: u.sides,
            };
            if ramp <= u.to_stress_pa && self.settled(&mut rt.phase, o, k, u.to_stress_pa) {
                done = Some(format!("unloaded to {} Pa", u.to_stress_pa));
            }
        } else if let Some(p) = &step.path {
            let pts = &p.points;
            let last = pts[pts.len() - 1].time_s;
            let t = elapsed.min(last);
            let j = pts
                .windows(2)
                .position(|w| t <= w[1].time_s)
                .unwrap_or(pts.len() - 2);
            let (a, b) = (&pts[j], &pts[j + 1]);
            let f = if b.time_s > a.time_s {
                (t - a.time_s) / (b.time_s - a.time_s)
            } else {
                1.0
            };
            for (k, (ta, tb)) in [(a.x, b.x), (a.y, b.y)].into_iter().enumerate() {
                ctl[k] = match (ta, tb) {
                    (AxisTarget::StressPa(sa), AxisTarget::StressPa(sb)) => AxisCtl::Stress {
                        target_pa: sa + f * (sb - sa),
                        sides: Sides::Symmetric,
                    },
                    (AxisTarget::Strain(ea), AxisTarget::Strain(eb)) => AxisCtl::Strain {
                        eps: ea + f * (eb - ea),
                        eps_rate: if elapsed < last {
                            (eb - ea) / (b.time_s - a.time_s)
                        } else {
                            0.0
                        },
                        sides: Sides::Symmetric,
                    },
                    // Mixed kinds within an axis are refused by validation.
                    _ => AxisCtl::Position,
                };
            }
            if elapsed >= last {
                done = Some(format!("path completed after {last} s"));
            }
        }

        if done.is_none() {
            done = self.until_met(rt, o, elapsed, (main_axis, direction), &step.until);
        }
        StepTick {
            ctl,
            moves,
            done,
            warnings,
        }
    }

    /// A `new_specimen` step: plates home, then a tare and a fill asked of the control loop,
    /// each answered before the next. Returns the reason when it is done.
    fn new_specimen_tick(
        &mut self,
        rt: &mut StepRt,
        o: &Obs,
        n: crate::spec::NewSpecimen,
        first: bool,
        moves: &mut Vec<PlateCommand>,
    ) -> Option<String> {
        let Phase::NewSpecimen(stage) = rt.phase else {
            return None;
        };
        let tol = self.cfg.position_tolerance_m;
        let home = self.rig.home_positions_m;
        match stage {
            NewSpecimenStage::Homing => {
                let at_home = PlateId::ALL
                    .iter()
                    .all(|p| (o.pos[p.index()] - home[p.index()]).abs() <= tol);
                if first && !at_home {
                    let speed = n
                        .speed_m_per_s
                        .unwrap_or_else(|| crate::plan::new_specimen_speed(&self.rig));
                    for p in PlateId::ALL {
                        moves.push(PlateCommand {
                            plate: p,
                            command: AxisCommand::MoveTo {
                                position_m: home[p.index()],
                                velocity_m_per_s: speed,
                                acceleration_m_per_s2: self.rig.limits.plates[p.index()]
                                    .max_acceleration_m_per_s2,
                            },
                        });
                    }
                }
                let at_rest = PlateId::ALL.iter().all(|p| o.vel[p.index()] == 0.0);
                if at_home && (first || at_rest) {
                    // A tare needs an empty box: the old specimen comes out first.
                    let next = if n.tare {
                        self.rig_requests.push(RigRequest::EmptyBox);
                        NewSpecimenStage::Emptying
                    } else {
                        self.rig_requests.push(RigRequest::FillSpecimen);
                        NewSpecimenStage::Filling
                    };
                    self.rig_answer = None;
                    rt.phase = Phase::NewSpecimen(next);
                }
                None
            }
            NewSpecimenStage::Emptying | NewSpecimenStage::Taring | NewSpecimenStage::Filling => {
                match self.rig_answer.take()? {
                    Err(e) => {
                        let what = match stage {
                            NewSpecimenStage::Emptying => "emptying the box",
                            NewSpecimenStage::Taring => "taring the load cells",
                            _ => "filling the box",
                        };
                        self.fault(format!("new specimen: {what} failed: {e}"));
                        None
                    }
                    Ok(()) if stage == NewSpecimenStage::Emptying => {
                        self.rig_requests.push(RigRequest::TareLoadCells);
                        rt.phase = Phase::NewSpecimen(NewSpecimenStage::Taring);
                        None
                    }
                    Ok(()) if stage == NewSpecimenStage::Taring => {
                        self.rig_requests.push(RigRequest::FillSpecimen);
                        rt.phase = Phase::NewSpecimen(NewSpecimenStage::Filling);
                        None
                    }
                    Ok(()) => Some(format!(
                        "fresh specimen in the box (plates at the filling position{})",
                        if n.tare {
                            ", load cells tared empty"
                        } else {
                            ""
                        }
                    )),
                }
            }
        }
    }

    fn settled(&self, phase: &mut Phase, o: &Obs, k: usize, target: f64) -> bool {
        let band = (target.abs() * 0.02).max(50.0);
        if let Phase::Settle { in_band_since } = phase {
            if (o.sigma[k] - target).abs() <= band {
                let since = *in_band_since.get_or_insert(o.t);
                return o.t - since >= self.cfg.ramp_settle_s;
            }
            *in_band_since = None;
        }
        false
    }

    /// +1 when the step loads its axis (stress and strain rise, void ratio falls), −1 when it
    /// unloads, None when it has no direction (holds, paths, stress steps, moves).
    fn loading_direction(&self, step: &Step, rt: &StepRt) -> Option<(BoxAxis, f64)> {
        if let Some(c) = &step.compact {
            let k = ai(c.axis);
            return match &c.drive {
                Drive::Velocity { .. } | Drive::StrainRate { .. } => Some((c.axis, 1.0)),
                Drive::StressRamp {
                    target_stress_pa, ..
                } => Some((c.axis, (target_stress_pa - rt.start.sigma[k]).signum())),
                Drive::StressSteps { .. } => None,
            };
        }
        if let Some(u) = &step.unload {
            return Some((u.axis, -1.0));
        }
        if let Some(a) = &step.approach
            && a.positions_m.is_none()
            && let Some(p) = a.plates.first()
        {
            return Some((p.axis(), 1.0));
        }
        None
    }

    fn until_met(
        &self,
        rt: &StepRt,
        o: &Obs,
        elapsed: f64,
        (main_axis, direction): (Option<BoxAxis>, Option<(BoxAxis, f64)>),
        u: &crate::spec::StopConditions,
    ) -> Option<String> {
        let axis = u.axis.or(main_axis).unwrap_or(BoxAxis::X);
        let k = ai(axis);
        let name = axis_name(axis);
        // The step's direction on this axis: a value already beyond the target that way is met
        // (a run that starts above its `until` stress stops at once instead of compacting on).
        let dir = direction
            .filter(|(a, d)| *a == axis && *d != 0.0)
            .map(|(_, d)| d);
        let met = |start: f64, now: f64, target: f64, sign: f64| match dir {
            Some(d) => d * sign * (now - target) >= 0.0,
            None => crossed(start, now, target),
        };
        let already = |start: f64, target: f64, sign: f64| {
            dir.is_some_and(|d| d * sign * (start - target) >= 0.0)
        };
        if let Some(t) = u.time_s
            && elapsed >= t
        {
            return Some(format!("time {t} s elapsed"));
        }
        if let Some(s) = u.stress_pa
            && met(rt.start.sigma[k], o.sigma[k], s, 1.0)
        {
            let note = if already(rt.start.sigma[k], s, 1.0) {
                format!(
                    " (already {:.0} Pa when the step started)",
                    rt.start.sigma[k]
                )
            } else {
                String::new()
            };
            return Some(format!(
                "σ{name} reached {s} Pa ({:.0} Pa){note}",
                o.sigma[k]
            ));
        }
        if let Some(e) = u.strain
            && met(rt.start.eps[k], o.eps[k], e, 1.0)
        {
            return Some(format!("ε{name} reached {e} ({:.5})", o.eps[k]));
        }
        if let Some(p) = u.position_m {
            let i = p.plate.index();
            if crossed(rt.start.pos[i], o.pos[i], p.value_m) {
                return Some(format!("plate {} reached {} m", p.plate, p.value_m));
            }
        }
        if let Some(e) = u.void_ratio
            && o.void_ratio.is_finite()
            && met(rt.start.void_ratio, o.void_ratio, e, -1.0)
        {
            return Some(format!("void ratio reached {e} ({:.4})", o.void_ratio));
        }
        if let Some(d) = u.peak_drop_pct {
            let peak = rt.peak[k];
            if peak > 0.0 && o.sigma[k] < peak * (1.0 - d / 100.0) {
                return Some(format!(
                    "σ{name} dropped {d} % below its peak {peak:.0} Pa ({:.0} Pa)",
                    o.sigma[k]
                ));
            }
        }
        None
    }

    fn axis_commands(
        &mut self,
        o: &Obs,
        dt: f64,
        ctl: &[AxisCtl; 2],
        commands: &mut Vec<PlateCommand>,
    ) {
        for axis in [BoxAxis::X, BoxAxis::Y] {
            let k = ai(axis);
            let plates = RigContext::axis_plates(axis);
            let rate = match ctl[k] {
                AxisCtl::Keep => continue,
                AxisCtl::Position => None,
                AxisCtl::Rate { dl_dt, sides } => Some((dl_dt, sides)),
                AxisCtl::Stress { target_pa, sides } => {
                    let max_rate = self.rig.max_closing_speed(axis, sides) / o.l[k].max(1e-6);
                    let eps_dot = self.pid[k].update(target_pa, o.sigma[k], dt, max_rate);
                    Some((-eps_dot * o.l[k], sides))
                }
                AxisCtl::Strain {
                    eps,
                    eps_rate,
                    sides,
                } => {
                    // Path strains count from the step's start.
                    let l0 = self.step.as_ref().map_or(o.l[k], |s| s.start.l[k]);
                    let l_target = l0 * (-eps).exp();
                    let dl =
                        -eps_rate * o.l[k] + (l_target - o.l[k]) / self.cfg.strain_time_constant_s;
                    Some((dl, sides))
                }
            };
            for plate in plates {
                let i = plate.index();
                let v = match rate {
                    Some((dl_dt, Sides::Symmetric)) => Some(0.5 * dl_dt * plate.outward_sign()),
                    Some((dl_dt, Sides::OneSided { plate: p })) if p == plate => {
                        Some(dl_dt * plate.outward_sign())
                    }
                    _ => None,
                };
                let lim = self.rig.limits.plates[i];
                // A zero speed asks for no motion: it is a stop (or nothing, at rest), never a
                // command with a zero speed, which drives refuse.
                let v = v
                    .map(|v| v.clamp(-lim.max_speed_m_per_s, lim.max_speed_m_per_s))
                    .filter(|v| *v != 0.0);
                match v {
                    Some(v) => {
                        commands.push(PlateCommand {
                            plate,
                            command: AxisCommand::Velocity {
                                velocity_m_per_s: v,
                                duration_s: self.cfg.deadman_s,
                                acceleration_m_per_s2: lim.max_acceleration_m_per_s2,
                            },
                        });
                        self.active[i] = Active::Velocity;
                    }
                    None => {
                        if self.active[i] != Active::Idle {
                            commands.push(PlateCommand {
                                plate,
                                command: AxisCommand::Stop,
                            });
                            self.active[i] = Active::Idle;
                        }
                    }
                }
            }
        }
    }
}
