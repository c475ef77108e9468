//! The rig's limits, and the checker that proves a set of commands safe over their whole
//! motion before anything moves.
//!
//! The rules: each plate inside its own travel; opposite plates between the minimum and maximum
//! distance; the box closed (the plates along one axis never further apart than the faces of
//! the other axis's plates are long); speeds and accelerations within each plate's limits. They
//! are checked on the exact trajectories of [`crate::motion`] from the plates' current state,
//! so multi-plate moves and a plate reversing mid-move (its stopping distance) are covered, not
//! just the end points. Force limits are checked on samples ([`Limits::check_forces`]).

use crate::description::ValidRig;
use crate::error::{Error, ErrorKind};
use crate::geometry::BoxGeometry;
use crate::motion::{self, Trajectory};
use crate::types::{AxisCommand, BoxAxis, LoadCellId, PlateCommand, PlateId, Sample};

/// Tolerance on geometric rules (m): 1 µm, far below any drive's resolution, so rounding in the
/// profile arithmetic never turns a legal move into a violation.
pub const GEOMETRY_TOLERANCE_M: f64 = 1e-6;

/// How far a *readback* box may lie outside the opposite-distance limits before it counts as
/// impossible (m): 1 mm. The checker keeps commanded motion within 1 µm of the limits, so a
/// measured box beyond them is readback noise, a servo's following error or its overshoot at a
/// stop (tens of µm at these speeds), or a readback that cannot be true. 1 mm is well clear of
/// the first three and far below what an uncommissioned drive (0, a 0 mm box), a wrong scaling
/// or an unreferenced encoder reads.
pub const READBACK_TOLERANCE_M: f64 = 1e-3;

/// Limits of one plate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlateLimits {
    /// Lowest face position (m).
    pub travel_min_m: f64,
    /// Highest face position (m).
    pub travel_max_m: f64,
    /// Largest speed (m/s).
    pub max_speed_m_per_s: f64,
    /// Largest acceleration (m/s²).
    pub max_acceleration_m_per_s2: f64,
}

/// Force limits of one load cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLimits {
    /// Normal force range (N).
    pub max_normal_force_n: f64,
    /// Shear force range, each component (N).
    pub max_shear_force_n: f64,
    /// Moment range, each component (N·m).
    pub max_moment_nm: f64,
}

/// All limits of the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Per plate, in [`PlateId::ALL`] order.
    pub plates: [PlateLimits; 4],
    /// Per load cell, in [`LoadCellId::ALL`] order.
    pub load_cells: [ForceLimits; 3],
    /// Smallest distance of opposite plates (m).
    pub min_opposite_distance_m: f64,
    /// Largest distance of opposite plates (m).
    pub max_opposite_distance_m: f64,
    /// Side plate face length (m): Lx and Ly may not exceed it, or the box opens.
    pub plate_face_length_m: f64,
}

impl Limits {
    /// The limits of a validated rig description.
    pub fn from_rig(rig: &ValidRig) -> Self {
        let g = &rig.description.geometry;
        Limits {
            plates: rig.plates.clone().map(|p| PlateLimits {
                travel_min_m: p.travel_min_m.value,
                travel_max_m: p.travel_max_m.value,
                max_speed_m_per_s: p.max_speed_m_per_s.value,
                max_acceleration_m_per_s2: p.max_acceleration_m_per_s2.value,
            }),
            load_cells: rig.load_cells.clone().map(|(c, _)| ForceLimits {
                max_normal_force_n: c.max_normal_force_n.value,
                max_shear_force_n: c.max_shear_force_n.value,
                max_moment_nm: c.max_moment_nm.value,
            }),
            min_opposite_distance_m: g.min_opposite_distance_m.value,
            max_opposite_distance_m: g.max_opposite_distance_m.value,
            plate_face_length_m: g.plate_face_length_m.value,
        }
    }

    /// The limit on one plate.
    pub fn plate(&self, plate: PlateId) -> &PlateLimits {
        &self.plates[plate.index()]
    }

