//! The safety supervisor: a [`Rig`] wrapper between every command and the hardware.
//!
//! On top of what every rig checks before motion (travel, box interlock, speed and acceleration,
//! in [`crate::limits`]), it watches every sample: a drive that reports a fault (named with its
//! plate and its code, hex and decimal), a load cell beyond its force range, a load cell whose
//! raw channels stop changing (a frozen amplifier reads as a plausible, constant load), and a
//! stale sample or a stalled control loop (time between samples too long) all stop the rig and
//! *trip* the supervisor: motion is refused until an explicit reset.
//!
//! Readbacks that make an impossible box (an opposite distance outside the box limits beyond
//! [`crate::limits::READBACK_TOLERANCE_M`]: uncommissioned drives that read 0, a wrong scaling)
//! make the rig *not ready*: the plates are stopped and motion is refused for as long as that
//! holds. It is a condition of the readbacks, not a latched trip: the first plausible sample
//! makes the rig ready again without a reset, because nothing happened that an operator must
//! acknowledge: motion planned on such readbacks was never allowed, and a run that was going
//! has been faulted with the reason. A trip outranks it and stays until a reset.
//!
//! An emergency stop bypasses everything. Every intervention is an event with a reason.

use serde::{Deserialize, Serialize};

use crate::calibration::TareRecord;
use crate::description::ValidRig;
use crate::error::{Error, ErrorKind};
use crate::limits::Limits;
use crate::traits::Rig;
use crate::types::{
    AxisCommand, AxisState, FaultCode, LoadCellId, PlateCommand, Sample, SpecimenMass,
};

/// Its thresholds are part of a rig description (`[control.supervisor]`).
pub use crate::description::SupervisorConfig;

/// Why the supervisor stepped in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InterventionKind {
    /// A load cell exceeded its range.
    ForceLimit,
    /// A load cell's raw channels stopped changing.
    FrozenLoadCell,
    /// Samples stopped arriving in time.
    LoopStalled,
    /// Samples stopped arriving in time while every plate was at rest: nothing moved unwatched,
    /// so the rig is not stopped; the stall is reported.
    LoopStalledAtRest,
    /// A command was refused (limits, trip, e-stop).
    CommandRefused,
    /// Emergency stop.
    EmergencyStop,
    /// Reset after a trip or e-stop.
    Reset,
    /// Sampling failed.
    SampleFailed,
    /// A drive reports a fault.
    DriveFault,
    /// The readbacks make an impossible box: the rig is not ready.
    ImplausibleReadback,
    /// The readbacks make a plausible box again: the rig is ready.
    ReadbackPlausible,
    /// Every load cell reads within its range again after a reset left one over it: armed.
    OverloadRelieved,
}

impl InterventionKind {
    /// True for the interventions that stop the rig on their own (a trip, or not ready): a
    /// running protocol must fault with the reason, and operators get an alarm.
    pub fn stops_the_rig(self) -> bool {
        matches!(
            self,
            InterventionKind::ForceLimit
                | InterventionKind::FrozenLoadCell
                | InterventionKind::LoopStalled
                | InterventionKind::SampleFailed
                | InterventionKind::DriveFault
                | InterventionKind::ImplausibleReadback
        )
    }
}

/// One intervention.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Intervention {
    /// When, on the rig clock (s).
    pub time_s: f64,
    /// What kind.
    pub kind: InterventionKind,
    /// Why, for people.
    pub reason: String,
}

/// The supervisor's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum SupervisorState {
    /// Watching; motion allowed.
    Armed,
    /// Stopped the rig; motion refused until reset.
    Tripped {
        /// Why.
        reason: String,
    },
    /// Emergency-stopped; motion refused until reset.
    EmergencyStopped,
    /// The readbacks make an impossible box; motion refused until they are plausible again
    /// (no reset needed).
    NotReady {
        /// Why: the plate pair, the measured distance and the limits.
        reason: String,
    },
    /// Reset while a load cell still reads beyond its range (the plates hold the load that
    /// tripped the rig): stops and moves that open the box are allowed, so the operator can
    /// take the load off; armed again once every cell reads within range.
    Overloaded {
        /// Which cell, how far over.
        reason: String,
    },
}

