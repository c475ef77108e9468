//! Whether the rig is where a protocol needs it to start ([`crate::spec::StartRequirements`]):
//! checked when a run is posted (refused with the reasons when nothing runs) and again when
//! a queued run's turn comes (the queue waits, saying why, until an operator makes a new
//! specimen).

use biax_rig::{PlateId, Sample};

use crate::plan::{Plan, RigContext};
use crate::spec::StartRequirements;

/// A plate is at its filling position within this distance (m).
pub const FILLING_TOLERANCE_M: f64 = 0.5e-3;

/// What the box holds, as far as the start requirements care.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxContents {
    /// A specimen no run has compacted since it was filled.
    Fresh,
    /// A specimen earlier runs have compacted (how many).
    Used(u32),
    /// Nothing known (the real rig before a new specimen was recorded) or an empty box.
    Unknown,
}

/// The requirements `plan` does not meet on the rig as `sample` shows it, each in operator
/// words; empty when it may start. A plan whose first step makes a new specimen always may.
pub fn unmet(
    plan: &Plan,
    rig: &RigContext,
    sample: Option<&Sample>,
    contents: BoxContents,
) -> Vec<String> {
    if plan.fills_the_box() {
        return Vec::new();
    }
    unmet_requirements(&plan.protocol.start, rig, sample, contents)
}

/// [`unmet`] for the requirements alone.
pub fn unmet_requirements(
    req: &StartRequirements,
    rig: &RigContext,
    sample: Option<&Sample>,
    contents: BoxContents,
) -> Vec<String> {
    let mut out = Vec::new();
    if req.is_empty() {
        return out;
    }
    let Some(s) = sample else {
        out.push("no sample of the rig yet: its positions and stresses are unknown".into());
        return out;
    };
    if req.box_at_filling_size {
        let off: Vec<String> = PlateId::ALL
            .iter()
            .filter_map(|&p| {
                let at = s.axes[p.index()].position_m;
                let home = rig.home_positions_m[p.index()];
                ((at - home).abs() > FILLING_TOLERANCE_M)
                    .then(|| format!("{p} at {:.2} mm (filling {:.2} mm)", at * 1e3, home * 1e3))
            })
            .collect();
        if !off.is_empty() {
            out.push(format!(
                "the box is not at its filling size: {}",
                off.join(", ")
            ));
        }
    }
    if let Some(limit) = req.stresses_below_pa {
        let d = &s.derived;
        let high: Vec<String> = [
            ("σx", d.stress_x_pa),
            ("σy", d.stress_y_pa),
            ("σz", d.stress_z_pa),
        ]
        .iter()
        .filter(|(_, v)| v.abs() >= limit)
        .map(|(n, v)| format!("{n} = {:.2} kPa", v / 1e3))
        .collect();
        if !high.is_empty() {
            out.push(format!(
                "stresses must be below {:.2} kPa to start: {}",
                limit / 1e3,
                high.join(", ")
            ));
        }
    }
    if req.fresh_specimen {
        match contents {
            BoxContents::Fresh => {}
            BoxContents::Used(n) => out.push(format!(
                "the specimen in the box was already compacted by {n} run(s); it needs a fresh one"
            )),
            BoxContents::Unknown => out
                .push("no fresh specimen is recorded in the box; it needs a fresh one".to_string()),
        }
    }
    out
}

/// One sentence for refusals and the queue: the problems and what fixes them.
pub fn describe(problems: &[String]) -> String {
    format!(
        "the rig is not where this protocol must start: {}. Make a new specimen (the New specimen button, or POST /api/v1/rig/specimen), or give the protocol a `new_specimen` first step",
        problems.join("; ")
    )
}
