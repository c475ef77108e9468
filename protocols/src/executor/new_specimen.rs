//! A `new_specimen` step: the plates home, then the box emptied, the load cells tared and the
//! box filled, each asked of the control loop ([`super::RigRequest`]) and answered before the
//! next.

use biax_rig::PlateId;

use super::axis_control::AxisControl;
use super::steps::{StepNow, StepOutput, StepPhase, StepProgress};
use super::{Executor, RigRequest};
use crate::spec::NewSpecimen;

/// Which part of a new specimen is under way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum NewSpecimenStage {
    /// The plates on their way to the filling position.
    Homing,
    /// Waiting for the box to be emptied.
    Emptying,
    /// Waiting for the tare's answer.
    Taring,
    /// Waiting for the box to be filled.
    Filling,
}

impl Executor {
    /// This tick of a new specimen; the plates are left alone but for the moves home.
    pub(super) fn new_specimen_step(
        &mut self,
        progress: &mut StepProgress,
        now: &StepNow,
        n: NewSpecimen,
    ) -> StepOutput {
        let mut out = StepOutput::control([AxisControl::Keep, AxisControl::Keep]);
        let done = self.new_specimen_stage(progress, now, n, &mut out);
        if done.is_some() {
            // Strains count from the freshly filled box, not from where the run began.
            self.run_start_length_m = Some(now.obs.length_m);
        }
        out.done = done;
        out
    }

    /// The stage's work this tick; the reason when the fresh specimen is in.
    fn new_specimen_stage(
        &mut self,
        progress: &mut StepProgress,
        now: &StepNow,
        n: NewSpecimen,
        out: &mut StepOutput,
    ) -> Option<String> {
        let StepPhase::NewSpecimen(stage) = progress.phase else {
            return None;
        };
        let o = now.obs;
        let tol = self.cfg.position_tolerance_m;
        let home = self.rig.home_positions_m;
        match stage {
            NewSpecimenStage::Homing => {
                let at_home = PlateId::ALL
                    .iter()
                    .all(|p| (o.position_m[p.index()] - home[p.index()]).abs() <= tol);
                if now.first && !at_home {
                    let speed = n
                        .speed_m_per_s
                        .unwrap_or_else(|| crate::plan::new_specimen_speed(&self.rig));
                    for p in PlateId::ALL {
                        out.moves.push(self.move_command(p, home[p.index()], speed));
                    }
                }
                let at_rest = PlateId::ALL
                    .iter()
                    .all(|p| o.velocity_m_per_s[p.index()] == 0.0);
                if at_home && (now.first || at_rest) {
                    // A tare needs an empty box: the old specimen comes out first.
                    let next = if n.tare {
                        self.rig_requests.push(RigRequest::EmptyBox);
                        NewSpecimenStage::Emptying
                    } else {
                        self.rig_requests.push(RigRequest::FillSpecimen);
                        NewSpecimenStage::Filling
                    };
                    self.rig_answer = None;
                    progress.phase = StepPhase::NewSpecimen(next);
                }
                None
            }
            NewSpecimenStage::Emptying | NewSpecimenStage::Taring | NewSpecimenStage::Filling => {
                self.rig_answered(progress, stage, n)
            }
        }
    }

    /// The control loop's answer to the stage's request, if it came: the next request, a
    /// fault, or (after the fill) the reason the step is done.
    fn rig_answered(
        &mut self,
        progress: &mut StepProgress,
        stage: NewSpecimenStage,
        n: NewSpecimen,
    ) -> Option<String> {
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
                progress.phase = StepPhase::NewSpecimen(NewSpecimenStage::Taring);
                None
            }
            Ok(()) if stage == NewSpecimenStage::Taring => {
                self.rig_requests.push(RigRequest::FillSpecimen);
                progress.phase = StepPhase::NewSpecimen(NewSpecimenStage::Filling);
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
