//! What a step does. The language gives a step one optional field per kind of action (so the
//! JSON reads `{ "compact": { .. } }`); here, once, a step becomes exactly one [`Action`] or a
//! repeat of more steps ([`content`]), and everything after (validation, expansion, the executor) matches on
//! that instead of asking each field in turn.

use crate::spec::{Approach, Compact, Hold, MoveTo, NewSpecimen, Path, Repeat, Step, Unload};

use super::axis_name;

/// What one step of a plan does: one kind of step each.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// A fresh specimen in the box: plates home, empty, tare, fill (first step only).
    NewSpecimen(NewSpecimen),
    /// Plates inward until contact is felt, or to positions.
    Approach(Approach),
    /// Plates to positions at a speed.
    Move(MoveTo),
    /// Compaction along one axis, at a rate or under stress control.
    Compact(Compact),
    /// Each axis held by position or stress for a time.
    Hold(Hold),
    /// The stress on an axis reduced at a rate to a level.
    Unload(Unload),
    /// Stress or strain targets per axis along a list of points.
    Path(Path),
}

impl Action {
    /// The label of a step that has none of its own: `compact x`, `new specimen`, ...
    pub fn default_label(&self) -> String {
        match self {
            Action::NewSpecimen(_) => "new specimen".into(),
            Action::Approach(_) => "approach".into(),
            Action::Move(_) => "move".into(),
            Action::Compact(c) => format!("compact {}", axis_name(c.axis)),
            Action::Hold(_) => "hold".into(),
            Action::Unload(u) => format!("unload {}", axis_name(u.axis)),
            Action::Path(_) => "path".into(),
        }
    }

    /// Whether it is a `new_specimen` step.
    pub fn is_new_specimen(&self) -> bool {
        matches!(self, Action::NewSpecimen(_))
    }
}

/// A protocol step's content as posted: one action, or a repeat of more steps.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Content<'a> {
    /// A leaf step. Its own value: copying it costs no more than checking it, and the
    /// plan keeps it.
    Action(Action),
    /// Steps repeated.
    Repeat(&'a Repeat),
}

/// The step's one action or repeat; with none or several, a message naming what was found
/// (the one place where "exactly one" is decided).
pub(crate) fn content(s: &Step) -> Result<Content<'_>, String> {
    let action = |a: Option<Action>| a.map(Content::Action);
    let mut found: Vec<(&str, Content<'_>)> = [
        (
            "new_specimen",
            action(s.new_specimen.map(Action::NewSpecimen)),
        ),
        ("approach", action(s.approach.clone().map(Action::Approach))),
        ("move", action(s.move_to.clone().map(Action::Move))),
        ("compact", action(s.compact.clone().map(Action::Compact))),
        ("hold", action(s.hold.clone().map(Action::Hold))),
        ("unload", action(s.unload.clone().map(Action::Unload))),
        ("path", action(s.path.clone().map(Action::Path))),
        ("repeat", s.repeat.as_ref().map(Content::Repeat)),
    ]
    .into_iter()
    .filter_map(|(name, c)| c.map(|c| (name, c)))
    .collect();
    if found.len() == 1
        && let Some((_, one)) = found.pop()
    {
        return Ok(one);
    }
    let names: Vec<&str> = found.iter().map(|(name, _)| *name).collect();
    Err(format!(
        "must have exactly one of new_specimen, approach, move, compact, hold, unload, path, repeat; found {}",
        if names.is_empty() {
            "none".to_string()
        } else {
            names.join(", ")
        }
    ))
}
