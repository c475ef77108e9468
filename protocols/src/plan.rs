//! Validation of a protocol against the rig it will run on, before anything moves. Every error
//! names the step, the field and the limit, e.g.
//! `steps[2].compact.drive.target_stress_pa = 2.5e6 Pa exceeds the x load cell range 4.2e5 Pa`.
//! Besides each value's own range: targets, stop positions and path strains are checked
//! against the box from where the plates may be ([`crate::reach`]), every step's duration
//! against the longest run ([`crate::run_time`]), and the expanded size is bounded before
//! anything is expanded ([`crate::cost`]).
//! A valid protocol becomes a [`Plan`]: its steps flattened (repeats expanded), each one
//! [`Action`] with the path it came from.
//!
//! The checks live beside this module, one kind each: `action` decides what a step is,
//! `steps` walks the steps and repeats, `action_checks` checks each kind of step,
//! `value_checks` single values, `specimen` the specimen, `box_checks` and `time_checks` the
//! box and the run time.

use biax_rig::{BoxAxis, PlateId};

use crate::reach::Plates;
use crate::run_time::{MAX_RUN_TIME_S, describe_s, limit_text};
use crate::spec::{Protocol, Step, StopConditions};

pub use crate::cost::{MAX_EXPANDED_POINTS, MAX_EXPANDED_STEPS};

pub use crate::error::{ValidationError, ValidationErrors};
pub use crate::rig_context::RigContext;
pub use action::Action;

mod action;
mod action_checks;
mod box_checks;
mod specimen;
mod steps;
mod time_checks;
mod value_checks;

/// Deepest nesting of `repeat` accepted.
pub const MAX_REPEAT_DEPTH: usize = 4;
/// Most errors one report lists: a document under the body limit can hold hundreds of
/// thousands of bad values, and a report of them all would cost more than the document.
pub const MAX_REPORTED_ERRORS: usize = 100;

/// One step of a plan: a leaf step (never a `repeat`), with where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanStep {
    /// Its path in the protocol, e.g. `steps[3].repeat.steps[1]`.
    pub path: String,
    /// Its label, or a generated one (`compact x`).
    pub label: String,
    /// For steps inside repeats: which pass (1-based) of how many, innermost last.
    pub passes: Vec<(u32, u32)>,
    /// What it does.
    pub action: Action,
    /// When it ends early (and always on a safety limit).
    pub until: StopConditions,
    /// Recording rate (Hz; default: every sample).
    pub sample_rate_hz: Option<f64>,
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
            .is_some_and(|s| s.action.is_new_specimen())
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

/// Repeats multiplied out. Only called once [`crate::cost::check`] has bounded the result,
/// on steps validation has accepted (each one action or a repeat).
fn expand(steps: &[Step], prefix: &str, passes: &[(u32, u32)], out: &mut Vec<PlanStep>) {
    for (i, s) in steps.iter().enumerate() {
        let path = format!("{prefix}[{i}]");
        match action::content(s) {
            Ok(action::Content::Repeat(r)) => {
                for pass in 1..=r.times {
                    let mut p = passes.to_vec();
                    p.push((pass, r.times));
                    expand(&r.steps, &format!("{path}.repeat.steps"), &p, out);
                }
            }
            Ok(action::Content::Action(action)) => out.push(PlanStep {
                path,
                label: s.label.clone().unwrap_or_else(|| action.default_label()),
                passes: passes.to_vec(),
                action,
                until: s.until.clone(),
                sample_rate_hz: s.sample_rate_hz,
            }),
            // Refused by validation, which has passed: not reached.
            Err(_) => {}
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
    let solid_volume_m3 = c.specimen(&protocol.specimen);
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
    validate(crate::document::parse(json)?, rig)
}
