//! The store's one error type.

use std::path::PathBuf;

use super::model::{RunId, RunState};

/// Everything that can go wrong in the run store. Each message says what failed and where
/// (the run, the file), so it can be shown to an operator as it is.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The run does not exist (or never did).
    #[error("run {0} not found")]
    NotFound(RunId),

    /// The disk (or the database's size limit) is full: nothing more can be written.
    #[error(
        "disk full while {context} ({path}): {detail}; free space on the data directory's disk"
    )]
    DiskFull {
        /// What the store was doing, naming the run if there is one.
        context: String,
        /// The database file.
        path: PathBuf,
        /// SQLite's own message.
        detail: String,
    },

    /// An SQLite failure other than a full disk (I/O error, corruption, lock timeout ...).
    #[error("database error while {context} ({path}): {source}")]
    Sqlite {
        /// What the store was doing, naming the run if there is one.
        context: String,
        /// The database file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: rusqlite::Error,
    },

    /// A file-system failure outside SQLite (creating the data directory, writing an export).
    #[error("I/O error while {context} ({path}): {source}")]
    Io {
        /// What the store was doing.
        context: String,
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// The database was written by a newer biax: this one cannot know its layout.
    #[error(
        "database {path} has schema version {found}, but this biax supports up to {supported}; \
         upgrade biax or point it at another data directory"
    )]
    SchemaTooNew {
        /// The database file.
        path: PathBuf,
        /// `PRAGMA user_version` found in the file.
        found: i64,
        /// The newest schema this code knows.
        supported: i64,
    },

    /// Stored data could not be decoded: the file is damaged or was edited by hand.
    #[error("corrupt data in run {run}: {detail}")]
    Corrupt {
        /// The run whose data is damaged.
        run: RunId,
        /// What was wrong (which batch, which field).
        detail: String,
    },

    /// The run is in a state that does not allow the operation.
    #[error("run {run} is {state}: cannot {action}")]
    InvalidState {
        /// The run.
        run: RunId,
        /// Its current state.
        state: RunState,
        /// What was asked.
        action: String,
    },

    /// The run was soft-deleted already.
    #[error("run {0} is already deleted")]
    AlreadyDeleted(RunId),

    /// A caller passed an argument the store cannot use.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),

    /// The live writer's queue is full: the writer thread cannot keep up (or is stuck). The
    /// sample was not accepted; the run must be faulted, never continued with a gap.
    #[error(
        "run {run}: the sample queue to the store is full ({capacity} samples); the store is \
         not keeping up, so the run must stop"
    )]
    QueueFull {
        /// The run being written.
        run: RunId,
        /// The queue's capacity (samples).
        capacity: usize,
    },

    /// The live writer failed earlier (its first error is in the message) or has stopped.
    #[error("run {run}: the store writer failed: {message}")]
    WriterFailed {
        /// The run being written.
        run: RunId,
        /// The first error the writer met, or why it stopped.
        message: String,
        /// True when that first error was a full disk.
        disk_full: bool,
    },

    /// The run's stop record could not be written (the store is full or failing): it is kept
    /// in the pending-stops journal and retried until the database takes it; a restart
    /// applies it from the journal.
    #[error(
        "run {run}: the stop record could not be written ({message}); it is kept in \
         pending-stops.json and retried until the store takes it"
    )]
    StopPending {
        /// The run.
        run: RunId,
        /// Why the database refused it.
        message: String,
    },

    /// JSON (de)serialisation of a run document failed.
    #[error("JSON error while {context}: {source}")]
    Json {
        /// What the store was doing.
        context: String,
        /// The underlying error.
        #[source]
        source: serde_json::Error,
    },

    /// Writing an export to its destination failed (the HTTP client went away, the file's
    /// disk is full ...).
    #[error("writing the export of run {run} failed: {source}")]
    Export {
        /// The run being exported.
        run: RunId,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// Writing a CSV export failed other than by I/O.
    #[error("CSV export of run {run} failed: {source}")]
    Csv {
        /// The run being exported.
        run: RunId,
        /// The underlying error.
        #[source]
        source: csv::Error,
    },
}

/// What kind of failure a [`StoreError`] is, for callers that answer for it (the API's status
/// codes): the caller's request, the store's state, or the store itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreErrorKind {
    /// The run does not exist.
    NotFound,
    /// The run's state does not allow the operation (running, already deleted).
    Conflict,
    /// The caller's argument cannot be used.
    InvalidInput,
    /// The store cannot serve now (disk full, I/O, lock, a failed writer): retry later.
    Unavailable,
    /// Stored data is damaged or could not be encoded: retrying will not help.
    Internal,
}

impl StoreError {
    /// What kind of failure this is.
    pub fn kind(&self) -> StoreErrorKind {
        match self {
            StoreError::NotFound(_) => StoreErrorKind::NotFound,
            StoreError::InvalidState { .. } | StoreError::AlreadyDeleted(_) => {
                StoreErrorKind::Conflict
            }
            StoreError::InvalidArgument(_) => StoreErrorKind::InvalidInput,
            StoreError::DiskFull { .. }
            | StoreError::Sqlite { .. }
            | StoreError::Io { .. }
            | StoreError::SchemaTooNew { .. }
            | StoreError::QueueFull { .. }
            | StoreError::WriterFailed { .. }
            | StoreError::StopPending { .. }
            | StoreError::Export { .. } => StoreErrorKind::Unavailable,
            StoreError::Corrupt { .. } | StoreError::Json { .. } | StoreError::Csv { .. } => {
                StoreErrorKind::Internal
            }
        }
    }

    /// True when the disk (or database size limit) is full, however the error reached the
    /// caller (directly, or through the live writer).
    pub fn is_disk_full(&self) -> bool {
        matches!(
            self,
            StoreError::DiskFull { .. }
                | StoreError::WriterFailed {
                    disk_full: true,
                    ..
                }
        )
    }

    /// True when another connection held the database's lock: a reason to try again later,
    /// never to fault a run.
    pub fn is_busy(&self) -> bool {
        matches!(
            self,
            StoreError::Sqlite { source, .. }
                if matches!(
                    source.sqlite_error_code(),
                    Some(rusqlite::ErrorCode::DatabaseBusy | rusqlite::ErrorCode::DatabaseLocked)
                )
        )
    }

    /// Wraps an SQLite error, recognising a full disk (`SQLITE_FULL`).
    pub(crate) fn sqlite(
        context: impl Into<String>,
        path: &std::path::Path,
        e: rusqlite::Error,
    ) -> Self {
        if e.sqlite_error_code() == Some(rusqlite::ErrorCode::DiskFull) {
            StoreError::DiskFull {
                context: context.into(),
                path: path.to_path_buf(),
                detail: e.to_string(),
            }
        } else {
            StoreError::Sqlite {
                context: context.into(),
                path: path.to_path_buf(),
                source: e,
            }
        }
    }
}

/// The store's result type.
pub type Result<T, E = StoreError> = std::result::Result<T, E>;
