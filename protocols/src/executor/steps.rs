//! One tick of the current step: the step's [`Action`] decides what each axis does, which
//! one-shot moves are sent, and whether the step is done; then its stop conditions are asked.
//! Position steps (approach, move, hold, path) are here; the stress-controlled ones in
//! [`super::stress_steps`], a new specimen in [`super::new_specimen`].

use biax_rig::{AxisCommand, BoxAxis, PlateCommand, PlateId};

use super::axis_control::AxisControl;
use super::new_specimen::NewSpecimenStage;
use super::observation::{Observation, axis_index};
use super::{ExecEvent, Executor};
use crate::plan::{Action, axis_name};
use crate::spec::{Approach, AxisTarget, Drive, Hold, MoveTo, Path, Sides};

/// The step being executed.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct StepProgress {
    /// Its index in the plan.
    pub index: usize,
    /// When it started (s, rig clock).
    pub started_s: f64,
    /// How long it was paused (s): its clock stands still meanwhile.
    pub paused_s: f64,
    /// The sample it started on.
    pub start: Observation,
    /// Largest σx, σy since it started (Pa).
    pub peak_stress_pa: [f64; 2],
    /// Where a step of several phases is.
    pub phase: StepPhase,
    /// Whether it has had its first tick.
    pub entered: bool,
}

/// Where a step of several phases is.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum StepPhase {
    /// A step of one phase.
    Single,
    /// Stress steps: the current level, when it started, since when the stress is within its
    /// band, when it settled.
    Level {
        level: usize,
        level_since_s: f64,
        in_band_since_s: Option<f64>,
        settled_at_s: Option<f64>,
    },
    /// The end of a stress ramp or unload: since when the stress is within the band.
    Settle { in_band_since_s: Option<f64> },
    /// A new specimen: which part of it is under way.
    NewSpecimen(NewSpecimenStage),
}

impl StepPhase {
    /// The first phase of a step that does this.
    pub(super) fn first(action: &Action, now_s: f64) -> Self {
        match action {
            Action::Compact(c) => match c.drive {
                Drive::StressSteps { .. } => StepPhase::Level {
                    level: 0,
                    level_since_s: now_s,
                    in_band_since_s: None,
                    settled_at_s: None,
                },
                Drive::StressRamp { .. } => StepPhase::Settle {
                    in_band_since_s: None,
                },
                Drive::Velocity { .. } | Drive::StrainRate { .. } => StepPhase::Single,
            },
            Action::Unload(_) => StepPhase::Settle {
                in_band_since_s: None,
            },
            Action::NewSpecimen(_) => StepPhase::NewSpecimen(NewSpecimenStage::Homing),
            _ => StepPhase::Single,
        }
    }
}

/// The tick as a step sees it.
pub(super) struct StepNow<'a> {
    /// This tick's sample.
    pub obs: &'a Observation,
    /// Whether it is the step's first tick (one-shot moves are sent then).
    pub first: bool,
    /// Time since the step started, pauses not counted (s).
    pub elapsed_s: f64,
}

/// What a step wants this tick.
pub(super) struct StepOutput {
    /// What each axis does.
    pub control: [AxisControl; 2],
    /// Moves to positions, sent once.
    pub moves: Vec<PlateCommand>,
    /// Why the step ended, if it did.
    pub done: Option<String>,
    /// Worth knowing, not a fault.
    pub warnings: Vec<ExecEvent>,
}

impl StepOutput {
    /// Axes under this control, nothing else asked.
    pub(super) fn control(control: [AxisControl; 2]) -> Self {
        StepOutput {
            control,
            moves: Vec::new(),
            done: None,
            warnings: Vec::new(),
        }
    }
}

impl Executor {
    /// The step's wishes for this tick: per-axis control, one-shot moves, and whether it ended.
    pub(super) fn step_tick(&mut self, progress: &mut StepProgress, o: &Observation) -> StepOutput {
        let now = StepNow {
            obs: o,
            first: !progress.entered,
            elapsed_s: o.time_s - progress.started_s - progress.paused_s,
        };
        progress.entered = true;
        let step = &self.plan.steps[progress.index];
        let mut out = match &step.action {
            // It asks the control loop for work besides motion, and has no stop conditions.
            Action::NewSpecimen(n) => {
                let n = *n;
                return self.new_specimen_step(progress, &now, n);
            }
            Action::Approach(a) => self.approach_step(a, &now),
            Action::Move(m) => self.move_step(m, &now),
            Action::Compact(c) => self.compact_step(c, progress, &now),
            Action::Hold(h) => hold_step(h, &now),
            Action::Unload(u) => self.unload_step(u, progress, &now),
            Action::Path(p) => path_step(p, &now),
        };
        for k in 0..2 {
            progress.peak_stress_pa[k] = progress.peak_stress_pa[k].max(o.stress_pa[k]);
        }
        if out.done.is_none() {
            out.done = self.until_met(progress, o, now.elapsed_s, &step.action, &step.until);
        }
        out
    }

