//! Steps that drive an axis under stress or at a rate: `compact` (constant velocity or strain
//! rate, a stress ramp, stress levels each held until settled) and `unload`.

use super::axis_control::AxisControl;
use super::observation::{Observation, axis_index};
use super::steps::{StepNow, StepOutput, StepPhase, StepProgress};
use super::{ExecEvent, Executor};
use crate::spec::{Compact, Drive, Settle, Unload};

impl Executor {
    /// Compaction of one axis as its drive says; the other axis held as the step says.
    pub(super) fn compact_step(
        &self,
        c: &Compact,
        progress: &mut StepProgress,
        now: &StepNow,
    ) -> StepOutput {
        let o = now.obs;
        let k = axis_index(c.axis);
        let mut out = StepOutput::control([AxisControl::Position, AxisControl::Position]);
        out.control[1 - k] = AxisControl::hold(&c.other_axis);
        match &c.drive {
            Drive::Velocity { speed_m_per_s } => {
                out.control[k] = AxisControl::Rate {
                    dl_dt_m_per_s: -speed_m_per_s,
                    sides: c.sides,
                }
            }
            Drive::StrainRate { rate_per_s } => {
                out.control[k] = AxisControl::Rate {
                    dl_dt_m_per_s: -rate_per_s * o.length_m[k],
                    sides: c.sides,
                }
            }
            Drive::StressRamp {
                rate_pa_per_s,
                target_stress_pa,
            } => {
                let s0 = progress.start.stress_pa[k];
                let dir = if *target_stress_pa >= s0 { 1.0 } else { -1.0 };
                let ramp = s0 + dir * rate_pa_per_s * now.elapsed_s;
                let ramp_done = (ramp - target_stress_pa) * dir >= 0.0;
                let target = if ramp_done { *target_stress_pa } else { ramp };
                out.control[k] = AxisControl::Stress {
                    target_pa: target,
                    sides: c.sides,
                };
                if ramp_done && self.settled(&mut progress.phase, o, k, *target_stress_pa) {
                    out.done = Some(format!("stress ramp reached {target_stress_pa} Pa"));
                }
            }
            Drive::StressSteps { levels_pa, settle } => {
                stress_levels(levels_pa, settle, c, progress, o, &mut out);
            }
        }
        out
    }

    /// The stress lowered at the rate to the level, then settled there.
    pub(super) fn unload_step(
        &self,
        u: &Unload,
        progress: &mut StepProgress,
        now: &StepNow,
    ) -> StepOutput {
        let o = now.obs;
        let k = axis_index(u.axis);
        let mut out = StepOutput::control([AxisControl::Position, AxisControl::Position]);
        out.control[1 - k] = AxisControl::hold(&u.other_axis);
        let s0 = progress.start.stress_pa[k];
        let ramp = (s0 - u.rate_pa_per_s * now.elapsed_s).max(u.to_stress_pa);
        out.control[k] = AxisControl::Unload {
            target_pa: ramp,
            sides: u.sides,
        };
        // One-sided: an unload never closes the box to bring a stress that fell below its
        // level back up (a cell whose zero drifted reads a little negative once the powder is
        // unloaded), so at or below the level it has unloaded.
        if ramp <= u.to_stress_pa
            && self.settled_within(&mut progress.phase, o, k, u.to_stress_pa, true)
        {
            out.done = Some(format!("unloaded to {} Pa", u.to_stress_pa));
        }
        out
    }

    /// Whether the stress of axis `k` has stayed within max(2 %, 50 Pa) of the target for
    /// [`super::ExecutorConfig::ramp_settle_s`].
    fn settled(&self, phase: &mut StepPhase, o: &Observation, k: usize, target: f64) -> bool {
        self.settled_within(phase, o, k, target, false)
    }

    /// [`Self::settled`], where `or_below` counts any stress under the band as in it.
    fn settled_within(
        &self,
        phase: &mut StepPhase,
        o: &Observation,
        k: usize,
        target: f64,
        or_below: bool,
    ) -> bool {
        let band = (target.abs() * 0.02).max(50.0);
        if let StepPhase::Settle { in_band_since_s } = phase {
            let error = o.stress_pa[k] - target;
            if error.abs() <= band || (or_below && error < 0.0) {
                let since = *in_band_since_s.get_or_insert(o.time_s);
                return o.time_s - since >= self.cfg.ramp_settle_s;
            }
            *in_band_since_s = None;
        }
        false
    }
}

/// Stress levels in turn, each held until it settles (or its wait runs out, with a warning)
/// and then for its hold time.
fn stress_levels(
    levels_pa: &[f64],
    settle: &Settle,
    c: &Compact,
    progress: &mut StepProgress,
    o: &Observation,
    out: &mut StepOutput,
) {
    let k = axis_index(c.axis);
    let StepPhase::Level {
        level: i,
        level_since_s,
        in_band_since_s,
        settled_at_s,
    } = &mut progress.phase
    else {
        return;
    };
    let level = levels_pa[*i];
    out.control[k] = AxisControl::Stress {
        target_pa: level,
        sides: c.sides,
    };
    let band = level.abs() * settle.tolerance_pct / 100.0;
    let in_band = (o.stress_pa[k] - level).abs() <= band;
    if settled_at_s.is_none() {
        if in_band {
            let since = *in_band_since_s.get_or_insert(o.time_s);
            if o.time_s - since >= settle.within_s {
                *settled_at_s = Some(o.time_s);
            }
        } else {
            *in_band_since_s = None;
        }
    }
    let timed_out = o.time_s - *level_since_s >= settle.max_wait_s;
    let advance = match settled_at_s {
        Some(at) => o.time_s - *at >= settle.hold_s,
        None => timed_out,
    };
    if timed_out && settled_at_s.is_none() {
        out.warnings.push(ExecEvent::Warning {
            time_s: o.time_s,
            message: format!(
                "stress level {level} Pa did not settle within {} s (σ = {:.0} Pa); going on",
                settle.max_wait_s, o.stress_pa[k]
            ),
        });
    }
    if advance {
        if *i + 1 < levels_pa.len() {
            *i += 1;
            *level_since_s = o.time_s;
            *in_band_since_s = None;
            *settled_at_s = None;
        } else {
            out.done = Some(format!("all {} stress levels done", levels_pa.len()));
        }
    }
}
