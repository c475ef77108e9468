//! The checks of each kind of step ([`super::Action`]): its fields against the rig, its
//! targets against the box, and where it may leave the plates. Each returns the longest time
//! the step may last (s).

use biax_rig::{BoxAxis, LoadCellId, PlateId};

use super::{Checker, axis_name, new_specimen_speed, other};
use crate::reach::{Plates, Span};
use crate::spec::{
    Approach, AxisTarget, Compact, Drive, Hold, MoveTo, NewSpecimen, Path, PathPoint,
    StopConditions, Unload,
};

impl Checker<'_> {
    /// An approach: its plates each once, its speed, when it stops (contact or positions).
    pub(super) fn approach(&mut self, path: &str, a: &Approach) -> f64 {
        if a.plates.is_empty() {
            self.err(
                format!("{path}.plates"),
                "is empty: name the plates that approach",
            );
        }
        if a.plates.len() > PlateId::ALL.len() {
            // Checked first: the checks below compare every plate with every other.
            self.err(
                format!("{path}.plates"),
                format!(
                    "lists {} plates: at most {}, each plate once",
                    a.plates.len(),
                    PlateId::ALL.len()
                ),
            );
            return 0.0;
        }
        for (i, p) in a.plates.iter().enumerate() {
            if a.plates[..i].contains(p) {
                self.err(
                    format!("{path}.plates[{i}]"),
                    format!("= {p} is listed twice"),
                );
            }
            self.speed(&format!("{path}.speed_m_per_s"), a.speed_m_per_s, *p);
        }
        match (&a.contact_force_n, &a.positions_m) {
            (None, None) => self.err(
                path,
                "needs contact_force_n or positions_m: when should the plates stop?",
            ),
            (Some(f), _) => {
                if self.positive(&format!("{path}.contact_force_n"), *f, "N") {
                    for p in &a.plates {
                        let cell = match p.axis() {
                            BoxAxis::X => LoadCellId::Lc2,
                            BoxAxis::Y => LoadCellId::Lc3,
                        };
                        let max = self.rig.limits.load_cells[cell.index()].max_normal_force_n;
                        if *f > max {
                            self.err(
                                format!("{path}.contact_force_n"),
                                format!("= {f} N exceeds load cell {cell}'s range {max} N"),
                            );
                        }
                    }
                }
            }
            (None, Some(_)) => {}
        }
        if let Some(pos) = &a.positions_m {
            for (p, v) in pos {
                if !a.plates.contains(p) {
                    self.err(
                        format!("{path}.positions_m.{}", p.key()),
                        format!("plate {p} is not in plates"),
                    );
                }
                self.position(&format!("{path}.positions_m.{}", p.key()), *v, *p);
            }
            self.targets_in_box(path, pos);
        }
        let targets: Vec<(PlateId, Option<f64>)> = a
            .plates
            .iter()
            .map(|p| (*p, a.positions_m.as_ref().and_then(|m| m.get(p)).copied()))
            .collect();
        let mut t = 0.0;
        if a.speed_m_per_s.is_finite() && a.speed_m_per_s > 0.0 {
            t = self.travel_time(&targets, a.speed_m_per_s);
            t = self.bounded(&format!("{path}.speed_m_per_s"), t, "the approach");
        }
        for (p, target) in targets {
            match target {
                // Contact may stop the plate anywhere on the way.
                Some(v) if a.contact_force_n.is_some() => {
                    let at = self.plates.at(p);
                    self.plates.set(
                        p,
                        Span {
                            lo: at.lo.min(v),
                            hi: at.hi.max(v),
                        },
                    );
                }
                Some(v) => self.plates.set(p, Span::exact(v)),
                None => self.plates.close(p),
            }
        }
        t
    }

    /// A fresh specimen: first step only (it empties and refills the box, which makes no sense
    /// in the middle of a test); the plates end exactly at home, from wherever they were.
    pub(super) fn new_specimen(&mut self, path: &str, n: &NewSpecimen) -> f64 {
        if path != "steps[0]" {
            self.err(
                format!("{path}.new_specimen"),
                "is only allowed as the protocol's first step (steps[0]): a fresh specimen starts a test",
            );
        }
        let speed = match n.speed_m_per_s {
            Some(v) => {
                let field = format!("{path}.new_specimen.speed_m_per_s");
                let max = new_specimen_speed(self.rig);
                if self.positive(&field, v, "m/s") && v > max * (1.0 + 1e-9) {
                    self.err(
                        field,
                        format!("= {v} m/s exceeds the slowest plate's speed limit {max} m/s: all four plates move home at this speed"),
                    );
                }
                v
            }
            None => new_specimen_speed(self.rig),
        };
        // From anywhere in the travel: the longest way home.
        let mut t: f64 = 0.0;
        if speed.is_finite() && speed > 0.0 {
            for p in PlateId::ALL {
                let lim = self.rig.limits.plate(p);
                let home = self.rig.home_positions_m[p.index()];
                let far = (home - lim.travel_min_m)
                    .abs()
                    .max((lim.travel_max_m - home).abs());
                t = t.max(far / speed);
            }
        }
        self.plates = Plates::home(self.rig);
        t
    }

    /// A move: its targets within the travel and the box, its speed within every plate's.
    pub(super) fn move_to(&mut self, path: &str, m: &MoveTo) -> f64 {
        if m.positions_m.is_empty() {
            self.err(
                format!("{path}.positions_m"),
                "is empty: name at least one plate and its target",
            );
        }
        for (p, v) in &m.positions_m {
            self.position(&format!("{path}.positions_m.{}", p.key()), *v, *p);
            self.speed(&format!("{path}.speed_m_per_s"), m.speed_m_per_s, *p);
        }
        self.targets_in_box(path, &m.positions_m);
        let mut t = 0.0;
        if m.speed_m_per_s.is_finite() && m.speed_m_per_s > 0.0 {
            let targets: Vec<(PlateId, Option<f64>)> =
                m.positions_m.iter().map(|(p, v)| (*p, Some(*v))).collect();
            t = self.travel_time(&targets, m.speed_m_per_s);
            t = self.bounded(&format!("{path}.speed_m_per_s"), t, "the move");
        }
        for (p, v) in &m.positions_m {
            self.plates.set(*p, Span::exact(*v));
        }
        t
    }

    /// A compaction: its drive within the rig's speeds and load cells, a stop for a constant
    /// rate, and the other axis's hold.
    pub(super) fn compact(&mut self, path: &str, c: &Compact, until: &StopConditions) -> f64 {
        self.sides(&format!("{path}.sides"), &c.sides, c.axis);
        self.axis_hold(&format!("{path}.other_axis"), &c.other_axis, other(c.axis));
        let dpath = format!("{path}.drive");
        let max_closing = self.rig.max_closing_speed(c.axis, c.sides);
        match &c.drive {
            Drive::Velocity { speed_m_per_s } => {
                if self.positive(&format!("{dpath}.speed_m_per_s"), *speed_m_per_s, "m/s")
                    && *speed_m_per_s > max_closing * (1.0 + 1e-9)
                {
                    self.err(
                        format!("{dpath}.speed_m_per_s"),
                        format!("= {speed_m_per_s} m/s exceeds the closing speed the plates allow, {max_closing} m/s"),
                    );
                }
            }
            Drive::StrainRate { rate_per_s } => {
                let lmax = self.rig.limits.max_opposite_distance_m;
                if self.positive(&format!("{dpath}.rate_per_s"), *rate_per_s, "1/s")
                    && rate_per_s * lmax > max_closing * (1.0 + 1e-9)
                {
                    self.err(
                        format!("{dpath}.rate_per_s"),
                        format!(
                            "= {rate_per_s} 1/s needs {:.4} mm/s at L = {:.0} mm, more than the plates allow ({:.4} mm/s)",
                            rate_per_s * lmax * 1e3,
                            lmax * 1e3,
                            max_closing * 1e3
                        ),
                    );
                }
            }
            Drive::StressRamp {
                rate_pa_per_s,
                target_stress_pa,
            } => {
                self.positive(&format!("{dpath}.rate_pa_per_s"), *rate_pa_per_s, "Pa/s");
                self.stress(
                    &format!("{dpath}.target_stress_pa"),
                    *target_stress_pa,
                    c.axis,
                );
            }
            Drive::StressSteps { levels_pa, settle } => {
                if levels_pa.is_empty() {
                    self.err(format!("{dpath}.levels_pa"), "is empty");
                }
                for (i, l) in levels_pa.iter().enumerate() {
                    self.stress(&format!("{dpath}.levels_pa[{i}]"), *l, c.axis);
                }
                let sp = format!("{dpath}.settle");
                if !(settle.tolerance_pct.is_finite()
                    && settle.tolerance_pct > 0.0
                    && settle.tolerance_pct < 50.0)
                {
                    self.err(
                        format!("{sp}.tolerance_pct"),
                        format!("= {} % must be in (0, 50)", settle.tolerance_pct),
                    );
                }
                self.non_negative(&format!("{sp}.within_s"), settle.within_s, "s");
                self.non_negative(&format!("{sp}.hold_s"), settle.hold_s, "s");
                self.positive(&format!("{sp}.max_wait_s"), settle.max_wait_s, "s");
                self.not_too_long(&format!("{sp}.within_s"), settle.within_s);
                self.not_too_long(&format!("{sp}.hold_s"), settle.hold_s);
                self.not_too_long(&format!("{sp}.max_wait_s"), settle.max_wait_s);
            }
        }
        if matches!(c.drive, Drive::Velocity { .. } | Drive::StrainRate { .. }) && until.is_empty()
        {
            self.err(
                format!("{path}.drive"),
                "at a constant rate needs a stop condition in `until` (stress_pa, strain, position_m, void_ratio or time_s), or it runs into the rig's limits",
            );
        }
        let natural = self.compact_time(path, c, until);
        self.held_plates(other(c.axis), &c.other_axis);
        let closing_only = matches!(c.drive, Drive::Velocity { .. } | Drive::StrainRate { .. });
        self.drive_plates(c.axis, c.sides, closing_only);
        natural
    }

    /// A hold: its duration, and each axis's stress within its load cell.
    pub(super) fn hold(&mut self, path: &str, h: &Hold) -> f64 {
        let ok = self.positive(&format!("{path}.duration_s"), h.duration_s, "s");
        self.not_too_long(&format!("{path}.duration_s"), h.duration_s);
        self.axis_hold(&format!("{path}.x"), &h.x, BoxAxis::X);
        self.axis_hold(&format!("{path}.y"), &h.y, BoxAxis::Y);
        self.held_plates(BoxAxis::X, &h.x);
        self.held_plates(BoxAxis::Y, &h.y);
        if ok { h.duration_s } else { 0.0 }
    }

    /// An unload: its rate and final stress, timed from the largest stress the cell measures.
    pub(super) fn unload(&mut self, path: &str, u: &Unload) -> f64 {
        self.sides(&format!("{path}.sides"), &u.sides, u.axis);
        let rate_ok = self.positive(&format!("{path}.rate_pa_per_s"), u.rate_pa_per_s, "Pa/s");
        self.stress(&format!("{path}.to_stress_pa"), u.to_stress_pa, u.axis);
        self.axis_hold(&format!("{path}.other_axis"), &u.other_axis, other(u.axis));
        let mut t = 0.0;
        if rate_ok && u.to_stress_pa.is_finite() {
            // From at most the largest stress the load cell measures.
            t = (self.rig.max_stress(u.axis) - u.to_stress_pa).max(0.0) / u.rate_pa_per_s;
            t = self.bounded(&format!("{path}.rate_pa_per_s"), t, "the unload");
        }
        self.held_plates(other(u.axis), &u.other_axis);
        self.drive_plates(u.axis, u.sides, false);
        t
    }

    /// A path: points in increasing time from 0, one control mode per axis, strains the box
    /// allows from where the step starts.
    pub(super) fn path(&mut self, path: &str, p: &Path) -> f64 {
        if p.points.len() < 2 {
            self.err(
                format!("{path}.points"),
                format!("has {} point(s): a path needs at least 2", p.points.len()),
            );
            return 0.0;
        }
        if p.points[0].time_s != 0.0 {
            self.err(
                format!("{path}.points[0].time_s"),
                format!("= {} s must be 0 (the step's start)", p.points[0].time_s),
            );
        }
        for (i, w) in p.points.windows(2).enumerate() {
            if !(w[1].time_s.is_finite() && w[1].time_s > w[0].time_s) {
                self.err(
                    format!("{path}.points[{}].time_s", i + 1),
                    format!(
                        "= {} s must be later than the point before ({} s)",
                        w[1].time_s, w[0].time_s
                    ),
                );
            }
        }
        for (axis, get) in [
            (
                BoxAxis::X,
                (|pt: &PathPoint| pt.x) as fn(&PathPoint) -> AxisTarget,
            ),
            (BoxAxis::Y, |pt: &PathPoint| pt.y),
        ] {
            let first_is_stress = matches!(get(&p.points[0]), AxisTarget::StressPa(_));
            for (i, pt) in p.points.iter().enumerate() {
                let k = format!("{path}.points[{i}].{}", axis_name(axis));
                match get(pt) {
                    AxisTarget::StressPa(s) => {
                        if !first_is_stress {
                            self.err(&k, "switches from strain to stress control: one control mode per axis within a path");
                        }
                        self.stress(&format!("{k}.stress_pa"), s, axis);
                    }
                    AxisTarget::Strain(e) => {
                        if first_is_stress {
                            self.err(&k, "switches from stress to strain control: one control mode per axis within a path");
                        }
                        let l = &self.rig.limits;
                        let max = (l.max_opposite_distance_m / l.min_opposite_distance_m).ln();
                        if !(e.is_finite() && e.abs() <= max) {
                            self.err(
                                format!("{k}.strain"),
                                format!(
                                    "= {e} is beyond the largest strain the box allows, ±{max:.4}"
                                ),
                            );
                        } else {
                            self.strain_in_box(&format!("{k}.strain"), e, axis);
                        }
                    }
                }
            }
        }
        let last = p.points.len() - 1;
        let end_s = p.points[last].time_s;
        self.not_too_long(&format!("{path}.points[{last}].time_s"), end_s);
        // Both axes follow their targets (strain symmetrically, stress closed loop).
        for plate in PlateId::ALL {
            self.plates.free(plate);
        }
        if end_s.is_finite() && end_s > 0.0 {
            end_s
        } else {
            0.0
        }
    }
}
