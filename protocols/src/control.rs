//! Closed-loop stress control and stop conditions.

use biax_rig::description::StressPid;

/// A PID controller on the relative stress error, with anti-windup and output limits. Output:
/// compressive true strain rate (1/s); positive closes the box.
#[derive(Debug, Clone, PartialEq)]
pub struct StressPidController {
    gains: StressPid,
    integral: f64,
    last_error: Option<f64>,
}

impl StressPidController {
    /// A controller with zero history.
    pub fn new(gains: StressPid) -> Self {
        StressPidController {
            gains,
            integral: 0.0,
            last_error: None,
        }
    }

    /// Forget the history (a new target regime).
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.last_error = None;
    }

    /// One update: the strain rate to command for a target and a measured stress, over `dt_s`,
    /// clamped to `max_rate_per_s` (the smaller of the gains' limit and what the plates allow).
    pub fn update(
        &mut self,
        target_pa: f64,
        measured_pa: f64,
        dt_s: f64,
        max_rate_per_s: f64,
    ) -> f64 {
        self.update_within(target_pa, measured_pa, dt_s, max_rate_per_s, true)
    }

    /// [`Self::update`], where `may_close` false keeps the output ≤ 0: the box may open or
    /// stay, never close (an unload). Held against that bound the controller does not wind up,
    /// so it opens again as soon as the stress is above the target.
    pub fn update_within(
        &mut self,
        target_pa: f64,
        measured_pa: f64,
        dt_s: f64,
        max_rate_per_s: f64,
        may_close: bool,
    ) -> f64 {
        let g = &self.gains;
        let scale = target_pa.abs().max(g.stress_floor_pa);
        let e = (target_pa - measured_pa) / scale;
        let d = match self.last_error {
            Some(prev) if dt_s > 0.0 => (e - prev) / dt_s,
            _ => 0.0,
        };
        self.last_error = Some(e);
        let limit = g.max_strain_rate_per_s.min(max_rate_per_s).max(0.0);
        let (lo, hi) = (-limit, if may_close { limit } else { 0.0 });
        let unclamped = g.kp_per_s * e + g.ki_per_s2 * (self.integral + e * dt_s) + g.kd * d;
        // Conditional integration: the integral grows only while the output is not pushed
        // against a bound in the same direction (no wind-up while saturated).
        let saturated = (unclamped > hi && e > 0.0) || (unclamped < lo && e < 0.0);
        if !saturated && dt_s > 0.0 {
            self.integral += e * dt_s;
        }
        let out = g.kp_per_s * e + g.ki_per_s2 * self.integral + g.kd * d;
        out.clamp(lo, hi)
    }
}

/// "Reached" for a quantity: crossed from its value at the step's start towards the target.
pub fn crossed(start: f64, current: f64, target: f64) -> bool {
    if start < target {
        current >= target
    } else {
        current <= target
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_is_clamped_and_does_not_wind_up() {
        let mut c = StressPidController::new(StressPid::default());
        // Far below target for a long time: saturated, no integral growth.
        for _ in 0..10_000 {
            let u = c.update(10_000.0, 0.0, 0.01, 0.01);
            assert!(u <= 0.01 + 1e-15);
        }
        // At target the output drops at once to near zero (no stored wind-up).
        let u = c.update(10_000.0, 10_000.0, 0.01, 0.01);
        assert!(u.abs() < 1e-3, "{u}");
    }

    #[test]
    fn a_controller_that_may_not_close_holds_and_does_not_wind_up() {
        let mut c = StressPidController::new(StressPid::default());
        // Below the target for a long time (the stress fell faster than the ramp): it waits.
        for _ in 0..10_000 {
            let u = c.update_within(10_000.0, 0.0, 0.01, 0.01, false);
            assert_eq!(u, 0.0);
        }
        // Above the target it opens at once (nothing stored from the wait).
        let u = c.update_within(10_000.0, 12_000.0, 0.01, 0.01, false);
        assert!(u < 0.0, "{u}");
    }

    #[test]
    fn crossing_works_both_ways() {
        assert!(crossed(0.0, 5.0, 5.0));
        assert!(!crossed(0.0, 4.9, 5.0));
        assert!(crossed(10.0, 4.9, 5.0));
        assert!(!crossed(10.0, 5.1, 5.0));
    }
}
