//! What a protocol costs to expand, computed from the document alone before anything is
//! expanded. A `repeat` multiplies its body, and a repeat inside a repeat multiplies again, so a
//! 135 KB document (`repeat` 999 999 × one path step of 2000 points) would expand to 2·10⁹
//! points, about 80 GB; the step count alone does not bound that. The limits here bound the
//! plan's memory: an expanded step takes about 650 bytes (the step, its path and label), a point
//! 40, so a plan at both limits takes about 55 MB.

use crate::error::ValidationError;
use crate::spec::Step;

/// Most steps a protocol may expand to (repeats multiplied out). A 10 000-step protocol (the
/// executor bench) is well inside; so are 10 000 cycles of a few steps each.
pub const MAX_EXPANDED_STEPS: u64 = 50_000;

/// Most path points and stress levels a protocol may expand to (repeats multiplied out):
/// 500 shear cycles of a 1000-point path.
pub const MAX_EXPANDED_POINTS: u64 = 500_000;

/// The expanded size of some steps. Saturating: a product past `u64::MAX` still compares as
/// too big.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Size {
    /// Leaf steps (everything but `repeat`).
    pub steps: u64,
    /// Path points and stress levels of those steps.
    pub points: u64,
}

impl Size {
    fn plus(self, o: Size) -> Size {
        Size {
            steps: self.steps.saturating_add(o.steps),
            points: self.points.saturating_add(o.points),
        }
    }

    fn times(self, n: u64) -> Size {
        Size {
            steps: self.steps.saturating_mul(n),
            points: self.points.saturating_mul(n),
        }
    }

    /// The size and the limits in words when either is over its limit, else `None`.
    fn excess(self) -> Option<String> {
        (self.steps > MAX_EXPANDED_STEPS || self.points > MAX_EXPANDED_POINTS).then(|| {
            format!(
                "{} steps and {} path points and stress levels; the limits are {MAX_EXPANDED_STEPS} steps (MAX_EXPANDED_STEPS) and {MAX_EXPANDED_POINTS} points (MAX_EXPANDED_POINTS)",
                self.steps, self.points
            )
        })
    }
}

/// The expanded size of a protocol's steps, or the error naming the field that makes it too
/// big: the repeat's `times` whose product first goes over, else `steps` itself.
pub fn check(steps: &[Step]) -> Result<Size, ValidationError> {
    let mut error = None;
    let size = size_of(steps, "steps", &mut error);
    if let Some(e) = error {
        return Err(e);
    }
    match size.excess() {
        Some(what) => Err(ValidationError {
            path: "steps".into(),
            message: format!("would expand to {what}"),
        }),
        None => Ok(size),
    }
}

fn size_of(steps: &[Step], prefix: &str, error: &mut Option<ValidationError>) -> Size {
    let mut total = Size::default();
    for (i, s) in steps.iter().enumerate() {
        let one = match &s.repeat {
            Some(r) => {
                let path = format!("{prefix}[{i}].repeat");
                let body = size_of(&r.steps, &format!("{path}.steps"), error);
                let all = body.times(u64::from(r.times));
                if error.is_none()
                    && let Some(what) = all.excess()
                {
                    *error = Some(ValidationError {
                        path: format!("{path}.times"),
                        message: format!(
                            "= {} times a body of {} step(s) with {} path point(s) and stress level(s) would expand to {what}",
                            r.times, body.steps, body.points
                        ),
                    });
                }
                all
            }
            None => Size {
                steps: 1,
                points: leaf_points(s),
            },
        };
        total = total.plus(one);
    }
    total
}

fn leaf_points(s: &Step) -> u64 {
    let path = s.path.as_ref().map_or(0, |p| p.points.len());
    let levels = match s.compact.as_ref().map(|c| &c.drive) {
        Some(crate::spec::Drive::StressSteps { levels_pa, .. }) => levels_pa.len(),
        _ => 0,
    };
    (path + levels) as u64
}
