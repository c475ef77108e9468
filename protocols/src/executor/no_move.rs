//! "No silent no-move": the motion each plate was commanded, followed over a window, must
//! show up in its readback, or the run faults.

use biax_rig::motion::{self, Trajectory};
use biax_rig::{PlateCommand, PlateId};

use super::Executor;
use super::observation::Observation;

/// The commanded motion of each plate since its window started.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct MotionWatch {
    /// The motion the last command of each plate asked for.
    trajectory: [Option<Trajectory>; 4],
    /// When each plate's window started (s).
    window_start_s: [f64; 4],
    /// Readback position at the window's start (m).
    window_start_position_m: [f64; 4],
    /// Signed displacement the commands asked for over the window (m): a move there and back
    /// asks for none, so readback noise is never mistaken for progress or for its absence.
    expected_m: [f64; 4],
    /// The last tick's time (s).
    last_time_s: Option<f64>,
}

impl MotionWatch {
    /// Nothing commanded yet.
    pub(super) fn new() -> Self {
        MotionWatch {
            trajectory: [None, None, None, None],
            window_start_s: [0.0; 4],
            window_start_position_m: [0.0; 4],
            expected_m: [0.0; 4],
            last_time_s: None,
        }
    }
}

impl Executor {
    /// Every plate's window starts now (at the start and on resume, when nothing has moved).
    pub(super) fn reset_watch_windows(&mut self, o: &Observation) {
        let w = &mut self.motion_watch;
        for i in 0..4 {
            w.window_start_s[i] = o.time_s;
            w.window_start_position_m[i] = o.position_m[i];
            w.expected_m[i] = 0.0;
        }
    }

    /// The fault's reason when commanded motion did not show up in the readback.
    pub(super) fn check_no_move(&mut self, o: &Observation) -> Option<String> {
        let w = &mut self.motion_watch;
        let last = w.last_time_s.replace(o.time_s);
        for p in PlateId::ALL {
            let i = p.index();
            if let (Some(tr), Some(t0)) = (&w.trajectory[i], last) {
                w.expected_m[i] += tr.state_at(o.time_s).0 - tr.state_at(t0).0;
            }
            if o.time_s - w.window_start_s[i] >= self.cfg.no_move_window_s {
                let expected = w.expected_m[i].abs();
                // Progress in the commanded direction (negative if it went the other way).
                let moved =
                    (o.position_m[i] - w.window_start_position_m[i]) * w.expected_m[i].signum();
                let span = o.time_s - w.window_start_s[i];
                w.window_start_s[i] = o.time_s;
                w.window_start_position_m[i] = o.position_m[i];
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

    /// The motion this tick's commands ask for, from where each plate is.
    pub(super) fn note_commands(&mut self, o: &Observation, commands: &[PlateCommand]) {
        for c in commands {
            let i = c.plate.index();
            let (p, v) = (o.position_m[i], o.velocity_m_per_s[i]);
            let a_max = self.rig.limits.plates[i].max_acceleration_m_per_s2;
            self.motion_watch.trajectory[i] =
                Some(motion::plan_command(o.time_s, p, v, &c.command, a_max));
        }
    }
}
