//! Motion profiles: the trapezoidal trajectories a plate follows for each command.
//!
//! One model is shared by the limit checker (which proves a command safe over its whole
//! duration before accepting it) and the kinematic simulator (which then follows exactly that
//! trajectory), so "accepted" and "what happens" cannot disagree in simulation. A trajectory is a
//! list of constant-acceleration segments starting from the plate's current position and
//! velocity, ending at rest.

use serde::{Deserialize, Serialize};

/// A stretch of constant acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Start time, relative to the trajectory's start (s).
    pub t0_s: f64,
    /// Duration (s, ≥ 0).
    pub duration_s: f64,
    /// Position at the segment's start (m).
    pub p0_m: f64,
    /// Velocity at the segment's start (m/s).
    pub v0_m_per_s: f64,
    /// Constant acceleration over the segment (m/s²).
    pub a_m_per_s2: f64,
}

impl Segment {
    fn at(&self, t_s: f64) -> (f64, f64) {
        let dt = (t_s - self.t0_s).clamp(0.0, self.duration_s);
        (
            self.p0_m + self.v0_m_per_s * dt + 0.5 * self.a_m_per_s2 * dt * dt,
            self.v0_m_per_s + self.a_m_per_s2 * dt,
        )
    }

    fn end(&self) -> (f64, f64) {
        self.at(self.t0_s + self.duration_s)
    }
}

/// A plate's motion from a start state to rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Absolute start time on the rig clock (s).
    pub start_s: f64,
    /// Position at the start (m).
    pub start_position_m: f64,
    /// Velocity at the start (m/s).
    pub start_velocity_m_per_s: f64,
    /// The constant-acceleration segments, contiguous, from relative time 0.
    pub segments: Vec<Segment>,
}

impl Trajectory {
    /// A plate at rest at a position.
    pub fn at_rest(start_s: f64, position_m: f64) -> Self {
        Trajectory {
            start_s,
            start_position_m: position_m,
            start_velocity_m_per_s: 0.0,
            segments: Vec::new(),
        }
    }

    /// Total duration (s).
    pub fn duration_s(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.t0_s + s.duration_s)
    }

    /// Absolute time at which the plate comes to rest (s).
    pub fn end_s(&self) -> f64 {
        self.start_s + self.duration_s()
    }

    /// Where the plate comes to rest (m).
    pub fn final_position_m(&self) -> f64 {
        self.segments
            .last()
            .map_or(self.start_position_m, |s| s.end().0)
    }

    /// Position and velocity at an absolute time (before the start: the start state, after the
    /// end: at rest at the final position).
    pub fn state_at(&self, time_s: f64) -> (f64, f64) {
        let t = time_s - self.start_s;
        if t <= 0.0 || self.segments.is_empty() {
            let v = if self.segments.is_empty() {
                0.0
            } else {
                self.start_velocity_m_per_s
            };
            return (self.start_position_m, v);
        }
        for s in &self.segments {
            if t < s.t0_s + s.duration_s {
                return s.at(t);
            }
        }
        (self.final_position_m(), 0.0)
    }

    /// True while the plate is still moving at `time_s`.
    pub fn is_moving_at(&self, time_s: f64) -> bool {
        time_s < self.end_s() && !self.segments.is_empty()
    }

    /// Relative times at which the acceleration changes (segment boundaries), from 0 to the end.
    pub fn breakpoints_s(&self) -> impl Iterator<Item = f64> + '_ {
        std::iter::once(0.0).chain(self.segments.iter().map(|s| s.t0_s + s.duration_s))
    }

    /// Acceleration at a relative time inside the trajectory (m/s²); 0 after the end.
    fn accel_at_rel(&self, t: f64) -> f64 {
        self.segments
            .iter()
            .find(|s| t >= s.t0_s && t < s.t0_s + s.duration_s)
            .map_or(0.0, |s| s.a_m_per_s2)
    }

    /// Minimum and maximum position over the whole trajectory (m).
    pub fn position_range_m(&self) -> (f64, f64) {
        let mut lo = self.start_position_m;
        let mut hi = lo;
        for s in &self.segments {
            let (p1, _) = s.end();
            lo = lo.min(p1);
            hi = hi.max(p1);
            // A velocity sign change inside the segment is an extreme of position.
            if s.a_m_per_s2 != 0.0 {
                let t_star = -s.v0_m_per_s / s.a_m_per_s2;
                if t_star > 0.0 && t_star < s.duration_s {
                    let (p, _) = s.at(s.t0_s + t_star);
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
            }
        }
        (lo, hi)
    }
}

/// Limits a trajectory must respect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionLimits {
    /// Largest speed (m/s, > 0).
    pub max_speed_m_per_s: f64,
    /// Largest acceleration magnitude (m/s², > 0).
    pub max_acceleration_m_per_s2: f64,
}

struct Builder {
    t_s: f64,
    p_m: f64,
    v_m_per_s: f64,
    segments: Vec<Segment>,
}

