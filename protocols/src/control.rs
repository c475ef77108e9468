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
        let g = &self.gains;
        let scale = target_pa.abs().max(g.stress_floor_pa);
        let e = (target_pa - measured_pa) / scale;
        let d = match self.last_error {
            Some(prev) if dt_s > 0.0 => (e - prev) / dt_s,
            _ => 0.0,
        };
        self.last_error = Some(e);
        let limit = g.max_strain_rate_per_s.min(max_rate_per_s).max(0.0);
        let unclamped = g.kp_per_s * e + g.ki_per_s2 * (self.integral + e * dt_s) + g.kd * d;
        // Conditional integration: the integral grows only while the output is not pushed
        // against its limit in the same direction (no wind-up while saturated).
        let saturated = unclamped.abs() > limit && unclamped.signum() == e.signum();
        if !saturated && dt_s > 0.0 {
            self.integral += e * dt_s;
        }
        let out = g.kp_per_s * e + g.ki_per_s2 * self.integral + g.kd * d;
        out.clamp(-limit, limit)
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
    fn crossing_works_both_ways() {
        assert!(crossed(0.0, 5.0, 5.0));
        assert!(!crossed(0.0, 4.9, 5.0));
        assert!(crossed(10.0, 4.9, 5.0));
        assert!(!crossed(10.0, 5.1, 5.0));
    }
}
