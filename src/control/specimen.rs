//! The specimen in the box: what filled it, how many runs compacted it since, and how a
//! backend fills it (the preparation of a run's specimen off the loop).

use std::sync::Arc;

use biax_protocols::plan::Plan;
use biax_rig::SpecimenMass;
use serde::Serialize;
use serde_json::json;
use tracing::info;

use super::run::ActiveRun;
use super::snapshot::Publisher;
use crate::store::{RunEvent, RunId, RunWriter};
use crate::stream::StreamBody;

/// The specimen in the box, as the daemon knows it: what filled it and how many runs have
/// compacted it since. An idle rig shows this, so a value that stays is explained.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpecimenInBox {
    /// What it is: the protocol it was made for, or the rig file's simulated powder.
    pub name: String,
    /// The protocol's `powder`.
    pub powder: Option<String>,
    /// The run that filled it (None: filled when the daemon started).
    pub filled_by_run: Option<i64>,
    /// Runs that compacted it since it was filled.
    pub runs_since_filled: u32,
    /// One line for operators.
    pub summary: String,
    /// Its mass and particle density where known (void ratio).
    #[serde(skip)]
    pub mass: Option<SpecimenMass>,
}

impl SpecimenInBox {
    /// Filled by run `run` for protocol `plan`.
    pub(super) fn filled(run: RunId, plan: &Plan, mass: SpecimenMass) -> Self {
        let p = &plan.protocol;
        // A new-specimen run is named after the protocol it made the specimen for.
        let name = &p.metadata.name;
        let name = name.strip_prefix(NEW_SPECIMEN_PREFIX).unwrap_or(name);
        let mut s = SpecimenInBox {
            name: name.to_string(),
            powder: Some(p.specimen.powder.clone()),
            filled_by_run: Some(run.0),
            runs_since_filled: 0,
            summary: String::new(),
            mass: Some(mass),
        };
        s.describe();
        s
    }

    /// The rig file's simulated powder, in the box when a simulator starts.
    pub fn at_start_up(name: &str) -> Self {
        let mut s = SpecimenInBox {
            name: name.to_string(),
            powder: None,
            filled_by_run: None,
            runs_since_filled: 0,
            summary: String::new(),
            mass: None,
        };
        s.describe();
        s
    }

    pub(super) fn describe(&mut self) {
        let by = match self.filled_by_run {
            Some(r) => format!("filled by run {r}"),
            None => "filled at start-up".to_string(),
        };
        let used = match self.runs_since_filled {
            0 => "fresh (no run has compacted it)".to_string(),
            n => format!("compacted by {n} run(s) since"),
        };
        let powder = self
            .powder
            .as_deref()
            .map(|p| format!(" ({p})"))
            .unwrap_or_default();
        self.summary = format!("{}{powder}, {by}; {used}", self.name);
    }

    /// What a protocol's start requirements see of the box.
    pub fn contents(specimen: &Option<SpecimenInBox>) -> biax_protocols::start::BoxContents {
        use biax_protocols::start::BoxContents;
        match specimen {
            Some(s) if s.runs_since_filled == 0 => BoxContents::Fresh,
            Some(s) => BoxContents::Used(s.runs_since_filled),
            None => BoxContents::Unknown,
        }
    }

    /// A run's start may replace it with the run's own specimen: nothing is in the box, or only
    /// the start-up powder no run has touched (it stands for "whatever the protocol says").
    pub(super) fn replaceable(specimen: &Option<SpecimenInBox>) -> bool {
        specimen
            .as_ref()
            .is_none_or(|s| s.filled_by_run.is_none() && s.runs_since_filled == 0)
    }
}

/// The name of a new-specimen run (`POST /rig/specimen`) starts with this.
pub const NEW_SPECIMEN_PREFIX: &str = "New specimen: ";

/// How a backend fills the box: the preparation of each run's specimen, and what is in the
/// box when the daemon starts.
pub struct Filling {
    /// Prepares a run's specimen (None: the real rig, filled by hand).
    pub prepare: Option<RunPrepare>,
    /// Takes the specimen out of the box (None: the real rig, emptied by hand).
    pub empty: Option<Arc<dyn Fn() + Send + Sync>>,
    /// The specimen in the box at start-up.
    pub initial: Option<SpecimenInBox>,
}

