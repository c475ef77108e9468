//! The box checks of validation: targets, stop positions and path strains against the box the
//! plates may make ([`crate::reach`]), and where each step leaves the plates.

use biax_rig::{BoxAxis, PlateId};

use super::{Action, Checker, RigContext, axis_name};
use crate::reach::Span;
use crate::spec::{AxisHold, Sides, StopConditions};

impl Checker<'_> {
    /// The box along the plate's axis when it is at `value_m` must be one the rig allows.
    fn legal_box(&mut self, path: &str, plate: PlateId, value_m: f64, length: Span, how: &str) {
        let limits = self.plates.box_limits();
        if value_m.is_finite() && !length.meets(limits) {
            self.err(
                path,
                format!(
                    "= {value_m} m {how}makes a {} box along {}; the box must stay within {} (geometry.min_opposite_distance_m, max_opposite_distance_m, plate_face_length_m)",
                    length.mm(),
                    axis_name(plate.axis()),
                    limits.mm()
                ),
            );
        }
    }

    /// Words for where the opposite plate is: `with x_minus at -0.03 m `.
    fn opposite_words(&self, plate: PlateId) -> String {
        let q = plate.opposite();
        let at = self.plates.at(q);
        if at.hi - at.lo < 1e-9 {
            format!("with {q} at {} m ", at.lo)
        } else {
            format!("with {q} anywhere in [{}, {}] m ", at.lo, at.hi)
        }
    }

    /// Targets of a move or approach against the box, with the plates that are not named where
    /// they may be.
    pub(super) fn targets_in_box(
        &mut self,
        path: &str,
        targets: &std::collections::BTreeMap<PlateId, f64>,
    ) {
        let mut trial = self.plates;
        for (p, v) in targets {
            trial.set(*p, Span::exact(*v));
        }
        for axis in [BoxAxis::X, BoxAxis::Y] {
            // Named once per axis: at the plus plate when both are named.
            let Some((p, v)) = targets.iter().rev().find(|(p, _)| p.axis() == axis) else {
                continue;
            };
            let saved = self.plates;
            self.plates = trial;
            let how = self.opposite_words(*p);
            let length = trial.length(axis);
            self.legal_box(
                &format!("{path}.positions_m.{}", p.key()),
                *p,
                *v,
                length,
                &how,
            );
            self.plates = saved;
        }
    }

    /// `until.position_m` against the box: where the other plate of the axis is when the
    /// plate gets there depends on how the step's action moves the axis.
    pub(super) fn until_position_in_box(
        &mut self,
        path: &str,
        action: &Action,
        until: &StopConditions,
    ) {
        let Some(pp) = until.position_m else {
            return;
        };
        let (plate, v) = (pp.plate, pp.value_m);
        let axis = plate.axis();
        let sides = match action {
            Action::Compact(c) if c.axis == axis => Some(c.sides),
            Action::Unload(u) if u.axis == axis => Some(u.sides),
            Action::Path(_) => Some(Sides::Symmetric),
            Action::Approach(a) => {
                let on_axis: Vec<&PlateId> = a.plates.iter().filter(|p| p.axis() == axis).collect();
                let no_targets = a.positions_m.as_ref().is_none_or(|m| m.is_empty());
                (on_axis.len() == 2 && no_targets).then_some(Sides::Symmetric)
            }
            _ => None,
        };
        let field = format!("{path}.until.position_m.value_m");
        match sides {
            Some(Sides::Symmetric) => {
                let [m, p] = RigContext::axis_plates(axis);
                let c = (self.plates.at(m).lo + self.plates.at(p).lo) / 2.0;
                let how = format!(
                    "reached with both {} plates moving symmetrically about {:.1} mm ",
                    axis_name(axis),
                    c * 1e3
                );
                let length = self.plates.length_symmetric(plate, v);
                self.legal_box(&field, plate, v, length, &how);
            }
            Some(Sides::OneSided { plate: moving }) if moving == plate => {
                let how = self.opposite_words(plate);
                let length = self.plates.length_with(plate, v);
                self.legal_box(&field, plate, v, length, &how);
            }
            _ => {
                // The opposite plate may move too: only a box no position of it allows.
                let mut anywhere = self.plates;
                anywhere.free(plate.opposite());
                let length = anywhere.length_with(plate, v);
                self.legal_box(&field, plate, v, length, "");
            }
        }
    }

    /// A path strain (from the step's start) against the box: L = L_start·e^(−ε).
    pub(super) fn strain_in_box(&mut self, path: &str, eps: f64, axis: BoxAxis) {
        let l0 = self.plates.legal_length(axis);
        let l = l0.scale((-eps).exp());
        let limits = self.plates.box_limits();
        if !l.meets(limits) {
            self.err(
                path,
                format!(
                    "= {eps} makes a {} box along {} (from {} at the step's start); the box must stay within {}",
                    l.mm(),
                    axis_name(axis),
                    l0.mm(),
                    limits.mm()
                ),
            );
        }
    }

    /// Where a step leaves the plates of an axis it drives: closed in by a constant rate, or
    /// anywhere under stress control.
    pub(super) fn drive_plates(&mut self, axis: BoxAxis, sides: Sides, closing_only: bool) {
        let moving: Vec<PlateId> = match sides {
            Sides::Symmetric => RigContext::axis_plates(axis).to_vec(),
            Sides::OneSided { plate } => vec![plate],
        };
        for p in moving {
            if closing_only {
                self.plates.close(p);
            } else {
                self.plates.free(p);
            }
        }
    }

    /// An axis held at a stress may end anywhere; one held in position stays.
    pub(super) fn held_plates(&mut self, axis: BoxAxis, h: &AxisHold) {
        if let AxisHold::Stress { .. } = h {
            for p in RigContext::axis_plates(axis) {
                self.plates.free(p);
            }
        }
    }
}
