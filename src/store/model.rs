//! The store's documents: runs, their start and stop, events, filters, pages, audit entries.
//! All serialise with serde so the API can return them as JSON as they are.

use serde::{Deserialize, Serialize};

/// A run's identity in the store (SQLite rowid; never reused).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct RunId(pub i64);

impl std::fmt::Display for RunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// Where a run is in its life (also the schema of the API's `state` parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RunState {
    /// Created, not yet acquiring.
    Queued,
    /// Acquiring: a writer is attached.
    Running,
    /// Finished as planned.
    Done,
    /// Stopped early by an operator.
    Aborted,
    /// Stopped by a fault (rig, interlock, store); the fault is in [`RunStop::fault`].
    Faulted,
    /// The daemon stopped without closing the run (crash, kill, power loss); found at the
    /// next [`Store::open`](super::Store::open).
    Interrupted,
}

impl RunState {
    /// Every state, in life order.
    pub const ALL: [RunState; 6] = [
        RunState::Queued,
        RunState::Running,
        RunState::Done,
        RunState::Aborted,
        RunState::Faulted,
        RunState::Interrupted,
    ];

    /// The key stored in the database and used in the API (`queued`, `running`, ...).
    pub fn key(self) -> &'static str {
        match self {
            RunState::Queued => "queued",
            RunState::Running => "running",
            RunState::Done => "done",
            RunState::Aborted => "aborted",
            RunState::Faulted => "faulted",
            RunState::Interrupted => "interrupted",
        }
    }

    /// True for the states a run ends in.
    pub fn is_terminal(self) -> bool {
        !matches!(self, RunState::Queued | RunState::Running)
    }
}

impl std::fmt::Display for RunState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

impl std::str::FromStr for RunState {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        RunState::ALL
            .into_iter()
            .find(|state| state.key() == s)
            .ok_or_else(|| {
                format!(
                    "unknown run state `{s}`: expected queued, running, done, aborted, faulted \
                     or interrupted"
                )
            })
    }
}

/// The document that starts a run: everything needed to know later what was run, on what,
/// with which calibrations, on which specimen, by whom and with which software.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunStart {
    /// A short name for people.
    pub name: String,
    /// Who started it.
    pub operator: String,
    /// Free tags, for filtering (`GET /runs?tag=`).
    #[serde(default)]
    pub tags: Vec<String>,
    /// The rig backend: `kinematic`, `twin` or `real`.
    pub backend: String,
    /// The biax version that ran it.
    pub software_version: String,
    /// The protocol, as submitted.
    pub protocol: serde_json::Value,
    /// The full rig description in force (geometry, limits, provenance of every value).
    pub rig_description: serde_json::Value,
    /// The ids of the load-cell calibrations in force at the start.
    #[serde(default)]
    pub calibration_ids: Vec<String>,
    /// The specimen and its preparation history; its `powder` field (a string) is what
    /// `RunFilter::specimen` searches.
    pub specimen: serde_json::Value,
}

/// Something that happened during a run (a protocol step, a tare, a warning, a fault).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEvent {
    /// When, on the rig's monotonic clock (s), the same clock as `Sample::time_s`.
    pub time_s: f64,
    /// When, on the wall clock (RFC 3339, UTC).
    pub wall_time: String,
    /// A short machine-readable kind: `step`, `tare`, `warning`, `fault`, `interrupted` ...
    pub kind: String,
    /// For people.
    pub message: String,
    /// Anything structured that goes with it (`null` if nothing).
    #[serde(default)]
    pub data: serde_json::Value,
}

