//! The run-time checks of validation: every time value, step and protocol within
//! [`MAX_RUN_TIME_S`] ([`crate::run_time`]), and each step's longest duration.

use biax_rig::PlateId;

use super::Checker;
use crate::run_time::{MAX_RUN_TIME_S, describe_s, limit_text, move_time_s};
use crate::spec::{Compact, Drive, StopConditions};

impl Checker<'_> {
    /// A time value (s) that must fit the longest run.
    pub(super) fn not_too_long(&mut self, path: &str, v: f64) {
        if v.is_finite() && v > MAX_RUN_TIME_S {
            self.time_reported = true;
            self.err(
                path,
                format!("= {} is longer than {}", describe_s(v), limit_text()),
            );
        }
    }

    /// A step's longest duration, refused at the field that makes it too long. Returns 0 for
    /// values already refused as not finite, so they are reported once.
    pub(super) fn bounded(&mut self, path: &str, t: f64, what: &str) -> f64 {
        if !t.is_finite() || t < 0.0 {
            return 0.0;
        }
        if t > MAX_RUN_TIME_S {
            self.time_reported = true;
            self.err(
                path,
                format!(
                    "makes {what} last up to {}, longer than {}",
                    describe_s(t),
                    limit_text()
                ),
            );
        }
        t
    }

    /// Longest time for plates to reach targets (or, without one, the inner end of their
    /// travel) at a speed.
    pub(super) fn travel_time(
        &self,
        targets: &[(PlateId, Option<f64>)],
        speed_m_per_s: f64,
    ) -> f64 {
        let mut t: f64 = 0.0;
        for (p, target) in targets {
            let at = self.plates.at(*p);
            let distance = match target {
                Some(v) => (v - at.lo).abs().max((v - at.hi).abs()),
                None if p.outward_sign() > 0.0 => at.hi - self.plates.travel(*p).lo,
                None => self.plates.travel(*p).hi - at.lo,
            };
            let a = self.rig.limits.plate(*p).max_acceleration_m_per_s2;
            t = t.max(move_time_s(distance, speed_m_per_s, a));
        }
        t
    }

    /// A compaction's longest duration (s), from where the plates are when it starts.
    pub(super) fn compact_time(&mut self, path: &str, c: &Compact, until: &StopConditions) -> f64 {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        let l = self.plates.legal_length(c.axis);
        let l_min = self.plates.box_limits().lo;
        let s_max = self.rig.max_stress(c.axis);
        let dpath = format!("{path}.drive");
        let (natural, field) = match &c.drive {
            // Closing at a constant rate, the box reaches its smallest size in this time.
            Drive::Velocity { speed_m_per_s: v } if ok(*v) => (
                (l.hi - l_min).max(0.0) / v,
                format!("{dpath}.speed_m_per_s"),
            ),
            Drive::StrainRate { rate_per_s: r } if ok(*r) => (
                (l.hi / l_min).ln().max(0.0) / r,
                format!("{dpath}.rate_per_s"),
            ),
            Drive::StressRamp {
                rate_pa_per_s: r,
                target_stress_pa: s,
            } if ok(*r) && s.is_finite() => (
                s.max(s_max - s).max(0.0) / r,
                format!("{dpath}.rate_pa_per_s"),
            ),
            Drive::StressSteps { levels_pa, settle } => (
                levels_pa.len() as f64 * (settle.max_wait_s + settle.hold_s),
                format!("{dpath}.settle.max_wait_s"),
            ),
            _ => return 0.0,
        };
        let bound = match until.time_s {
            Some(t) if ok(t) => natural.min(t),
            _ => natural,
        };
        self.bounded(&field, bound, "the compaction")
    }
}
