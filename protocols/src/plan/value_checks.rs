//! The value checks of validation: each number against its own range and the rig's limits
//! (stresses against the load cells, speeds and positions against the plates, strains against
//! the box), and a step's stop conditions.

use biax_rig::{BoxAxis, PlateId};

use super::{Checker, RigContext, ValidationError, axis_name};
use crate::spec::{AxisHold, Sides, StopConditions};

impl Checker<'_> {
    pub(super) fn err(&mut self, path: impl Into<String>, message: impl Into<String>) {
        self.errors.push(ValidationError {
            path: path.into(),
            message: message.into(),
        });
    }

    pub(super) fn positive(&mut self, path: &str, v: f64, unit: &str) -> bool {
        if v.is_finite() && v > 0.0 {
            true
        } else {
            self.err(
                path,
                format!("= {v} {unit} must be a finite number greater than zero"),
            );
            false
        }
    }

    pub(super) fn non_negative(&mut self, path: &str, v: f64, unit: &str) -> bool {
        if v.is_finite() && v >= 0.0 {
            true
        } else {
            self.err(path, format!("= {v} {unit} must be a finite number ≥ 0"));
            false
        }
    }

    pub(super) fn stress(&mut self, path: &str, v: f64, axis: BoxAxis) {
        if !self.non_negative(path, v, "Pa") {
            return;
        }
        let max = self.rig.max_stress(axis);
        if v > max {
            let cell = match axis {
                BoxAxis::X => "lc2",
                BoxAxis::Y => "lc3",
            };
            self.err(
                path,
                format!(
                    "= {v:.3e} Pa exceeds the {} load cell range {max:.3e} Pa ({cell} force range over the largest plate area)",
                    axis_name(axis)
                ),
            );
        }
    }

    pub(super) fn speed(&mut self, path: &str, v: f64, plate: PlateId) {
        if !self.positive(path, v, "m/s") {
            return;
        }
        let max = self.rig.max_plate_speed(plate);
        if v > max * (1.0 + 1e-9) {
            self.err(
                path,
                format!(
                    "= {v} m/s exceeds plate {plate}'s speed limit {max} m/s (plates.{}.max_speed_m_per_s)",
                    plate.key()
                ),
            );
        }
    }

    pub(super) fn position(&mut self, path: &str, v: f64, plate: PlateId) {
        let lim = self.rig.limits.plate(plate);
        if !v.is_finite() || v < lim.travel_min_m || v > lim.travel_max_m {
            self.err(
                path,
                format!(
                    "= {v} m is outside plate {plate}'s travel [{}, {}] m",
                    lim.travel_min_m, lim.travel_max_m
                ),
            );
        }
    }

    pub(super) fn strain(&mut self, path: &str, eps: f64, axis: BoxAxis) {
        // From the home box, the reachable true strains are ln(L_home/L_max)..ln(L_home/L_min).
        let [a, b] = RigContext::axis_plates(axis);
        let l_home = self.rig.home_positions_m[b.index()] - self.rig.home_positions_m[a.index()];
        let lo = (l_home / self.rig.limits.max_opposite_distance_m).ln();
        let hi = (l_home / self.rig.limits.min_opposite_distance_m).ln();
        if !eps.is_finite() || eps < lo - 1e-12 || eps > hi + 1e-12 {
            self.err(
                path,
                format!(
                    "= {eps} is outside the strains the box can reach along {} from home, [{lo:.4}, {hi:.4}]",
                    axis_name(axis)
                ),
            );
        }
    }

    pub(super) fn axis_hold(&mut self, path: &str, h: &AxisHold, axis: BoxAxis) {
        if let AxisHold::Stress { stress_pa } = h {
            self.stress(&format!("{path}.stress_pa"), *stress_pa, axis);
        }
    }

    pub(super) fn sides(&mut self, path: &str, sides: &Sides, axis: BoxAxis) {
        if let Sides::OneSided { plate } = sides
            && plate.axis() != axis
        {
            self.err(
                format!("{path}.plate"),
                format!("= {plate} does not move the {} axis", axis_name(axis)),
            );
        }
    }

    pub(super) fn until(&mut self, path: &str, u: &StopConditions, solid_volume_m3: f64) {
        let axis = u.axis.unwrap_or(BoxAxis::X);
        if let Some(s) = u.stress_pa {
            self.stress(&format!("{path}.stress_pa"), s, axis);
        }
        if let Some(e) = u.strain {
            self.strain(&format!("{path}.strain"), e, axis);
        }
        if let Some(p) = u.position_m {
            self.position(&format!("{path}.position_m.value_m"), p.value_m, p.plate);
        }
        if let Some(t) = u.time_s
            && self.positive(&format!("{path}.time_s"), t, "s")
        {
            self.not_too_long(&format!("{path}.time_s"), t);
        }
        if let Some(d) = u.peak_drop_pct
            && !(d.is_finite() && d > 0.0 && d < 100.0)
        {
            self.err(
                format!("{path}.peak_drop_pct"),
                format!("= {d} % must be between 0 and 100"),
            );
        }
        if let Some(e) = u.void_ratio {
            let l = &self.rig.limits;
            let v_min = l.min_opposite_distance_m.powi(2) * self.rig.lz_m;
            let v_max = l.max_opposite_distance_m.powi(2) * self.rig.lz_m;
            if solid_volume_m3 > 0.0 {
                let e_min = v_min / solid_volume_m3 - 1.0;
                let e_max = v_max / solid_volume_m3 - 1.0;
                if !e.is_finite() || e < e_min || e > e_max {
                    self.err(
                        format!("{path}.void_ratio"),
                        format!(
                            "= {e} cannot be reached with this specimen: the box gives void ratios from {e_min:.3} (70 mm × 70 mm) to {e_max:.3}"
                        ),
                    );
                }
            }
        }
    }
}
