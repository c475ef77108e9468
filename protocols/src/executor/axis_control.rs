//! From what a step wants of each axis (a rate, a stress, a strain, to stay) to bounded
//! velocity commands for its plates, through the stress controllers.

use biax_rig::{AxisCommand, BoxAxis, PlateCommand};

use super::Executor;
use super::observation::{Observation, axis_index};
use crate::plan::RigContext;
use crate::spec::{AxisHold, Sides};

/// Per axis, what the step wants this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum AxisControl {
    /// Plates stay (stopped once).
    Position,
    /// Leave the plates alone (a move is under way).
    Keep,
    /// Change the box length at dL/dt (m/s).
    Rate { dl_dt_m_per_s: f64, sides: Sides },
    /// Closed-loop stress.
    Stress { target_pa: f64, sides: Sides },
    /// Closed-loop stress that never closes the box (an unload): below the target the plates
    /// stay and wait for it.
    Unload { target_pa: f64, sides: Sides },
    /// Follow a strain since the step's start (and its rate, 1/s).
    Strain {
        strain: f64,
        strain_rate_per_s: f64,
        sides: Sides,
    },
}

impl AxisControl {
    /// An axis a step holds by position or by stress (both plates).
    pub(super) fn hold(h: &AxisHold) -> Self {
        match h {
            AxisHold::Position => AxisControl::Position,
            AxisHold::Stress { stress_pa } => AxisControl::Stress {
                target_pa: *stress_pa,
                sides: Sides::Symmetric,
            },
        }
    }
}

/// What a plate was last told to do, so it is stopped once when nothing drives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum PlateActivity {
    /// At rest, or stopped.
    Idle,
    /// Under a velocity command.
    Velocity,
    /// Under a move to a position.
    Move,
}

impl Executor {
    /// The velocity commands (or stops) that carry out each axis's control this tick.
    pub(super) fn axis_commands(
        &mut self,
        o: &Observation,
        dt: f64,
        control: &[AxisControl; 2],
        commands: &mut Vec<PlateCommand>,
    ) {
        for axis in [BoxAxis::X, BoxAxis::Y] {
            let k = axis_index(axis);
            let plates = RigContext::axis_plates(axis);
            let rate = match control[k] {
                AxisControl::Keep => continue,
                AxisControl::Position => None,
                AxisControl::Rate {
                    dl_dt_m_per_s,
                    sides,
                } => Some((dl_dt_m_per_s, sides)),
                AxisControl::Stress { target_pa, sides }
                | AxisControl::Unload { target_pa, sides } => {
                    let may_close = matches!(control[k], AxisControl::Stress { .. });
                    let max_rate =
                        self.rig.max_closing_speed(axis, sides) / o.length_m[k].max(1e-6);
                    let strain_rate = self.stress_pid[k].update_within(
                        target_pa,
                        o.stress_pa[k],
                        dt,
                        max_rate,
                        may_close,
                    );
                    Some((-strain_rate * o.length_m[k], sides))
                }
                AxisControl::Strain {
                    strain,
                    strain_rate_per_s,
                    sides,
                } => {
                    // Path strains count from the step's start.
                    let l0 = self
                        .current
                        .as_ref()
                        .map_or(o.length_m[k], |s| s.start.length_m[k]);
                    let l_target = l0 * (-strain).exp();
                    let dl = -strain_rate_per_s * o.length_m[k]
                        + (l_target - o.length_m[k]) / self.cfg.strain_time_constant_s;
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
                        self.plate_activity[i] = PlateActivity::Velocity;
                    }
                    None => {
                        if self.plate_activity[i] != PlateActivity::Idle {
                            commands.push(PlateCommand {
                                plate,
                                command: AxisCommand::Stop,
                            });
                            self.plate_activity[i] = PlateActivity::Idle;
                        }
                    }
                }
            }
        }
    }
}