/// A rig under supervision.
#[derive(Debug)]
pub struct SupervisedRig<R> {
    inner: R,
    limits: Limits,
    config: SupervisorConfig,
    state: SupervisorState,
    last_time_s: Option<f64>,
    /// Whether every plate read at rest in the last sample.
    last_at_rest: bool,
    /// The force limit the last sample broke, if it did.
    force_over: Option<String>,
    /// The plates' readback in the last sample (m).
    last_positions_m: Option<[f64; 4]>,
    last_raw: [Option<[f64; 5]>; 3],
    unchanged: [u32; 3],
    events: Vec<Intervention>,
}

/// A plate reading slower than this is at rest (m/s).
const AT_REST_M_PER_S: f64 = 1e-6;

impl<R: Rig> SupervisedRig<R> {
    /// Supervise a rig.
    pub fn new(inner: R, config: SupervisorConfig) -> Self {
        let limits = Limits::from_rig(inner.description());
        SupervisedRig {
            inner,
            limits,
            config,
            state: SupervisorState::Armed,
            last_time_s: None,
            last_at_rest: false,
            force_over: None,
            last_positions_m: None,
            last_raw: [None; 3],
            unchanged: [0; 3],
            events: Vec::new(),
        }
    }

    /// Give up supervision and return the rig (benchmarks compare the two).
    pub fn into_inner_for_bench(self) -> R {
        self.inner
    }

    /// The supervised rig.
    pub fn inner(&self) -> &R {
        &self.inner
    }

    /// The supervised rig, mutably (backend-specific access; commands should go through
    /// [`Rig::apply`] on the supervisor).
    pub fn inner_mut(&mut self) -> &mut R {
        &mut self.inner
    }

    /// Current state.
    pub fn state(&self) -> &SupervisorState {
        &self.state
    }

    /// Interventions since the last call.
    pub fn take_events(&mut self) -> Vec<Intervention> {
        std::mem::take(&mut self.events)
    }

    fn note(&mut self, time_s: f64, kind: InterventionKind, reason: String) {
        self.events.push(Intervention {
            time_s,
            kind,
            reason,
        });
    }

    /// Stop every plate, with an event saying why and whether the stops went out.
    async fn stop_all(&mut self, time_s: f64, kind: InterventionKind, reason: String) {
        let stops: Vec<PlateCommand> = crate::types::PlateId::ALL
            .iter()
            .map(|&plate| PlateCommand {
                plate,
                command: AxisCommand::Stop,
            })
            .collect();
        let stop_result = self.inner.apply(&stops).await;
        let reason = match stop_result {
            Ok(()) => format!("{reason}; all plates stopped"),
            Err(e) => format!("{reason}; stopping failed: {e}"),
        };
        self.note(time_s, kind, reason);
    }

    async fn trip(&mut self, time_s: f64, kind: InterventionKind, reason: String) {
        if matches!(
            self.state,
            SupervisorState::Armed | SupervisorState::NotReady { .. }
        ) {
            self.state = SupervisorState::Tripped {
                reason: reason.clone(),
            };
        }
        self.stop_all(time_s, kind, reason).await;
    }

    /// Follow the readbacks' plausibility: armed → not ready (plates stopped) when the box they
    /// make is impossible, not ready → armed when it is plausible again. A tripped or
    /// emergency-stopped rig stays so; its reset arms it, and the next sample judges again.
    async fn follow_readbacks(&mut self, s: &Sample) {
        let problem = self.limits.check_readback_box(&s.positions_m()).err();
        match (&self.state, problem) {
            (SupervisorState::Armed, Some(e)) => {
                let reason = e.message().to_string();
                self.state = SupervisorState::NotReady {
                    reason: reason.clone(),
                };
                self.stop_all(
                    s.time_s,
                    InterventionKind::ImplausibleReadback,
                    format!("rig not ready: {reason}"),
                )
                .await;
            }
            // Still impossible: the reason follows the readbacks, one event was enough.
            (SupervisorState::NotReady { .. }, Some(e)) => {
                self.state = SupervisorState::NotReady {
                    reason: e.message().to_string(),
                };
            }
            (SupervisorState::NotReady { .. }, None) => {
                self.state = SupervisorState::Armed;
                let d = &s.derived;
                self.note(
                    s.time_s,
                    InterventionKind::ReadbackPlausible,
                    format!(
                        "box readback plausible again (Lx = {:.3} mm, Ly = {:.3} mm): the rig is ready",
                        d.lx_m * 1e3,
                        d.ly_m * 1e3
                    ),
                );
            }
            _ => {}
        }
    }