impl RunEvent {
    /// An event stamped with the current wall time.
    pub fn now(
        time_s: f64,
        kind: impl Into<String>,
        message: impl Into<String>,
        data: serde_json::Value,
    ) -> Self {
        RunEvent {
            time_s,
            wall_time: now_rfc3339(),
            kind: kind.into(),
            message: message.into(),
            data,
        }
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunStop {
    /// A terminal state: done, aborted, faulted or interrupted.
    pub state: RunState,
    /// Why, for people.
    pub reason: String,
    /// The fault, when the state is `faulted`.
    #[serde(default)]
    pub fault: Option<String>,
}

impl RunStop {
    /// Every step done.
    pub fn done() -> Self {
        RunStop {
            state: RunState::Done,
            reason: "all steps done".to_string(),
            fault: None,
        }
    }

    /// Stopped on purpose (an operator, a shutdown), with why.
    pub fn aborted(reason: impl Into<String>) -> Self {
        RunStop {
            state: RunState::Aborted,
            reason: reason.into(),
            fault: None,
        }
    }

    /// Stopped by a fault: the reason is the fault.
    pub fn faulted(reason: impl Into<String>) -> Self {
        let reason = reason.into();
        RunStop {
            state: RunState::Faulted,
            fault: Some(reason.clone()),
            reason,
        }
    }
}

/// Who deleted a run, when and why (soft delete: the data stays).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Deletion {
    /// When (RFC 3339, UTC).
    pub at: String,
    /// Who.
    pub by: String,
    /// Why.
    pub reason: String,
}

/// Everything the store knows of a run (`GET /runs/{id}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The run.
    pub id: RunId,
    /// Where it is in its life.
    pub state: RunState,
    /// When it was created (RFC 3339, UTC).
    pub created_at: String,
    /// When acquisition started (RFC 3339, UTC).
    pub started_at: Option<String>,
    /// When it stopped, or when an interrupted run was found (RFC 3339, UTC).
    pub stopped_at: Option<String>,
    /// The start document.
    pub start: RunStart,
    /// How it ended, once it has.
    pub stop: Option<RunStop>,
    /// Samples stored (committed).
    pub sample_count: u64,
    /// `time_s` of the first stored sample (s, rig clock): the run's zero for relative times.
    pub first_sample_time_s: Option<f64>,
    /// `time_s` of the last stored sample (s, rig clock).
    pub last_sample_time_s: Option<f64>,
    /// Sequence number of the first stored sample.
    pub first_sequence: Option<u64>,
    /// Sequence number of the last stored sample.
    pub last_sequence: Option<u64>,
    /// True when soft-deleted.
    pub deleted: bool,
    /// Who deleted it, when and why.
    pub deletion: Option<Deletion>,
}

/// One line of a run list (`GET /runs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The run.
    pub id: RunId,
    /// Its name.
    pub name: String,
    /// Who started it.
    pub operator: String,
    /// Where it is in its life.
    pub state: RunState,
    /// Its tags.
    pub tags: Vec<String>,
    /// The specimen's `powder` field, if it has one.
    pub specimen_powder: Option<String>,
    /// The rig backend.
    pub backend: String,
    /// The rig's name, from its description.
    pub rig: Option<String>,
    /// When it was created (RFC 3339, UTC).
    pub created_at: String,
    /// When acquisition started.
    pub started_at: Option<String>,
    /// From the start of acquisition to the stop (s); None while it runs.
    pub duration_s: Option<f64>,
    /// When it stopped.
    pub stopped_at: Option<String>,
    /// Why it stopped.
    pub stop_reason: Option<String>,
    /// Samples stored.
    pub sample_count: u64,
    /// True when soft-deleted.
    pub deleted: bool,
}

/// Which runs to list. Every field narrows the list; the default lists every undeleted run,
/// newest first, 50 to a page.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunFilter {
    /// Only runs in this state.
    pub state: Option<RunState>,
    /// Only runs with this tag (exact match).
    pub tag: Option<String>,
    /// Only runs whose specimen's `powder` contains this (case-insensitive for ASCII).
    pub specimen: Option<String>,
    /// Only runs created at or after this instant.
    pub created_from: Option<chrono::DateTime<chrono::Utc>>,
    /// Only runs created before this instant.
    pub created_to: Option<chrono::DateTime<chrono::Utc>>,
    /// Include soft-deleted runs.
    pub include_deleted: bool,
    /// Page size (1 ..= [`RunFilter::MAX_LIMIT`]).
    pub limit: u32,
    /// How many matching runs to skip (from a previous page's `next_offset`).
    pub offset: u64,
}