impl Builder {
    /// A trajectory under construction, starting (relative time 0) at this state.
    fn new(p0_m: f64, v0_m_per_s: f64) -> Self {
        Builder {
            t_s: 0.0,
            p_m: p0_m,
            v_m_per_s: v0_m_per_s,
            segments: Vec::new(),
        }
    }

    fn push(&mut self, duration_s: f64, a_m_per_s2: f64) {
        if duration_s.is_nan() || duration_s <= 0.0 {
            return;
        }
        let s = Segment {
            t0_s: self.t_s,
            duration_s,
            p0_m: self.p_m,
            v0_m_per_s: self.v_m_per_s,
            a_m_per_s2,
        };
        let (p, v) = s.end();
        self.t_s += duration_s;
        self.p_m = p;
        self.v_m_per_s = v;
        self.segments.push(s);
    }

    /// Ramp the velocity to `v_target` at acceleration `a` (> 0).
    fn ramp_to(&mut self, v_target: f64, a: f64) {
        let dv = v_target - self.v_m_per_s;
        self.push(dv.abs() / a, dv.signum() * a);
        self.v_m_per_s = v_target;
    }

    fn finish(mut self, start_s: f64, p0: f64, v0: f64) -> Trajectory {
        // Pin the final velocity to exact zero (ramp durations are rounded).
        if let Some(last) = self.segments.last_mut() {
            let end_v = last.v0_m_per_s + last.a_m_per_s2 * last.duration_s;
            if end_v.abs() > 1e-12 && last.a_m_per_s2 != 0.0 {
                last.duration_s = (-last.v0_m_per_s / last.a_m_per_s2).max(0.0);
            }
        }
        self.v_m_per_s = 0.0;
        Trajectory {
            start_s,
            start_position_m: p0,
            start_velocity_m_per_s: v0,
            segments: self.segments,
        }
    }
}

/// The trajectory that stops a plate moving at `v0` from `p0` with deceleration `a`.
pub fn plan_stop(start_s: f64, p0_m: f64, v0_m_per_s: f64, a_m_per_s2: f64) -> Trajectory {
    let mut b = Builder::new(p0_m, v0_m_per_s);
    b.ramp_to(0.0, a_m_per_s2);
    b.finish(start_s, p0_m, v0_m_per_s)
}

/// The trajectory of a move to `target_m` at cruise speed `v_max` and acceleration `a`, from the
/// current state (possibly moving, possibly the wrong way: then it first stops, overshooting by
/// the stopping distance, and that overshoot is part of what the checker sees).
pub fn plan_move(
    start_s: f64,
    p0_m: f64,
    v0_m_per_s: f64,
    target_m: f64,
    v_max: f64,
    a: f64,
) -> Trajectory {
    let mut b = Builder::new(p0_m, v0_m_per_s);
    let d = target_m - b.p_m;
    let dir = if d >= 0.0 { 1.0 } else { -1.0 };
    let v_along = b.v_m_per_s * dir;
    let stop_dist = b.v_m_per_s * b.v_m_per_s / (2.0 * a);
    if v_along < 0.0 || stop_dist > d.abs() {
        // Moving away, or too fast to stop in time: stop first, then a rest-to-rest move.
        b.ramp_to(0.0, a);
    } else if v_along > v_max {
        b.ramp_to(dir * v_max, a);
    }
    let d = target_m - b.p_m;
    let dir = if d >= 0.0 { 1.0 } else { -1.0 };
    let dist = d.abs();
    let v0 = (b.v_m_per_s * dir).max(0.0);
    // Accelerate from v0 to v_peak, cruise, decelerate to 0; v_peak limited by the distance.
    let full = (2.0 * v_max * v_max - v0 * v0) / (2.0 * a);
    let (v_peak, cruise_s) = if full <= dist {
        (v_max, (dist - full) / v_max)
    } else {
        (((2.0 * a * dist + v0 * v0) / 2.0).sqrt().max(v0), 0.0)
    };
    b.ramp_to(dir * v_peak, a);
    b.push(cruise_s, 0.0);
    b.ramp_to(0.0, a);
    b.finish(start_s, p0_m, v0_m_per_s)
}

/// The trajectory of a bounded velocity command: ramp to `v`, hold until `duration_s` after the
/// start, ramp to rest.
pub fn plan_velocity(
    start_s: f64,
    p0_m: f64,
    v0_m_per_s: f64,
    v_m_per_s: f64,
    duration_s: f64,
    a: f64,
) -> Trajectory {
    let mut b = Builder::new(p0_m, v0_m_per_s);
    b.ramp_to(v_m_per_s, a);
    let hold = duration_s - b.t_s;
    b.push(hold, 0.0);
    b.ramp_to(0.0, a);
    b.finish(start_s, p0_m, v0_m_per_s)
}