impl std::fmt::Debug for Filling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Filling")
            .field("prepare", &self.prepare.is_some())
            .field("empty", &self.empty.is_some())
            .field("initial", &self.initial)
            .finish()
    }
}

/// Prepares a run's specimen off the control loop, while its writer starts (simulated backends
/// fill the box here; the twin builds and precompacts a DEM packing, which takes seconds). An
/// error faults the run with its message before any motion.
pub type RunPrepare = Arc<dyn Fn(RunId, &Plan) -> Result<PreparedRun, String> + Send + Sync>;

/// What [`RunPrepare`] made, applied on the loop when the run starts.
pub struct PreparedRun {
    /// Fills the box (quick: swaps the prepared specimen in).
    pub install: Box<dyn FnOnce() + Send>,
    /// The mass of powder in the box where the backend determines it (the twin's packing),
    /// instead of the protocol's stated mass.
    pub mass: Option<SpecimenMass>,
    /// Events for the run's record: (kind, message, value).
    pub events: Vec<(String, String, serde_json::Value)>,
}

impl std::fmt::Debug for PreparedRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PreparedRun")
            .field("mass", &self.mass)
            .field("events", &self.events)
            .finish_non_exhaustive()
    }
}

/// Swap a prepared specimen into the box: the run's record, the log and the stream say so.
pub(super) fn install_specimen(
    p: PreparedRun,
    (id, plan): (RunId, &Plan),
    mass: SpecimenMass,
    writer: &RunWriter,
    t: f64,
    specimen: &mut Option<SpecimenInBox>,
    stream: &mut Publisher,
) {
    (p.install)();
    for (kind, message, value) in p.events {
        let _ = writer.push_event(RunEvent::now(t, &kind, &message, value));
    }
    announce_specimen(
        SpecimenInBox::filled(id, plan, mass),
        writer,
        t,
        specimen,
        stream,
    );
}

/// The box holds `now`: recorded in the run, logged, streamed, and kept for the snapshot.
pub(super) fn announce_specimen(
    now: SpecimenInBox,
    writer: &RunWriter,
    t: f64,
    specimen: &mut Option<SpecimenInBox>,
    stream: &mut Publisher,
) {
    let message = format!("a fresh specimen is in the box: {}", now.summary);
    let _ = writer.push_event(RunEvent::now(
        t,
        "specimen",
        &message,
        super::event_details("the specimen in the box", &now),
    ));
    info!(message = "A fresh specimen is in the box.", specimen = %now.summary);
    stream.send(StreamBody::Event(
        "specimen",
        Arc::new(json!({ "message": message, "specimen": now })),
    ));
    *specimen = Some(now);
}

/// A run that compacted the specimen ended: the box's specimen counts one more run.
pub(super) fn specimen_used(
    specimen: &mut Option<SpecimenInBox>,
    run: &ActiveRun,
    stream: &mut Publisher,
) {
    let Some(s) = specimen.as_mut().filter(|_| run.used_specimen) else {
        return;
    };
    s.runs_since_filled += 1;
    s.describe();
    stream.send(StreamBody::Event(
        "specimen",
        Arc::new(json!({
            "message": format!("run {} compacted the specimen in the box: {}", run.id.0, s.summary),
            "specimen": s,
        })),
    ));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_specimen_in_the_box_says_what_filled_it_and_how_often_it_was_compacted() {
        let mut s = SpecimenInBox::at_start_up("the rig file's simulated powder");
        assert!(SpecimenInBox::replaceable(&Some(s.clone())));
        assert!(
            s.summary.contains("filled at start-up; fresh"),
            "{}",
            s.summary
        );
        s.filled_by_run = Some(4);
        s.runs_since_filled = 2;
        s.describe();
        assert!(!SpecimenInBox::replaceable(&Some(s.clone())));
        assert!(
            s.summary
                .contains("filled by run 4; compacted by 2 run(s) since"),
            "{}",
            s.summary
        );
        assert!(
            SpecimenInBox::replaceable(&None),
            "an empty box is filled by the next run"
        );
    }
}