    fn overloaded(force_problem: &str) -> SupervisorState {
        SupervisorState::Overloaded {
            reason: format!(
                "{force_problem}: only stops and moves that open the box (plates outward) are allowed until every load cell reads within its range"
            ),
        }
    }

    /// Whether every command stops a plate or moves it outward (opening the box).
    fn all_open_the_box(&self, commands: &[PlateCommand]) -> bool {
        let Some(at) = self.last_positions_m else {
            return false;
        };
        commands.iter().all(|c| {
            let out = c.plate.outward_sign();
            match c.command {
                AxisCommand::Stop => true,
                AxisCommand::Velocity {
                    velocity_m_per_s, ..
                } => velocity_m_per_s * out > 0.0,
                AxisCommand::MoveTo { position_m, .. } => {
                    (position_m - at[c.plate.index()]) * out > 0.0
                }
            }
        })
    }

    fn check(&mut self, s: &Sample) -> Option<(InterventionKind, String)> {
        self.force_over = self
            .limits
            .check_forces(s)
            .err()
            .map(|e| e.message().to_string());
        self.last_positions_m = Some(s.positions_m());
        let at_rest = s
            .axes
            .iter()
            .all(|a| a.velocity_m_per_s.abs() < AT_REST_M_PER_S);
        let was_at_rest = std::mem::replace(&mut self.last_at_rest, at_rest);
        if let Some(prev) = self.last_time_s {
            let gap = s.time_s - prev;
            if self.config.max_sample_gap_s > 0.0 && gap > self.config.max_sample_gap_s {
                let limit = self.config.max_sample_gap_s;
                if was_at_rest && at_rest {
                    // Nothing moved while nobody watched: say so, but a stopped rig would
                    // only make the next run wait for a reset.
                    self.note(
                        s.time_s,
                        InterventionKind::LoopStalledAtRest,
                        format!(
                            "control loop stalled: {gap:.3} s between samples (limit {limit:.3} s) with every plate at rest; the rig was not stopped. The machine is too busy for the control loop"
                        ),
                    );
                } else {
                    return Some((
                        InterventionKind::LoopStalled,
                        format!(
                            "control loop stalled: {gap:.3} s between samples (limit {limit:.3} s) while plates moved: for that long nothing watched the loads or corrected the plates, so the rig was stopped. The machine is too busy for the control loop: run the release build, stop other heavy work, or give the daemon real-time priority"
                        ),
                    ));
                }
            }
        }
        let faults: Vec<String> = s
            .axes
            .iter()
            .filter_map(|a| match a.state {
                AxisState::Fault { code } => Some(format!(
                    "plate {}: drive fault {}",
                    a.plate,
                    FaultCode(code)
                )),
                _ => None,
            })
            .collect();
        if !faults.is_empty() {
            return Some((InterventionKind::DriveFault, faults.join("; ")));
        }
        // Over range after a reset is what the Overloaded state is for: the load comes off
        // as the operator opens the box.
        if let Some(m) = &self.force_over
            && !matches!(self.state, SupervisorState::Overloaded { .. })
        {
            return Some((InterventionKind::ForceLimit, m.clone()));
        }
        if self.config.frozen_cell_samples > 0 {
            for cell in LoadCellId::ALL {
                let i = cell.index();
                let raw = s.load_cell(cell).raw;
                if self.last_raw[i] == Some(raw) {
                    self.unchanged[i] += 1;
                } else {
                    self.unchanged[i] = 0;
                }
                self.last_raw[i] = Some(raw);
                if self.unchanged[i] >= self.config.frozen_cell_samples {
                    return Some((
                        InterventionKind::FrozenLoadCell,
                        format!(
                            "load cell {cell} frozen: raw channels unchanged for {} samples",
                            self.unchanged[i]
                        ),
                    ));
                }
            }
        }
        None
    }
}

impl<R: Rig> Rig for SupervisedRig<R> {
    fn description(&self) -> &ValidRig {
        self.inner.description()
    }

