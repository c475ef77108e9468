//! Motion sent in bounded segments: a drive that is a device of its own goes on with its last
//! command when the daemon dies or its link does, so it is never told where a motion ends
//! unless that end is close. Every motion (move, approach to positions, bounded velocity,
//! jog) is checked whole by [`crate::limits`]; the drive is then sent only the next piece of
//! that checked trajectory, refreshed at the control rate.
//!
//! The piece ends at the *stopping point* of the checked trajectory [`SEGMENT_HORIZON_S`] from
//! now: where the plate would come to rest if it followed the trajectory for the horizon and
//! then braked at the command's acceleration. A drive that plans its own trapezoid to that point
//! (as real positioning drives and our simulated ones do) moves exactly as the trajectory does
//! until the horizon, so a refresh within it keeps the motion smooth (no stop-and-go), and it
//! can never be ahead of the trajectory: the point is one the trajectory reaches no earlier
//! than the drive does, and it is clamped to the trajectory's proven extent.
//!
//! The bound: after the last refresh a plate at speed v braking at a runs on for at most
//! `v·h + v²/(2a)` and `h + v/a` (h = [`SEGMENT_HORIZON_S`]); for the Braunschweig plates
//! (2 mm/s, 10 mm/s²) 0.30 mm and 0.25 s. The executor's velocity commands already end within
//! the same horizon (their dead-man time), so this bound holds for every command.

use crate::limits::PlateLimits;
use crate::motion::Trajectory;
use crate::types::AxisCommand;

/// How far ahead in time (s) a segment reaches along the checked trajectory before its
/// braking. 50 ms: 2½ control periods at 50 Hz, 5 at 100 Hz, so a late tick or two do not
/// make the drive brake; the executor's dead-man time is the same.
pub const SEGMENT_HORIZON_S: f64 = 0.05;

/// A segment end this close to the one last sent is not sent again (m): below every drive's
/// resolution, and it saves the bus three writes a tick once a plate has its final target.
const RESEND_M: f64 = 0.05e-6;

/// Within this of the trajectory's final position a segment end *is* the final position (m):
/// the stopping point is computed, and a rounding error must not leave a plate 1 nm short.
const FINAL_SNAP_M: f64 = 1e-9;

/// How far a plate with these limits can run on after the last segment it was sent (m): a
/// horizon of cruise at full speed, then braking at full deceleration.
pub fn run_on_bound_m(limits: &PlateLimits) -> f64 {
    let (v, a) = (limits.max_speed_m_per_s, limits.max_acceleration_m_per_s2);
    v * SEGMENT_HORIZON_S + v * v / (2.0 * a)
}

/// How long a plate with these limits can run on after the last segment it was sent (s).
pub fn run_on_bound_s(limits: &PlateLimits) -> f64 {
    SEGMENT_HORIZON_S + limits.max_speed_m_per_s / limits.max_acceleration_m_per_s2
}

/// The cruise speed and acceleration of a command that moves a plate (m/s, m/s²); `None` for a
/// stop and for a zero speed, which is a stop too (drives refuse a profile velocity of 0).
pub fn motion_profile(command: &AxisCommand) -> Option<(f64, f64)> {
    let (speed, accel) = match *command {
        AxisCommand::MoveTo {
            velocity_m_per_s,
            acceleration_m_per_s2,
            ..
        }
        | AxisCommand::Velocity {
            velocity_m_per_s,
            acceleration_m_per_s2,
            ..
        } => (velocity_m_per_s.abs(), acceleration_m_per_s2),
        AxisCommand::Stop => return None,
    };
    (speed > 0.0).then_some((speed, accel))
}