/// The trajectory an axis command produces from a plate's state (`stop_accel_m_per_s2` is the
/// deceleration of a `Stop`): the one mapping shared by the limit checker, the simulator and the
/// executor's progress watch. The command's numbers are not checked here ([`crate::limits`]
/// does that).
pub fn plan_command(
    start_s: f64,
    p0_m: f64,
    v0_m_per_s: f64,
    command: &crate::types::AxisCommand,
    stop_accel_m_per_s2: f64,
) -> Trajectory {
    use crate::types::AxisCommand;
    match *command {
        AxisCommand::MoveTo {
            position_m,
            velocity_m_per_s,
            acceleration_m_per_s2,
        } => plan_move(
            start_s,
            p0_m,
            v0_m_per_s,
            position_m,
            velocity_m_per_s,
            acceleration_m_per_s2,
        ),
        AxisCommand::Velocity {
            velocity_m_per_s,
            duration_s,
            acceleration_m_per_s2,
        } => plan_velocity(
            start_s,
            p0_m,
            v0_m_per_s,
            velocity_m_per_s,
            duration_s,
            acceleration_m_per_s2,
        ),
        AxisCommand::Stop => plan_stop(start_s, p0_m, v0_m_per_s, stop_accel_m_per_s2),
    }
}

/// Minimum and maximum of `sign_a·a(t) + sign_b·b(t)` over the union of both trajectories'
/// durations, from `now_s` on: exact, because the combination is quadratic between the merged
/// breakpoints, so its extremes lie at a breakpoint or at a vertex.
pub fn combined_range(
    a: &Trajectory,
    sign_a: f64,
    b: &Trajectory,
    sign_b: f64,
    now_s: f64,
) -> (f64, f64) {
    let mut times: Vec<f64> = a
        .breakpoints_s()
        .map(|t| t + a.start_s)
        .chain(b.breakpoints_s().map(|t| t + b.start_s))
        .filter(|&t| t >= now_s)
        .collect();
    times.push(now_s);
    times.sort_by(f64::total_cmp);
    times.dedup();
    let f = |t: f64| sign_a * a.state_at(t).0 + sign_b * b.state_at(t).0;
    let fv = |t: f64| sign_a * a.state_at(t).1 + sign_b * b.state_at(t).1;
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for w in times.windows(2) {
        let (t0, t1) = (w[0], w[1]);
        let acc = sign_a * a.accel_at_rel(t0 - a.start_s) + sign_b * b.accel_at_rel(t0 - b.start_s);
        for t in [t0, t1] {
            let v = f(t);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if acc != 0.0 {
            let t_star = t0 - fv(t0) / acc;
            if t_star > t0 && t_star < t1 {
                let v = f(t_star);
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if times.len() == 1 {
        let v = f(times[0]);
        lo = v;
        hi = v;
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn move_from_rest_reaches_target_at_rest() {
        let t = plan_move(0.0, 0.0, 0.0, 0.01, 0.002, 0.01);
        assert!((t.final_position_m() - 0.01).abs() < 1e-12);
        let (p, v) = t.state_at(1e6);
        assert!((p - 0.01).abs() < 1e-12 && v == 0.0);
        // trapezoid: 0.2 s ramp, 4.8 s cruise, 0.2 s ramp
        assert!((t.duration_s() - 5.2).abs() < 1e-9, "{}", t.duration_s());
    }

    #[test]
    fn short_move_is_triangular() {
        let t = plan_move(0.0, 0.0, 0.0, 1e-6, 0.002, 0.01);
        assert!((t.final_position_m() - 1e-6).abs() < 1e-15);
        let peak = t.segments[0].end().1;
        assert!(peak < 0.002);
    }

    #[test]
    fn reversing_mid_move_overshoots_by_the_stopping_distance() {
        // Moving at +2 mm/s, commanded back to where it is: it must first stop.
        let t = plan_move(0.0, 0.0, 0.002, 0.0, 0.002, 0.01);
        let (lo, hi) = t.position_range_m();
        assert!((hi - 0.002 * 0.002 / 0.02).abs() < 1e-12, "{hi}");
        assert!(lo >= -1e-15);
        assert!(t.final_position_m().abs() < 1e-12);
    }

    #[test]
    fn velocity_command_holds_then_stops() {
        let t = plan_velocity(1.0, 0.0, 0.0, -0.001, 2.0, 0.01);
        let (_, v) = t.state_at(2.0);
        assert!((v + 0.001).abs() < 1e-12);
        assert!(!t.is_moving_at(3.2));
        assert!((t.final_position_m() - (-0.001 * 2.0)).abs() < 1e-9);
    }

    #[test]
    fn combined_range_finds_interior_extreme() {
        // x+ moves out quickly, x- follows slowly: the gap grows in between.
        let xp = plan_move(0.0, 0.05, 0.0, 0.06, 0.01, 0.1);
        let xm = plan_move(0.0, -0.05, 0.0, -0.04, 0.001, 0.1);
        let (lo, hi) = combined_range(&xp, 1.0, &xm, -1.0, 0.0);
        assert!((lo - 0.1).abs() < 1e-9 || lo < 0.1);
        assert!(hi > 0.105, "{hi}");
        assert!((xp.final_position_m() - xm.final_position_m() - 0.1).abs() < 1e-9);
    }
}
