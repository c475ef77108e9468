//! The walk over a protocol's steps: each step's one action ([`super::action::content`]) or
//! repeat checked in order, from where the plates may be, with the longest time each may last.

use super::action::{Action, Content, content};
use super::{Checker, MAX_REPEAT_DEPTH};
use crate::run_time::{MAX_RUN_TIME_S, describe_s, limit_text};
use crate::spec::{Repeat, Step};

impl Checker<'_> {
    /// Check steps in order, from where the plates may be; returns their longest duration (s).
    pub(super) fn steps(
        &mut self,
        prefix: &str,
        steps: &[Step],
        solid_volume_m3: f64,
        depth: usize,
    ) -> f64 {
        let mut total = 0.0;
        for (i, st) in steps.iter().enumerate() {
            total += self.step(&format!("{prefix}[{i}]"), st, solid_volume_m3, depth);
        }
        total
    }

    /// Check one step and move [`Checker::plates`] on to where the step may leave them;
    /// returns the step's longest duration (s).
    pub(super) fn step(&mut self, path: &str, s: &Step, solid_volume_m3: f64, depth: usize) -> f64 {
        let content = match content(s) {
            Ok(content) => content,
            Err(message) => {
                self.err(path, message);
                return 0.0;
            }
        };
        if let Some(r) = s.sample_rate_hz
            && !(r.is_finite() && r > 0.0 && r <= self.rig.control_rate_hz)
        {
            self.err(
                format!("{path}.sample_rate_hz"),
                format!(
                    "= {r} Hz must be in (0, {}] Hz, the control rate",
                    self.rig.control_rate_hz
                ),
            );
        }
        self.until(&format!("{path}.until"), &s.until, solid_volume_m3);
        let action = match content {
            Content::Repeat(r) => return self.repeat(path, r, solid_volume_m3, depth),
            Content::Action(action) => action,
        };
        self.until_position_in_box(path, &action, &s.until);
        let natural = match &action {
            Action::NewSpecimen(n) => self.new_specimen(path, n),
            Action::Approach(a) => self.approach(&format!("{path}.approach"), a),
            Action::Move(m) => self.move_to(&format!("{path}.move"), m),
            Action::Compact(c) => self.compact(&format!("{path}.compact"), c, &s.until),
            Action::Hold(h) => self.hold(&format!("{path}.hold"), h),
            Action::Unload(u) => self.unload(&format!("{path}.unload"), u),
            Action::Path(p) => self.path(&format!("{path}.path"), p),
        };
        match s.until.time_s {
            Some(t) if t.is_finite() && t > 0.0 => natural.min(t),
            _ => natural,
        }
    }

    /// A repeat: its body checked from where the plates are, and again (if it runs more than
    /// once) from where any pass may start; returns the longest duration of all passes.
    pub(super) fn repeat(
        &mut self,
        path: &str,
        r: &Repeat,
        solid_volume_m3: f64,
        depth: usize,
    ) -> f64 {
        if depth >= MAX_REPEAT_DEPTH {
            self.err(
                format!("{path}.repeat"),
                format!("nests deeper than {MAX_REPEAT_DEPTH} levels"),
            );
            return 0.0;
        }
        if r.times == 0 {
            self.err(format!("{path}.repeat.times"), "= 0 must be at least 1");
        }
        if r.steps.is_empty() {
            self.err(format!("{path}.repeat.steps"), "is empty");
        }
        let body = format!("{path}.repeat.steps");
        let entry = self.plates;
        let before = self.errors.len();
        let first = self.steps(&body, &r.steps, solid_volume_m3, depth + 1);
        let mut total = first;
        if r.times > 1 {
            self.plates = entry.widened_by(&self.plates);
            let known = self.errors.len();
            let later = self.steps(&body, &r.steps, solid_volume_m3, depth + 1);
            // A problem of the first pass is reported once, not again for the later ones
            // (only this body's own errors can come again: their paths are under it).
            let mut seen: std::collections::HashSet<String> = self.errors[before..known]
                .iter()
                .map(|e| e.path.clone())
                .collect();
            let mut kept = self.errors.split_off(known);
            kept.retain(|e| seen.insert(e.path.clone()));
            self.errors.extend(kept);
            total += later * f64::from(r.times - 1);
        }
        if total > MAX_RUN_TIME_S && !self.time_reported {
            self.time_reported = true;
            if first <= MAX_RUN_TIME_S {
                self.err(
                    format!("{path}.repeat.times"),
                    format!(
                        "= {} passes of up to {} each may last {}, longer than {}",
                        r.times,
                        describe_s(first),
                        describe_s(total),
                        limit_text()
                    ),
                );
            } else {
                self.err(
                    body,
                    format!(
                        "may last up to {} in one pass, longer than {}",
                        describe_s(first),
                        limit_text()
                    ),
                );
            }
        }
        total
    }
}
