//! How long a protocol may run. Every step gets an upper bound on its duration from what it
//! is: a hold or a path lasts its time; a move or an approach its distance at its speed (plus
//! the time to accelerate and brake); a constant-rate compaction the time the box takes to
//! close to its smallest size; a stress ramp or unload the ramp from the furthest stress the
//! load cell measures; stress levels their `max_wait_s` and `hold_s` each; `until.time_s`
//! shortens any of them. Repeats multiply. Every time value, every step and the whole
//! protocol must fit [`MAX_RUN_TIME_S`], so a typing slip (`time_s: 1e308`, a speed of
//! 1e-300 m/s) is refused instead of running for ever.
//!
//! What the bound cannot know: a closed-loop step (stress ramp, unload, stress hold) ends when
//! the stress settles, and a powder that never settles keeps it going; give those steps an
//! `until.time_s` when that matters. The rig's limits and the supervisor apply whatever the
//! bound says.

/// The longest a run may last (s): 7 days. Long enough for creep and relaxation tests of
/// days; a run that would last longer is a mistake in the protocol (at the control rate of
/// 100 Hz it would also record more than 60 million samples).
pub const MAX_RUN_TIME_S: f64 = 7.0 * 24.0 * 3600.0;

/// Longest time to move a distance at a cruise speed with an acceleration: the trapezoid's
/// d/v + v/a bounds the triangle as well.
pub fn move_time_s(distance_m: f64, speed_m_per_s: f64, acceleration_m_per_s2: f64) -> f64 {
    distance_m.abs() / speed_m_per_s + speed_m_per_s / acceleration_m_per_s2
}

/// `1000000 s (11.6 days)`, `3.5e298 s`, for messages.
pub fn describe_s(t: f64) -> String {
    if !t.is_finite() || t >= 1e9 {
        format!("{t:.3e} s")
    } else if t >= 86_400.0 {
        format!("{t:.0} s ({:.1} days)", t / 86_400.0)
    } else if t >= 3600.0 {
        format!("{t:.0} s ({:.1} h)", t / 3600.0)
    } else {
        format!("{} s", (t * 1000.0).round() / 1000.0)
    }
}

/// The limit, for messages.
pub fn limit_text() -> String {
    format!("the longest run, {MAX_RUN_TIME_S} s (7 days; MAX_RUN_TIME_S)")
}