    async fn sample(&mut self) -> Result<Sample, Error> {
        let s = match self.inner.sample().await {
            Ok(s) => s,
            Err(e) => {
                let t = self.last_time_s.unwrap_or(0.0);
                self.trip(
                    t,
                    InterventionKind::SampleFailed,
                    format!("sampling failed: {e}"),
                )
                .await;
                return Err(e);
            }
        };
        let problem = self.check(&s);
        self.last_time_s = Some(s.time_s);
        match (problem, &self.state) {
            (
                Some((kind, reason)),
                SupervisorState::Armed
                | SupervisorState::NotReady { .. }
                | SupervisorState::Overloaded { .. },
            ) => self.trip(s.time_s, kind, reason).await,
            (None, SupervisorState::Overloaded { .. }) => match self.force_over.clone() {
                Some(m) => self.state = Self::overloaded(&m),
                None => {
                    self.state = SupervisorState::Armed;
                    self.note(
                        s.time_s,
                        InterventionKind::OverloadRelieved,
                        "every load cell reads within its range again: the rig is armed".into(),
                    );
                }
            },
            _ => self.follow_readbacks(&s).await,
        }
        Ok(s)
    }

    async fn apply(&mut self, commands: &[PlateCommand]) -> Result<(), Error> {
        let all_stops = commands
            .iter()
            .all(|c| matches!(c.command, AxisCommand::Stop));
        let refusal = match &self.state {
            SupervisorState::Armed => None,
            _ if all_stops => None,
            SupervisorState::Overloaded { .. } if self.all_open_the_box(commands) => None,
            SupervisorState::Overloaded { reason } => Some(Error::new(
                ErrorKind::LimitViolated,
                format!("{reason}; this command would not open the box"),
            )),
            SupervisorState::Tripped { reason } => Some(Error::new(
                ErrorKind::LimitViolated,
                format!(
                    "the safety supervisor has stopped the rig ({reason}): reset it before commanding motion"
                ),
            )),
            SupervisorState::EmergencyStopped => Some(Error::new(
                ErrorKind::EmergencyStopped,
                "the rig is emergency-stopped: reset it before commanding motion",
            )),
            SupervisorState::NotReady { reason } => Some(Error::new(
                ErrorKind::LimitViolated,
                format!(
                    "the rig is not ready ({reason}): no motion until the readbacks are plausible"
                ),
            )),
        };
        if let Some(e) = refusal {
            let t = self.last_time_s.unwrap_or(0.0);
            self.note(t, InterventionKind::CommandRefused, e.message().to_string());
            return Err(e);
        }
        match self.inner.apply(commands).await {
            Ok(()) => Ok(()),
            Err(e) => {
                let t = self.last_time_s.unwrap_or(0.0);
                self.note(t, InterventionKind::CommandRefused, e.message().to_string());
                Err(e)
            }
        }
    }

    async fn emergency_stop(&mut self) -> Result<(), Error> {
        self.state = SupervisorState::EmergencyStopped;
        let r = self.inner.emergency_stop().await;
        let t = self.last_time_s.unwrap_or(0.0);
        self.note(
            t,
            InterventionKind::EmergencyStop,
            match &r {
                Ok(()) => "emergency stop: all plates stopped".to_string(),
                Err(e) => format!("emergency stop: stopping failed: {e}"),
            },
        );
        r
    }

    async fn reset(&mut self) -> Result<(), Error> {
        self.inner.reset().await?;
        let t = self.last_time_s.unwrap_or(0.0);
        let from = match &self.state {
            SupervisorState::Armed => "armed".to_string(),
            SupervisorState::Tripped { reason } => format!("tripped ({reason})"),
            SupervisorState::EmergencyStopped => "emergency stop".to_string(),
            SupervisorState::NotReady { reason } => format!("not ready ({reason})"),
            SupervisorState::Overloaded { reason } => format!("overloaded ({reason})"),
        };
        // A cell still over its range holds the load that tripped the rig: only taking it
        // off is allowed until it reads within range (else the next sample trips again and
        // the plates could never be backed off).
        self.state = match &self.force_over {
            Some(m) => Self::overloaded(m),
            None => SupervisorState::Armed,
        };
        self.unchanged = [0; 3];
        self.last_time_s = None;
        let to = match &self.state {
            SupervisorState::Overloaded { reason } => format!("; {reason}"),
            _ => String::new(),
        };
        self.note(t, InterventionKind::Reset, format!("reset from {from}{to}"));
        Ok(())
    }

    async fn tare(&mut self, cells: &[LoadCellId]) -> Result<Vec<(LoadCellId, TareRecord)>, Error> {
        self.inner.tare(cells).await
    }

    fn set_specimen(&mut self, specimen: Option<SpecimenMass>) {
        self.inner.set_specimen(specimen);
    }

    fn calibration_ids(&self) -> [String; 3] {
        self.inner.calibration_ids()
    }
}
