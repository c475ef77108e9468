//! Validation of a protocol against the rig it will run on, before anything moves. Every error
//! names the step, the field and the limit, e.g.
//! `steps[2].compact.drive.target_stress_pa = 2.5e6 Pa exceeds the x load cell range 4.2e5 Pa`.
//! Besides each value's own range: targets, stop positions and path strains are checked
//! against the box from where the plates may be ([`crate::reach`]), every step's duration
//! against the longest run ([`crate::run_time`]), and the expanded size is bounded before
//! anything is expanded ([`crate::cost`]).
//! A valid protocol becomes a [`Plan`]: its steps flattened (repeats expanded), each with the
//! path it came from.

use biax_rig::limits::Limits;
use biax_rig::{BoxAxis, LoadCellId, PlateId, ValidRig};

use crate::reach::{Plates, Span};
use crate::run_time::{MAX_RUN_TIME_S, describe_s, limit_text};
use crate::spec::{
    Approach, AxisHold, AxisTarget, Compact, Drive, Hold, MoveTo, Path, PrecompactionZ, Protocol,
    Sides, Step, StopConditions, Unload,
};

pub use crate::cost::{MAX_EXPANDED_POINTS, MAX_EXPANDED_STEPS};

mod box_checks;
mod time_checks;

/// Deepest nesting of `repeat` accepted.
pub const MAX_REPEAT_DEPTH: usize = 4;
/// Most errors one report lists: a document under the body limit can hold hundreds of
/// thousands of bad values, and a report of them all would cost more than the document.
pub const MAX_REPORTED_ERRORS: usize = 100;

/// One problem with a protocol.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ValidationError {
    /// Where: `steps[2].compact.drive.target_stress_pa`, `specimen.mass_kg`, ...
    pub path: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// Every problem found in a protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, serde::Serialize)]
pub struct ValidationErrors(pub Vec<ValidationError>);

impl ValidationErrors {
    /// A single error.
    pub fn one(path: String, message: String) -> Self {
        ValidationErrors(vec![ValidationError { path, message }])
    }
}

impl std::fmt::Display for ValidationErrors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{} {}", e.path, e.message)?;
        }
        Ok(())
    }
}

/// What validation needs to know of the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RigContext {
    /// The rig's limits.
    pub limits: Limits,
    /// Distance of the fixed bottom and top plates (m).
    pub lz_m: f64,
    /// Where the plates are when a run starts from home (m).
    pub home_positions_m: [f64; 4],
    /// Control loop rate (Hz).
    pub control_rate_hz: f64,
    /// Largest normal stress each axis's load cell can measure over the largest plate area
    /// (Pa), for x (LC2) and y (LC3); and z (LC1).
    pub max_stress_pa: [f64; 3],
    /// Gains of the stress controller.
    pub pid: biax_rig::description::StressPid,
}

impl RigContext {
    /// From a validated rig description.
    pub fn from_rig(rig: &ValidRig) -> Self {
        let limits = Limits::from_rig(rig);
        let lz = rig.lz_m();
        let lmax = limits.max_opposite_distance_m;
        let f = |c: LoadCellId| rig.load_cell(c).0.max_normal_force_n.value;
        RigContext {
            max_stress_pa: [
                f(LoadCellId::Lc2) / (lmax * lz),
                f(LoadCellId::Lc3) / (lmax * lz),
                f(LoadCellId::Lc1) / (lmax * lmax),
            ],
            lz_m: lz,
            home_positions_m: rig.home_positions_m(),
            control_rate_hz: rig.description.control.control_rate_hz,
            pid: rig.description.control.stress_pid,
            limits,
        }
    }

    fn max_stress(&self, axis: BoxAxis) -> f64 {
        match axis {
            BoxAxis::X => self.max_stress_pa[0],
            BoxAxis::Y => self.max_stress_pa[1],
        }
    }

    /// Fastest a single plate may move (m/s).
    pub fn max_plate_speed(&self, plate: PlateId) -> f64 {
        self.limits.plate(plate).max_speed_m_per_s
    }

    /// The two plates of an axis, negative side first.
    pub fn axis_plates(axis: BoxAxis) -> [PlateId; 2] {
        match axis {
            BoxAxis::X => [PlateId::XMinus, PlateId::XPlus],
            BoxAxis::Y => [PlateId::YMinus, PlateId::YPlus],
        }
    }

    /// Fastest the box length along an axis may close with these sides (m/s).
    pub fn max_closing_speed(&self, axis: BoxAxis, sides: Sides) -> f64 {
        let [a, b] = Self::axis_plates(axis);
        match sides {
            Sides::Symmetric => 2.0 * self.max_plate_speed(a).min(self.max_plate_speed(b)),
            Sides::OneSided { plate } => self.max_plate_speed(plate),
        }
    }
}