    /// The trajectory a command would produce from a plate's current state, after checking the
    /// command's own numbers (finite, speeds and accelerations within the plate's limits).
    pub fn plan(
        &self,
        plate: PlateId,
        now_s: f64,
        position_m: f64,
        velocity_m_per_s: f64,
        command: &AxisCommand,
    ) -> Result<Trajectory, Error> {
        let lim = self.plate(plate);
        let invalid =
            |msg: String| Err(Error::new(ErrorKind::InvalidCommand, msg).with_plate(plate));
        let check_accel = |a: f64| -> Result<(), Error> {
            if !(a.is_finite() && a > 0.0) {
                return Err(Error::new(
                    ErrorKind::InvalidCommand,
                    format!("plate {plate}: acceleration {a} m/s² must be a finite number > 0"),
                )
                .with_plate(plate));
            }
            if a > lim.max_acceleration_m_per_s2 * (1.0 + 1e-9) {
                return Err(Error::new(
                    ErrorKind::LimitViolated,
                    format!(
                        "plate {plate}: acceleration {a} m/s² exceeds the plate's limit {} m/s²",
                        lim.max_acceleration_m_per_s2
                    ),
                )
                .with_plate(plate));
            }
            Ok(())
        };
        let check_speed = |v: f64| -> Result<(), Error> {
            if v.abs() > lim.max_speed_m_per_s * (1.0 + 1e-9) {
                return Err(Error::new(
                    ErrorKind::LimitViolated,
                    format!(
                        "plate {plate}: speed {:.4} mm/s exceeds the plate's limit {:.4} mm/s",
                        v.abs() * 1e3,
                        lim.max_speed_m_per_s * 1e3
                    ),
                )
                .with_plate(plate));
            }
            Ok(())
        };
        match *command {
            AxisCommand::MoveTo {
                position_m: target,
                velocity_m_per_s: v,
                acceleration_m_per_s2: a,
            } => {
                if !target.is_finite() {
                    return invalid(format!(
                        "plate {plate}: target position {target} is not a finite number"
                    ));
                }
                if !(v.is_finite() && v > 0.0) {
                    return invalid(format!(
                        "plate {plate}: move speed {v} m/s must be a finite number > 0"
                    ));
                }
                check_speed(v)?;
                check_accel(a)?;
                Ok(motion::plan_move(
                    now_s,
                    position_m,
                    velocity_m_per_s,
                    target,
                    v,
                    a,
                ))
            }
            AxisCommand::Velocity {
                velocity_m_per_s: v,
                duration_s,
                acceleration_m_per_s2: a,
            } => {
                if !v.is_finite() {
                    return invalid(format!(
                        "plate {plate}: velocity {v} m/s is not a finite number"
                    ));
                }
                if !(duration_s.is_finite() && duration_s > 0.0) {
                    return invalid(format!(
                        "plate {plate}: velocity command duration {duration_s} s must be a finite number > 0"
                    ));
                }
                check_speed(v)?;
                check_accel(a)?;
                Ok(motion::plan_velocity(
                    now_s,
                    position_m,
                    velocity_m_per_s,
                    v,
                    duration_s,
                    a,
                ))
            }
            AxisCommand::Stop => Ok(motion::plan_stop(
                now_s,
                position_m,
                velocity_m_per_s,
                lim.max_acceleration_m_per_s2,
            )),
        }
    }