    /// A move of a plate to a position at a speed, at its largest acceleration.
    pub(super) fn move_command(
        &self,
        plate: PlateId,
        position_m: f64,
        speed_m_per_s: f64,
    ) -> PlateCommand {
        PlateCommand {
            plate,
            command: AxisCommand::MoveTo {
                position_m,
                velocity_m_per_s: speed_m_per_s,
                acceleration_m_per_s2: self.rig.limits.plates[plate.index()]
                    .max_acceleration_m_per_s2,
            },
        }
    }

    /// Plates with a target move to it; the others close in at the speed, per axis, until
    /// contact is felt.
    fn approach_step(&self, a: &Approach, now: &StepNow) -> StepOutput {
        let o = now.obs;
        let mut out = StepOutput::control([AxisControl::Position, AxisControl::Position]);
        let mut axes_moving = [false; 2];
        for &p in &a.plates {
            if let Some(target) = a.positions_m.as_ref().and_then(|m| m.get(&p)) {
                if now.first {
                    out.moves
                        .push(self.move_command(p, *target, a.speed_m_per_s));
                }
            } else {
                axes_moving[axis_index(p.axis())] = true;
            }
        }
        // Plates without a target close in at the speed, per axis.
        for axis in [BoxAxis::X, BoxAxis::Y] {
            let k = axis_index(axis);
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
                out.control[k] = AxisControl::Rate {
                    dl_dt_m_per_s: -a.speed_m_per_s * n,
                    sides,
                };
            } else if a.plates.iter().any(|p| p.axis() == axis) {
                out.control[k] = AxisControl::Keep;
            }
        }
        if let Some(f) = a.contact_force_n {
            for axis in [BoxAxis::X, BoxAxis::Y] {
                let k = axis_index(axis);
                if a.plates.iter().any(|p| p.axis() == axis) && o.force_n[k] >= f {
                    out.done = Some(format!(
                        "contact felt on {}: {:.2} N ≥ {f} N",
                        axis_name(axis),
                        o.force_n[k]
                    ));
                }
            }
        }
        if let Some(targets) = &a.positions_m
            && !now.first
            && targets.iter().all(|(p, x)| self.at_rest_at(o, *p, *x))
        {
            out.done = Some("plates at their positions".into());
        }
        out
    }

    /// Whether a plate is within the tolerance of a position.
    fn near(&self, o: &Observation, plate: PlateId, position_m: f64) -> bool {
        (o.position_m[plate.index()] - position_m).abs() <= self.cfg.position_tolerance_m
    }

    /// Whether a plate is at a position and at rest.
    fn at_rest_at(&self, o: &Observation, plate: PlateId, position_m: f64) -> bool {
        self.near(o, plate, position_m) && o.velocity_m_per_s[plate.index()] == 0.0
    }

    /// Plates to their positions; done once all are there and at rest (at once if they
    /// already are).
    fn move_step(&self, m: &MoveTo, now: &StepNow) -> StepOutput {
        let o = now.obs;
        let mut out = StepOutput::control([AxisControl::Keep, AxisControl::Keep]);
        if now.first {
            for (p, x) in &m.positions_m {
                out.moves.push(self.move_command(*p, *x, m.speed_m_per_s));
            }
        }
        let at = m
            .positions_m
            .iter()
            .all(|(p, x)| self.at_rest_at(o, *p, *x));
        if at && !now.first {
            out.done = Some("plates at their positions".into());
        } else if at && now.first && m.positions_m.iter().all(|(p, x)| self.near(o, *p, *x)) {
            out.moves.clear();
            out.done = Some("plates already at their positions".into());
        }
        out
    }
}

/// Each axis held by position or stress for the duration.
fn hold_step(h: &Hold, now: &StepNow) -> StepOutput {
    let mut out = StepOutput::control([AxisControl::hold(&h.x), AxisControl::hold(&h.y)]);
    if now.elapsed_s >= h.duration_s {
        out.done = Some(format!("held for {} s", h.duration_s));
    }
    out
}

/// Each axis follows its targets, linear between the path's points, until the last one.
fn path_step(p: &Path, now: &StepNow) -> StepOutput {
    let elapsed = now.elapsed_s;
    let mut out = StepOutput::control([AxisControl::Position, AxisControl::Position]);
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
        out.control[k] = match (ta, tb) {
            (AxisTarget::StressPa(sa), AxisTarget::StressPa(sb)) => AxisControl::Stress {
                target_pa: sa + f * (sb - sa),
                sides: Sides::Symmetric,
            },
            (AxisTarget::Strain(ea), AxisTarget::Strain(eb)) => AxisControl::Strain {
                strain: ea + f * (eb - ea),
                strain_rate_per_s: if elapsed < last {
                    (eb - ea) / (b.time_s - a.time_s)
                } else {
                    0.0
                },
                sides: Sides::Symmetric,
            },
            // Mixed kinds within an axis are refused by validation.
            _ => AxisControl::Position,
        };
    }
    if elapsed >= last {
        out.done = Some(format!("path completed after {last} s"));
    }
    out
}