/// Where the segment sent at `now_s` ends: the stopping point of `trajectory` at
/// `now_s + horizon_s` when braking at `deceleration_m_per_s2`, inside the trajectory's extent.
pub fn segment_end_m(
    trajectory: &Trajectory,
    now_s: f64,
    horizon_s: f64,
    deceleration_m_per_s2: f64,
) -> f64 {
    let final_m = trajectory.final_position_m();
    let at_s = now_s + horizon_s;
    if at_s >= trajectory.end_s() {
        return final_m;
    }
    let (p, v) = trajectory.state_at(at_s);
    let stop_m = p + v * v.abs() / (2.0 * deceleration_m_per_s2);
    let (lo, hi) = trajectory.position_range_m();
    let end_m = stop_m.clamp(lo, hi);
    if (end_m - final_m).abs() <= FINAL_SNAP_M {
        final_m
    } else {
        end_m
    }
}

/// One plate's checked motion being fed to its drive segment by segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentFeed {
    speed_m_per_s: f64,
    acceleration_m_per_s2: f64,
    /// The end of the segment last sent (m).
    sent_end_m: f64,
    /// True once the segment sent ends where the trajectory does: nothing left to feed.
    complete: bool,
}

impl SegmentFeed {
    /// Start feeding `trajectory`, checked for `command`: the feed and the first segment, or
    /// `None` when the command does not move the plate (a stop, or zero speed: send a stop).
    pub fn start(
        command: &AxisCommand,
        trajectory: &Trajectory,
        now_s: f64,
    ) -> Option<(SegmentFeed, AxisCommand)> {
        let (speed_m_per_s, acceleration_m_per_s2) = motion_profile(command)?;
        let end_m = segment_end_m(trajectory, now_s, SEGMENT_HORIZON_S, acceleration_m_per_s2);
        let feed = SegmentFeed {
            speed_m_per_s,
            acceleration_m_per_s2,
            sent_end_m: end_m,
            complete: end_m == trajectory.final_position_m(),
        };
        Some((feed, feed.command(end_m)))
    }

    /// The next segment of `trajectory` at `now_s`, if its end moved; `None` when there is
    /// nothing new to send. `plate_now_m`: where the plate is now (its readback, extrapolated),
    /// if known; the end is then kept within `max_lead_m` of it, so a plate that has fallen
    /// behind its trajectory (a late tick, a slow link, a blocked plate) is never sent a target
    /// further ahead of it than the bound while the trajectory runs on.
    pub fn next(
        &mut self,
        trajectory: &Trajectory,
        now_s: f64,
        plate_now_m: Option<f64>,
        max_lead_m: f64,
    ) -> Option<AxisCommand> {
        if self.complete {
            return None;
        }
        let mut end_m = segment_end_m(
            trajectory,
            now_s,
            SEGMENT_HORIZON_S,
            self.acceleration_m_per_s2,
        );
        if let Some(p) = plate_now_m {
            end_m = end_m.clamp(p - max_lead_m, p + max_lead_m);
        }
        let final_m = trajectory.final_position_m();
        if (end_m - self.sent_end_m).abs() < RESEND_M && end_m != final_m {
            return None;
        }
        self.sent_end_m = end_m;
        self.complete = end_m == final_m;
        Some(self.command(end_m))
    }

    /// True once the drive has been sent the trajectory's final position.
    pub fn is_complete(&self) -> bool {
        self.complete
    }

    /// The end of the segment last sent (m): where the plate stops if nothing more is sent.
    pub fn sent_end_m(&self) -> f64 {
        self.sent_end_m
    }

    /// Cruise speed and acceleration of the segments (m/s, m/s²).
    pub fn profile(&self) -> (f64, f64) {
        (self.speed_m_per_s, self.acceleration_m_per_s2)
    }