    /// Check that the four trajectories keep the rig inside every geometric limit from `now_s`
    /// until all plates are at rest.
    pub fn check_trajectories(
        &self,
        trajectories: &[Trajectory; 4],
        now_s: f64,
    ) -> Result<(), Error> {
        let tol = GEOMETRY_TOLERANCE_M;
        for plate in PlateId::ALL {
            let lim = self.plate(plate);
            let (lo, hi) = trajectories[plate.index()].position_range_m();
            if lo < lim.travel_min_m - tol || hi > lim.travel_max_m + tol {
                return Err(Error::new(
                    ErrorKind::LimitViolated,
                    format!(
                        "plate {plate} would travel over [{:.3}, {:.3}] mm, outside its travel [{:.3}, {:.3}] mm",
                        lo * 1e3,
                        hi * 1e3,
                        lim.travel_min_m * 1e3,
                        lim.travel_max_m * 1e3
                    ),
                )
                .with_plate(plate));
            }
        }
        for (name, minus, plus) in [
            ("Lx", PlateId::XMinus, PlateId::XPlus),
            ("Ly", PlateId::YMinus, PlateId::YPlus),
        ] {
            let (lo, hi) = motion::combined_range(
                &trajectories[plus.index()],
                1.0,
                &trajectories[minus.index()],
                -1.0,
                now_s,
            );
            if lo < self.min_opposite_distance_m - tol {
                return Err(Error::new(
                    ErrorKind::LimitViolated,
                    format!(
                        "{name} would reach {:.3} mm, below the minimum distance {:.1} mm of plates {minus} and {plus}",
                        lo * 1e3,
                        self.min_opposite_distance_m * 1e3
                    ),
                ));
            }
            let max = self.max_box_length_m();
            if hi > max + tol {
                return Err(Error::new(
                    ErrorKind::LimitViolated,
                    format!(
                        "{name} would reach {:.3} mm, above the maximum distance {:.1} mm of plates {minus} and {plus} (the box would open)",
                        hi * 1e3,
                        max * 1e3
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The largest distance opposite plates may have: the rig's maximum, or less where the
    /// plates' faces are shorter (the box would open) (m).
    pub fn max_box_length_m(&self) -> f64 {
        self.max_opposite_distance_m.min(self.plate_face_length_m)
    }

    /// Could the rig really be where these readbacks say? Each opposite distance (Lx =
    /// x_plus − x_minus, Ly = y_plus − y_minus) must lie within the box limits, give or take
    /// [`READBACK_TOLERANCE_M`]; the error names the plate pair, what they read, the distance
    /// and the limits. Nothing should move on readbacks that fail this.
    pub fn check_readback_box(&self, positions_m: &[f64; 4]) -> Result<(), Error> {
        let geometry = BoxGeometry::new(*positions_m, 0.0);
        let (min, max) = (self.min_opposite_distance_m, self.max_box_length_m());
        let tol = READBACK_TOLERANCE_M;
        for axis in BoxAxis::ALL {
            let distance = geometry.opposite_distance_m(axis);
            // NaN fails both comparisons: written so that it counts as outside.
            if distance >= min - tol && distance <= max + tol {
                continue;
            }
            let (minus, plus) = axis.plates();
            let name = axis.length_name();
            return Err(Error::new(
                ErrorKind::LimitViolated,
                format!(
                    "impossible box readback: {name} = {plus} − {minus} = {:.3} mm (plate {minus} reads {:.3} mm, {plus} reads {:.3} mm), outside the limits [{:.1}, {:.1}] mm of plates {minus} and {plus} by more than the {:.1} mm tolerance; check the drives' commissioning (position scaling, reference)",
                    distance * 1e3,
                    positions_m[minus.index()] * 1e3,
                    positions_m[plus.index()] * 1e3,
                    min * 1e3,
                    max * 1e3,
                    tol * 1e3,
                ),
            ));
        }
        Ok(())
    }

    /// Is the rig at these positions inside every geometric limit?
    pub fn check_positions(&self, positions_m: &[f64; 4]) -> Result<(), Error> {
        let rest = std::array::from_fn(|i| Trajectory::at_rest(0.0, positions_m[i]));
        self.check_trajectories(&rest, 0.0)
    }

    /// Is every load cell of this sample within its force range?
    pub fn check_forces(&self, sample: &Sample) -> Result<(), Error> {
        for cell in LoadCellId::ALL {
            let lim = &self.load_cells[cell.index()];
            let w = &sample.load_cell(cell).wrench;
            let checks = [
                (
                    "normal force",
                    w.normal_force_n,
                    lim.max_normal_force_n,
                    "N",
                ),
                (
                    "shear force 1",
                    w.shear_force_1_n,
                    lim.max_shear_force_n,
                    "N",
                ),
                (
                    "shear force 2",
                    w.shear_force_2_n,
                    lim.max_shear_force_n,
                    "N",
                ),
                ("moment 1", w.moment_1_nm, lim.max_moment_nm, "N·m"),
                ("moment 2", w.moment_2_nm, lim.max_moment_nm, "N·m"),
            ];
            for (what, v, max, unit) in checks {
                if !v.is_finite() || v.abs() > max {
                    return Err(Error::new(
                        ErrorKind::LimitViolated,
                        format!(
                            "load cell {cell}: {what} {v:.3} {unit} exceeds its range ±{max} {unit}"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The checked result of a set of commands: the trajectories all four plates will follow.
#[derive(Debug, Clone, PartialEq)]
pub struct AcceptedMotion {
    /// New trajectories, in [`PlateId::ALL`] order (unchanged plates keep their current one).
    pub trajectories: [Trajectory; 4],
    /// Which plates got a new command.
    pub changed: [bool; 4],
    /// Plates not in the commands that must be stopped as well (a partial stop would have let
    /// them run into a limit).
    pub also_stopped: Vec<PlateId>,
}

/// Check a set of commands against the current motion of all plates; on success, return the
/// trajectories to follow. `current` are the trajectories the plates are following now (a plate
/// at rest has one with no segments); `states` are their readback positions and velocities.
pub fn accept(
    limits: &Limits,
    now_s: f64,
    current: &[Trajectory; 4],
    states: &[(f64, f64); 4],
    commands: &[PlateCommand],
) -> Result<AcceptedMotion, Error> {
    let mut next = current.clone();
    let mut changed = [false; 4];
    for c in commands {
        let i = c.plate.index();
        if changed[i] {
            return Err(Error::new(
                ErrorKind::InvalidCommand,
                format!("plate {} is commanded twice in one set", c.plate),
            )
            .with_plate(c.plate));
        }
        let (p, v) = states[i];
        next[i] = limits.plan(c.plate, now_s, p, v, &c.command)?;
        changed[i] = true;
    }
    // A stop of every commanded plate is always accepted: stopping is what makes things safe,
    // and refusing it because the rig is already outside a limit would make matters worse.
    let all_stops = !commands.is_empty()
        && commands
            .iter()
            .all(|c| matches!(c.command, AxisCommand::Stop));
    let mut also_stopped = Vec::new();
    if !all_stops {
        limits.check_trajectories(&next, now_s)?;
    } else if limits.check_trajectories(&next, now_s).is_err() {
        // Stopping only some plates can let the others run on into a limit: the partner of a
        // translation closing in on the plate that stopped. Then every plate still moving
        // stops too (stops are always legal), rather than the stop being refused.
        for (i, plate) in PlateId::ALL.into_iter().enumerate() {
            if !changed[i] && current[i].is_moving_at(now_s) {
                let (p, v) = states[i];
                next[i] = limits.plan(plate, now_s, p, v, &AxisCommand::Stop)?;
                changed[i] = true;
                also_stopped.push(plate);
            }
        }
    }
    Ok(AcceptedMotion {
        trajectories: next,
        changed,
        also_stopped,
    })
}
