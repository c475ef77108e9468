//! The safety supervisor: a [`Rig`] wrapper between every command and the hardware.
//!
//! On top of what every rig checks before motion (travel, box interlock, speed and acceleration,
//! in [`crate::limits`]), it watches every sample: a load cell beyond its force range, a load
//! cell whose raw channels stop changing (a frozen amplifier reads as a plausible, constant
//! load), and a stale sample or a stalled control loop (time between samples too long) all stop
//! the rig and *trip* the supervisor: motion is refused until an explicit reset. An emergency
//! stop bypasses everything. Every intervention is an event with a reason.

use serde::{Deserialize, Serialize};

use crate::calibration::TareRecord;
use crate::description::ValidRig;
use crate::error::{Error, ErrorKind};
use crate::limits::Limits;
use crate::traits::Rig;
use crate::types::{AxisCommand, LoadCellId, PlateCommand, Sample, SpecimenMass};

/// Thresholds of the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Longest gap between two samples before the loop counts as stalled (s; typically 5–20
    /// control periods). 0 disables the check.
    pub max_sample_gap_s: f64,
    /// How many consecutive samples with bit-identical raw channels make a load cell "frozen"
    /// (a real amplifier always shows noise). 0 disables the check (for noise-free simulators).
    pub frozen_cell_samples: u32,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            max_sample_gap_s: 0.25,
            frozen_cell_samples: 50,
        }
    }
}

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
    /// A command was refused (limits, trip, e-stop).
    CommandRefused,
    /// Emergency stop.
    EmergencyStop,
    /// Reset after a trip or e-stop.
    Reset,
    /// Sampling failed.
    SampleFailed,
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
}

/// A rig under supervision.
#[derive(Debug)]
pub struct SupervisedRig<R> {
    inner: R,
    limits: Limits,
    config: SupervisorConfig,
    state: SupervisorState,
    last_time_s: Option<f64>,
    last_raw: [Option<[f64; 5]>; 3],
    unchanged: [u32; 3],
    events: Vec<Intervention>,
}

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

    async fn trip(&mut self, time_s: f64, kind: InterventionKind, reason: String) {
        if matches!(self.state, SupervisorState::Armed) {
            self.state = SupervisorState::Tripped {
                reason: reason.clone(),
            };
        }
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

    fn check(&mut self, s: &Sample) -> Option<(InterventionKind, String)> {
        if let Some(prev) = self.last_time_s {
            let gap = s.time_s - prev;
            if self.config.max_sample_gap_s > 0.0 && gap > self.config.max_sample_gap_s {
                return Some((
                    InterventionKind::LoopStalled,
                    format!(
                        "control loop stalled: {:.3} s between samples (limit {:.3} s)",
                        gap, self.config.max_sample_gap_s
                    ),
                ));
            }
        }
        if let Err(e) = self.limits.check_forces(s) {
            return Some((InterventionKind::ForceLimit, e.message().to_string()));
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
        if let (Some((kind, reason)), SupervisorState::Armed) = (problem, &self.state) {
            self.trip(s.time_s, kind, reason).await;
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
        };
        self.state = SupervisorState::Armed;
        self.unchanged = [0; 3];
        self.last_time_s = None;
        self.note(t, InterventionKind::Reset, format!("reset from {from}"));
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