impl RunFilter {
    /// The largest page the store returns.
    pub const MAX_LIMIT: u32 = 1000;
}

impl Default for RunFilter {
    fn default() -> Self {
        RunFilter {
            state: None,
            tag: None,
            specimen: None,
            created_from: None,
            created_to: None,
            include_deleted: false,
            limit: 50,
            offset: 0,
        }
    }
}

/// One page of a list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Page<T> {
    /// The items on this page.
    pub items: Vec<T>,
    /// How many items match in all.
    pub total: u64,
    /// The offset of the next page; `None` on the last.
    pub next_offset: Option<u64>,
}

/// Which samples of a run to read. Bounds are inclusive; `None` is unbounded.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SampleRange {
    /// Earliest `time_s` (s, rig clock, as in `Sample::time_s`; add
    /// `RunRecord::first_sample_time_s` to turn a time into the run into this clock).
    pub from_time_s: Option<f64>,
    /// Latest `time_s` (s, rig clock).
    pub to_time_s: Option<f64>,
    /// Lowest sequence number.
    pub from_sequence: Option<u64>,
    /// Highest sequence number.
    pub to_sequence: Option<u64>,
}

impl SampleRange {
    /// Every sample.
    pub const ALL: SampleRange = SampleRange {
        from_time_s: None,
        to_time_s: None,
        from_sequence: None,
        to_sequence: None,
    };

    /// Samples with `from_s <= time_s <= to_s`, each bound optional.
    pub fn time(from_s: Option<f64>, to_s: Option<f64>) -> Self {
        SampleRange {
            from_time_s: from_s,
            to_time_s: to_s,
            ..SampleRange::ALL
        }
    }

    /// Time bounds given in seconds since the run's first sample (how people and the API
    /// think of a run), turned into the rig clock the samples carry.
    pub fn since_run_start(record: &RunRecord, from_s: Option<f64>, to_s: Option<f64>) -> Self {
        let zero_s = record.first_sample_time_s.unwrap_or(0.0);
        SampleRange::time(from_s.map(|t| t + zero_s), to_s.map(|t| t + zero_s))
    }

    /// True when the sample lies in the range.
    pub fn contains(&self, time_s: f64, sequence: u64) -> bool {
        self.from_time_s.is_none_or(|t| time_s >= t)
            && self.to_time_s.is_none_or(|t| time_s <= t)
            && self.from_sequence.is_none_or(|s| sequence >= s)
            && self.to_sequence.is_none_or(|s| sequence <= s)
    }
}

/// A state-changing request, for the append-only audit log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AuditEntry {
    /// Who asked (user, token name, `daemon`).
    pub who: String,
    /// What was asked: `DELETE /runs/{id}`, `run.start`, `rig.tare` ...
    pub action: String,
    /// What it was asked of (`run 12`, `lc2`), empty if nothing.
    pub target: String,
    /// How it ended: `ok`, `refused: ...`, `failed: ...`.
    pub outcome: String,
    /// Anything structured (`null` if nothing).
    #[serde(default)]
    pub detail: serde_json::Value,
}

/// An audit entry as stored, with its number and time (`GET /audit`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AuditRecord {
    /// Its position in the log (increasing).
    pub id: i64,
    /// When the store appended it (RFC 3339, UTC).
    pub time: String,
    /// The entry.
    #[serde(flatten)]
    pub entry: AuditEntry,
}

/// The current wall time as RFC 3339 UTC with microseconds and a `Z`: a fixed width, so the
/// strings sort as the instants do (the date filters compare them as text).
pub fn now_rfc3339() -> String {
    rfc3339(chrono::Utc::now())
}

/// An instant in the store's fixed RFC 3339 form (see [`now_rfc3339`]).
pub fn rfc3339(t: chrono::DateTime<chrono::Utc>) -> String {
    t.to_rfc3339_opts(chrono::SecondsFormat::Micros, true)
}
