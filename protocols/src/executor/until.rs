//! A step's stop conditions (`until`): which one is met this tick, if any, in the step's
//! direction on the condition's axis.

use biax_rig::BoxAxis;

use super::Executor;
use super::observation::{Observation, axis_index};
use super::steps::StepProgress;
use crate::control::crossed;
use crate::plan::{Action, axis_name};
use crate::spec::{Drive, StopConditions};

/// The axis a step drives (`compact`, `unload`), which its conditions refer to by default.
pub(super) fn main_axis(action: &Action) -> Option<BoxAxis> {
    match action {
        Action::Compact(c) => Some(c.axis),
        Action::Unload(u) => Some(u.axis),
        _ => None,
    }
}

/// +1 when the step loads its axis (stress and strain rise, void ratio falls), −1 when it
/// unloads, None when it has no direction (holds, paths, stress steps, moves).
pub(super) fn loading_direction(
    action: &Action,
    progress: &StepProgress,
) -> Option<(BoxAxis, f64)> {
    match action {
        Action::Compact(c) => {
            let k = axis_index(c.axis);
            match &c.drive {
                Drive::Velocity { .. } | Drive::StrainRate { .. } => Some((c.axis, 1.0)),
                Drive::StressRamp {
                    target_stress_pa, ..
                } => Some((
                    c.axis,
                    (target_stress_pa - progress.start.stress_pa[k]).signum(),
                )),
                Drive::StressSteps { .. } => None,
            }
        }
        Action::Unload(u) => Some((u.axis, -1.0)),
        Action::Approach(a) if a.positions_m.is_none() => a.plates.first().map(|p| (p.axis(), 1.0)),
        _ => None,
    }
}

impl Executor {
    /// Why the step ends by one of its conditions this tick, if it does.
    pub(super) fn until_met(
        &self,
        progress: &StepProgress,
        o: &Observation,
        elapsed_s: f64,
        action: &Action,
        u: &StopConditions,
    ) -> Option<String> {
        let axis = u.axis.or(main_axis(action)).unwrap_or(BoxAxis::X);
        let k = axis_index(axis);
        let name = axis_name(axis);
        let start = &progress.start;
        // The step's direction on this axis: a value already beyond the target that way is met
        // (a run that starts above its `until` stress stops at once instead of compacting on).
        let dir = loading_direction(action, progress)
            .filter(|(a, d)| *a == axis && *d != 0.0)
            .map(|(_, d)| d);
        let met = |start: f64, now: f64, target: f64, sign: f64| match dir {
            Some(d) => d * sign * (now - target) >= 0.0,
            None => crossed(start, now, target),
        };
        let already = |start: f64, target: f64, sign: f64| {
            dir.is_some_and(|d| d * sign * (start - target) >= 0.0)
        };
        if let Some(t) = u.time_s
            && elapsed_s >= t
        {
            return Some(format!("time {t} s elapsed"));
        }
        if let Some(s) = u.stress_pa
            && met(start.stress_pa[k], o.stress_pa[k], s, 1.0)
        {
            let note = if already(start.stress_pa[k], s, 1.0) {
                format!(
                    " (already {:.0} Pa when the step started)",
                    start.stress_pa[k]
                )
            } else {
                String::new()
            };
            return Some(format!(
                "σ{name} reached {s} Pa ({:.0} Pa){note}",
                o.stress_pa[k]
            ));
        }
        if let Some(e) = u.strain
            && met(start.strain[k], o.strain[k], e, 1.0)
        {
            return Some(format!("ε{name} reached {e} ({:.5})", o.strain[k]));
        }
        if let Some(p) = u.position_m {
            let i = p.plate.index();
            if crossed(start.position_m[i], o.position_m[i], p.value_m) {
                return Some(format!("plate {} reached {} m", p.plate, p.value_m));
            }
        }
        if let Some(e) = u.void_ratio
            && o.void_ratio.is_finite()
            && met(start.void_ratio, o.void_ratio, e, -1.0)
        {
            return Some(format!("void ratio reached {e} ({:.4})", o.void_ratio));
        }
        if let Some(d) = u.peak_drop_pct {
            let peak = progress.peak_stress_pa[k];
            if peak > 0.0 && o.stress_pa[k] < peak * (1.0 - d / 100.0) {
                return Some(format!(
                    "σ{name} dropped {d} % below its peak {peak:.0} Pa ({:.0} Pa)",
                    o.stress_pa[k]
                ));
            }
        }
        None
    }
}