    fn command(&self, end_m: f64) -> AxisCommand {
        AxisCommand::MoveTo {
            position_m: end_m,
            velocity_m_per_s: self.speed_m_per_s,
            acceleration_m_per_s2: self.acceleration_m_per_s2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::{plan_command, plan_move, plan_velocity};

    const V: f64 = 0.002;
    const A: f64 = 0.01;

    fn limits() -> PlateLimits {
        PlateLimits {
            travel_min_m: -1.0,
            travel_max_m: 1.0,
            max_speed_m_per_s: V,
            max_acceleration_m_per_s2: A,
        }
    }

    /// A drive as the simulated devices model it: it plans its own trapezoid from its state to
    /// each target it is sent. Feeds `checked` every `period_s` from `t0` until `stop_feeding_s`;
    /// returns the largest deviation from the checked trajectory, the largest lead of a sent
    /// target over the drive's position, the largest signed excess of the drive's position over
    /// the checked one, and the drive's trajectory after the last refresh.
    fn follow(
        checked: &Trajectory,
        command: &AxisCommand,
        period_s: f64,
        stop_feeding_s: f64,
    ) -> (f64, f64, f64, Trajectory) {
        let t0 = checked.start_s;
        let (mut feed, first) = SegmentFeed::start(command, checked, t0).unwrap();
        let plan = |t: f64, from: &Trajectory, cmd: &AxisCommand| {
            let (p, v) = from.state_at(t);
            plan_command(t, p, v, cmd, A)
        };
        let lead = |t: f64, drive: &Trajectory, cmd: &AxisCommand| match cmd {
            AxisCommand::MoveTo { position_m, .. } => (position_m - drive.state_at(t).0).abs(),
            _ => 0.0,
        };
        let mut drive = plan(t0, checked, &first);
        let mut max_lead = lead(t0, &drive, &first);
        let mut max_dev: f64 = 0.0;
        let mut max_excess = f64::NEG_INFINITY;
        let mut t = t0;
        while t < checked.end_s() + 1.0 {
            let step = period_s / 10.0;
            for k in 1..=10 {
                let tk = t + step * f64::from(k);
                let excess = drive.state_at(tk).0 - checked.state_at(tk).0;
                max_dev = max_dev.max(excess.abs());
                max_excess = max_excess.max(excess);
            }
            t += period_s;
            let plate_now_m = Some(drive.state_at(t).0);
            if t <= stop_feeding_s
                && let Some(c) = feed.next(checked, t, plate_now_m, run_on_bound_m(&limits()))
            {
                drive = plan(t, &drive, &c);
                max_lead = max_lead.max(lead(t, &drive, &c));
            }
        }
        (max_dev, max_lead, max_excess, drive)
    }

    #[test]
    fn a_refreshed_move_follows_its_checked_trajectory_without_stopping_between_segments() {
        for period_s in [0.01, 0.02, 0.04] {
            for (p0, v0, target) in [(0.0, 0.0, 0.03), (0.0, 0.0, -0.0004), (0.0, -V, 0.01)] {
                let cmd = AxisCommand::MoveTo {
                    position_m: target,
                    velocity_m_per_s: V,
                    acceleration_m_per_s2: A,
                };
                let checked = plan_move(1.0, p0, v0, target, V, A);
                let (dev, lead, _, drive) = follow(&checked, &cmd, period_s, f64::INFINITY);
                assert!(
                    dev < 1e-9,
                    "period {period_s} s, move to {target}: the drive left the checked trajectory by {dev} m"
                );
                assert!(lead <= run_on_bound_m(&limits()) + 1e-12, "lead {lead} m");
                assert!((drive.final_position_m() - target).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn a_refreshed_velocity_command_follows_its_checked_trajectory() {
        for (v0, v) in [(0.0, V), (V, -V), (V, 0.5 * V)] {
            let cmd = AxisCommand::Velocity {
                velocity_m_per_s: v,
                duration_s: 2.0,
                acceleration_m_per_s2: A,
            };
            let checked = plan_velocity(0.0, 0.0, v0, v, 2.0, A);
            let (dev, _, _, drive) = follow(&checked, &cmd, 0.02, f64::INFINITY);
            assert!(dev < 1e-9, "{v0} → {v}: deviation {dev} m");
            assert!((drive.final_position_m() - checked.final_position_m()).abs() < 1e-12);
        }
    }

    #[test]
    fn an_unrefreshed_drive_stops_within_the_bound_and_never_beyond_the_checked_motion() {
        let cmd = AxisCommand::MoveTo {
            position_m: 0.03,
            velocity_m_per_s: V,
            acceleration_m_per_s2: A,
        };
        let checked = plan_move(0.0, 0.0, 0.0, 0.03, V, A);
        for stop_s in [0.05, 0.2, 1.0, 5.0] {
            let (_, _, excess, drive) = follow(&checked, &cmd, 0.02, stop_s);
            let (p_last, _) = checked.state_at(stop_s);
            let ran_on_m = drive.final_position_m() - p_last;
            assert!(
                ran_on_m <= run_on_bound_m(&limits()) + 1e-12,
                "fed until {stop_s} s: ran on {ran_on_m} m"
            );
            assert!(drive.end_s() - stop_s <= run_on_bound_s(&limits()) + 1e-9);
            // Never ahead of the checked trajectory at any time.
            assert!(excess <= 1e-12, "fed until {stop_s} s: ahead by {excess} m");
        }
        assert!((run_on_bound_m(&limits()) - 0.3e-3).abs() < 1e-12);
        assert!((run_on_bound_s(&limits()) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn a_plate_behind_its_trajectory_is_never_sent_a_target_beyond_the_bound_ahead_of_it() {
        let cmd = AxisCommand::MoveTo {
            position_m: 0.03,
            velocity_m_per_s: V,
            acceleration_m_per_s2: A,
        };
        let checked = plan_move(0.0, 0.0, 0.0, 0.03, V, A);
        let (mut feed, _) = SegmentFeed::start(&cmd, &checked, 0.0).unwrap();
        // The plate is stuck at 1 mm while the trajectory is at 4 mm.
        let bound = run_on_bound_m(&limits());
        let Some(AxisCommand::MoveTo { position_m, .. }) =
            feed.next(&checked, 2.0, Some(1e-3), bound)
        else {
            panic!("no segment");
        };
        assert!((position_m - (1e-3 + bound)).abs() < 1e-12, "{position_m}");
        // It catches up: the end is the trajectory's own again.
        let (p, _) = checked.state_at(2.02);
        let Some(AxisCommand::MoveTo { position_m, .. }) =
            feed.next(&checked, 2.02, Some(p), bound)
        else {
            panic!("no segment");
        };
        assert_eq!(
            position_m,
            segment_end_m(&checked, 2.02, SEGMENT_HORIZON_S, A)
        );
    }

    #[test]
    fn a_stop_or_a_zero_speed_is_not_fed() {
        let checked = Trajectory::at_rest(0.0, 0.0);
        let zero = AxisCommand::Velocity {
            velocity_m_per_s: 0.0,
            duration_s: 0.05,
            acceleration_m_per_s2: A,
        };
        assert!(SegmentFeed::start(&zero, &checked, 0.0).is_none());
        assert!(SegmentFeed::start(&AxisCommand::Stop, &checked, 0.0).is_none());
    }

    #[test]
    fn a_short_velocity_command_is_one_segment() {
        let cmd = AxisCommand::Velocity {
            velocity_m_per_s: V,
            duration_s: SEGMENT_HORIZON_S,
            acceleration_m_per_s2: A,
        };
        let checked = plan_velocity(0.0, 0.0, V, V, SEGMENT_HORIZON_S, A);
        let (feed, first) = SegmentFeed::start(&cmd, &checked, 0.0).unwrap();
        assert!(feed.is_complete());
        assert_eq!(
            first,
            AxisCommand::MoveTo {
                position_m: checked.final_position_m(),
                velocity_m_per_s: V,
                acceleration_m_per_s2: A
            }
        );
    }
}