/// One step of a plan: a leaf step (never a `repeat`), with where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanStep {
    /// Its path in the protocol, e.g. `steps[3].repeat.steps[1]`.
    pub path: String,
    /// Its label, or a generated one (`compact x`).
    pub label: String,
    /// For steps inside repeats: which pass (1-based) of how many, innermost last.
    pub passes: Vec<(u32, u32)>,
    /// The step.
    pub step: Step,
}

/// A validated protocol, ready for the executor.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The protocol as posted.
    pub protocol: Protocol,
    /// Its steps in execution order, repeats expanded.
    pub steps: Vec<PlanStep>,
    /// Solid volume of the specimen, m / ρ_s (m³).
    pub solid_volume_m3: f64,
}

impl Plan {
    /// Whether the run makes its own specimen: its first step is `new_specimen`.
    pub fn fills_the_box(&self) -> bool {
        self.steps
            .first()
            .is_some_and(|s| s.step.new_specimen.is_some())
    }
}

struct Checker<'a> {
    rig: &'a RigContext,
    errors: Vec<ValidationError>,
    /// Where the plates may be when the step being checked starts.
    plates: Plates,
    /// Whether the run-time limit was already reported (once is enough).
    time_reported: bool,
}

impl Checker<'_> {
    fn err(&mut self, path: impl Into<String>, message: impl Into<String>) {
        self.errors.push(ValidationError {
            path: path.into(),
            message: message.into(),
        });
    }

    fn positive(&mut self, path: &str, v: f64, unit: &str) -> bool {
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

    fn non_negative(&mut self, path: &str, v: f64, unit: &str) -> bool {
        if v.is_finite() && v >= 0.0 {
            true
        } else {
            self.err(path, format!("= {v} {unit} must be a finite number ≥ 0"));
            false
        }
    }

    fn stress(&mut self, path: &str, v: f64, axis: BoxAxis) {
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

    fn speed(&mut self, path: &str, v: f64, plate: PlateId) {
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

    fn position(&mut self, path: &str, v: f64, plate: PlateId) {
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

    fn strain(&mut self, path: &str, eps: f64, axis: BoxAxis) {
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

    fn axis_hold(&mut self, path: &str, h: &AxisHold, axis: BoxAxis) {
        if let AxisHold::Stress { stress_pa } = h {
            self.stress(&format!("{path}.stress_pa"), *stress_pa, axis);
        }
    }

    fn sides(&mut self, path: &str, sides: &Sides, axis: BoxAxis) {
        if let Sides::OneSided { plate } = sides
            && plate.axis() != axis
        {
            self.err(
                format!("{path}.plate"),
                format!("= {plate} does not move the {} axis", axis_name(axis)),
            );
        }
    }

    fn until(&mut self, path: &str, u: &StopConditions, solid_volume_m3: f64) {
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

    /// Check steps in order, from where the plates may be; returns their longest duration (s).
    fn steps(&mut self, prefix: &str, steps: &[Step], solid_volume_m3: f64, depth: usize) -> f64 {
        let mut total = 0.0;
        for (i, st) in steps.iter().enumerate() {
            total += self.step(&format!("{prefix}[{i}]"), st, solid_volume_m3, depth);
        }
        total
    }

    /// Check one step and move [`Checker::plates`] on to where the step may leave them;
    /// returns the step's longest duration (s).
    fn step(&mut self, path: &str, s: &Step, solid_volume_m3: f64, depth: usize) -> f64 {
        let kinds = [
            ("new_specimen", s.new_specimen.is_some()),
            ("approach", s.approach.is_some()),
            ("move", s.move_to.is_some()),
            ("compact", s.compact.is_some()),
            ("hold", s.hold.is_some()),
            ("unload", s.unload.is_some()),
            ("path", s.path.is_some()),
            ("repeat", s.repeat.is_some()),
        ];
        let set: Vec<&str> = kinds.iter().filter(|k| k.1).map(|k| k.0).collect();
        if set.len() != 1 {
            self.err(
                path,
                format!(
                    "must have exactly one of new_specimen, approach, move, compact, hold, unload, path, repeat; found {}",
                    if set.is_empty() { "none".to_string() } else { set.join(", ") }
                ),
            );
            return 0.0;
        }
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
        if let Some(r) = &s.repeat {
            return self.repeat(path, r, solid_volume_m3, depth);
        }
        self.until_position_in_box(path, s);
        let natural = if let Some(n) = &s.new_specimen {
            self.new_specimen(path, n)
        } else if let Some(a) = &s.approach {
            self.approach(&format!("{path}.approach"), a)
        } else if let Some(m) = &s.move_to {
            self.move_to(&format!("{path}.move"), m)
        } else if let Some(c) = &s.compact {
            self.compact(&format!("{path}.compact"), c, &s.until)
        } else if let Some(h) = &s.hold {
            self.hold(&format!("{path}.hold"), h)
        } else if let Some(u) = &s.unload {
            self.unload(&format!("{path}.unload"), u)
        } else if let Some(p) = &s.path {
            self.path(&format!("{path}.path"), p)
        } else {
            0.0
        };
        match s.until.time_s {
            Some(t) if t.is_finite() && t > 0.0 => natural.min(t),
            _ => natural,
        }
    }

    /// A repeat: its body checked from where the plates are, and again (if it runs more than
    /// once) from where any pass may start; returns the longest duration of all passes.
    fn repeat(
        &mut self,
        path: &str,
        r: &crate::spec::Repeat,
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

    fn approach(&mut self, path: &str, a: &Approach) -> f64 {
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
    fn new_specimen(&mut self, path: &str, n: &crate::spec::NewSpecimen) -> f64 {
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

    fn move_to(&mut self, path: &str, m: &MoveTo) -> f64 {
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

    fn compact(&mut self, path: &str, c: &Compact, until: &StopConditions) -> f64 {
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

    fn hold(&mut self, path: &str, h: &Hold) -> f64 {
        let ok = self.positive(&format!("{path}.duration_s"), h.duration_s, "s");
        self.not_too_long(&format!("{path}.duration_s"), h.duration_s);
        self.axis_hold(&format!("{path}.x"), &h.x, BoxAxis::X);
        self.axis_hold(&format!("{path}.y"), &h.y, BoxAxis::Y);
        self.held_plates(BoxAxis::X, &h.x);
        self.held_plates(BoxAxis::Y, &h.y);
        if ok { h.duration_s } else { 0.0 }
    }

    fn unload(&mut self, path: &str, u: &Unload) -> f64 {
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

    fn path(&mut self, path: &str, p: &Path) -> f64 {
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
                (|pt: &crate::spec::PathPoint| pt.x) as fn(&crate::spec::PathPoint) -> AxisTarget,
            ),
            (BoxAxis::Y, |pt: &crate::spec::PathPoint| pt.y),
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

/// The other horizontal axis.
pub fn other(axis: BoxAxis) -> BoxAxis {
    match axis {
        BoxAxis::X => BoxAxis::Y,
        BoxAxis::Y => BoxAxis::X,
    }
}

/// The default speed of a `new_specimen` step back to the filling position: the slowest
/// plate's largest speed, so all four move alike.
pub fn new_specimen_speed(rig: &RigContext) -> f64 {
    PlateId::ALL
        .iter()
        .map(|&p| rig.max_plate_speed(p))
        .fold(f64::INFINITY, f64::min)
}

/// `x` or `y`.
pub fn axis_name(axis: BoxAxis) -> &'static str {
    match axis {
        BoxAxis::X => "x",
        BoxAxis::Y => "y",
    }
}

fn default_label(s: &Step) -> String {
    if let Some(l) = &s.label {
        return l.clone();
    }
    if let Some(c) = &s.compact {
        return format!("compact {}", axis_name(c.axis));
    }
    if let Some(u) = &s.unload {
        return format!("unload {}", axis_name(u.axis));
    }
    for (name, set) in [
        ("new specimen", s.new_specimen.is_some()),
        ("approach", s.approach.is_some()),
        ("move", s.move_to.is_some()),
        ("hold", s.hold.is_some()),
        ("path", s.path.is_some()),
    ] {
        if set {
            return name.to_string();
        }
    }
    "step".into()
}

/// Repeats multiplied out. Only called once [`crate::cost::check`] has bounded the result.
fn expand(steps: &[Step], prefix: &str, passes: &[(u32, u32)], out: &mut Vec<PlanStep>) {
    for (i, s) in steps.iter().enumerate() {
        let path = format!("{prefix}[{i}]");
        if let Some(r) = &s.repeat {
            for pass in 1..=r.times {
                let mut p = passes.to_vec();
                p.push((pass, r.times));
                expand(&r.steps, &format!("{path}.repeat.steps"), &p, out);
            }
        } else {
            out.push(PlanStep {
                path,
                label: default_label(s),
                passes: passes.to_vec(),
                step: s.clone(),
            });
        }
    }
}

/// The report, cut to [`MAX_REPORTED_ERRORS`] with a last line saying how many were left out.
fn bounded_report(mut errors: Vec<ValidationError>) -> ValidationErrors {
    if errors.len() > MAX_REPORTED_ERRORS {
        let more = errors.len() - MAX_REPORTED_ERRORS;
        errors.truncate(MAX_REPORTED_ERRORS);
        errors.push(ValidationError {
            path: "(document)".into(),
            message: format!(
                "and {more} more problem(s): only the first {MAX_REPORTED_ERRORS} are reported (MAX_REPORTED_ERRORS)"
            ),
        });
    }
    ValidationErrors(errors)
}

/// Check a protocol against the rig and turn it into a plan.
pub fn validate(protocol: Protocol, rig: &RigContext) -> Result<Plan, ValidationErrors> {
    let mut c = Checker {
        rig,
        errors: Vec::new(),
        plates: Plates::home(rig),
        time_reported: false,
    };
    if protocol.metadata.name.trim().is_empty() {
        c.err("metadata.name", "is empty: give the protocol a name");
    }
    let sp = &protocol.specimen;
    if sp.powder.trim().is_empty() {
        c.err("specimen.powder", "is empty: name the powder (and batch)");
    }
    let m_ok = c.positive("specimen.mass_kg", sp.mass_kg, "kg");
    let rho_ok = c.positive(
        "specimen.particle_density_kg_per_m3",
        sp.particle_density_kg_per_m3,
        "kg/m³",
    );
    if c.positive("specimen.median_diameter_m", sp.median_diameter_m, "m")
        && sp.median_diameter_m > 1e-3
    {
        c.err(
            "specimen.median_diameter_m",
            format!(
                "= {} m is larger than 1 mm: is it in metres? (1.94 µm is 1.94e-6)",
                sp.median_diameter_m
            ),
        );
    }
    c.positive(
        "specimen.preparation.sieving.mesh_m",
        sp.preparation.sieving.mesh_m,
        "m",
    );
    match sp.preparation.precompaction_z {
        PrecompactionZ::None => {}
        PrecompactionZ::Stress {
            stress_pa,
            duration_s,
        } => {
            c.positive(
                "specimen.preparation.precompaction_z.stress_pa",
                stress_pa,
                "Pa",
            );
            c.positive(
                "specimen.preparation.precompaction_z.duration_s",
                duration_s,
                "s",
            );
            c.not_too_long(
                "specimen.preparation.precompaction_z.duration_s",
                duration_s,
            );
        }
        PrecompactionZ::Displacement { displacement_m } => {
            c.positive(
                "specimen.preparation.precompaction_z.displacement_m",
                displacement_m,
                "m",
            );
        }
    }
    let solid_volume_m3 = if m_ok && rho_ok {
        sp.mass_kg / sp.particle_density_kg_per_m3
    } else {
        0.0
    };
    let v_max = rig.limits.max_opposite_distance_m.powi(2) * rig.lz_m;
    if solid_volume_m3 >= v_max {
        c.err(
            "specimen.mass_kg",
            format!(
                "= {} kg of particles ({:.1} cm³ of solid) does not fit the largest box ({:.1} cm³)",
                sp.mass_kg,
                solid_volume_m3 * 1e6,
                v_max * 1e6
            ),
        );
    }
    if protocol.steps.is_empty() {
        c.err("steps", "is empty: a protocol needs at least one step");
    }
    if let Some(s) = protocol.start.stresses_below_pa {
        c.positive("start.stresses_below_pa", s, "Pa");
    }
    // The expanded size is known before anything is expanded (and before the steps are
    // checked, so it is the first thing a report of a protocol too big says).
    let size = match crate::cost::check(&protocol.steps) {
        Ok(size) => Some(size),
        Err(e) => {
            c.errors.push(e);
            None
        }
    };
    let run_time_s = c.steps("steps", &protocol.steps, solid_volume_m3, 0);
    if run_time_s > MAX_RUN_TIME_S && !c.time_reported {
        c.err(
            "steps",
            format!(
                "may run for up to {}, longer than {}",
                describe_s(run_time_s),
                limit_text()
            ),
        );
    }
    let Some(size) = size.filter(|_| c.errors.is_empty()) else {
        return Err(bounded_report(c.errors));
    };
    let mut steps = Vec::with_capacity(usize::try_from(size.steps).unwrap_or(0));
    expand(&protocol.steps, "steps", &[], &mut steps);
    Ok(Plan {
        protocol,
        steps,
        solid_volume_m3,
    })
}

/// Parse and validate protocol JSON in one go.
pub fn parse_and_validate(json: &str, rig: &RigContext) -> Result<Plan, ValidationErrors> {
    validate(crate::spec::parse(json)?, rig)
}
