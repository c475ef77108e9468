//! The run store (embedded SQLite): run documents, events, samples, audit log, export.
//!
//! One SQLite database, `biax.sqlite`, in a data directory (default `./biax-data`), opened
//! with [`Store::open`] by the daemon. WAL journaling, `synchronous = FULL`, foreign keys,
//! versioned migrations ([`schema`]).
//!
//! | module | job |
//! |---|---|
//! | [`model`] | the documents: [`RunStart`], [`RunStop`], [`RunEvent`], [`RunRecord`], filters, pages, audit entries |
//! | [`schema`] | the tables and their migrations (`PRAGMA user_version`) |
//! | `db` | [`Store`]: open, connections, crash recovery |
//! | `runs` | create, read, stop, events, soft delete |
//! | `query` | [`Store::list_runs`] |
//! | [`codec`] | samples ⇄ compact lossless batch blobs |
//! | [`writer`] | [`RunWriter`]: the live run's bounded queue and writer thread |
//! | `samples` | [`SampleReader`], [`Store::for_each_sample`]: streaming reads |
//! | `export` | [`Store::write_csv`], [`Store::write_json`] |
//! | `audit` | the append-only audit log |
//! | [`synthetic`] | realistic samples and scratch directories for tests and benchmarks |
//!
//! # Decisions
//!
//! 1. **Samples in batches.** A row per batch of up to 1000 consecutive samples (run,
//!    batch number, first/last sequence and time, count, codec version, blob), not a row per
//!    sample: one B-tree insert per thousand samples is what makes ≥ 200 000 samples/s
//!    possible. The blob is this crate's own column-wise XOR/delta codec ([`codec`]):
//!    lossless to the bit, about 2× smaller than raw `f64`s on real data, no dependency,
//!    and versioned per row.
//! 2. **Durability.** The writer commits at least every 200 ms; with WAL a committed batch
//!    survives `kill -9` at once, so a crash loses at most the last interval. `synchronous =
//!    FULL` (not the usual `NORMAL`) fsyncs the WAL at each commit, so a power loss loses no
//!    more than a crash; at ≤ 5 commits/s that costs nothing measurable. [`Store::open`]
//!    marks runs left `running`/`queued` as [`RunState::Interrupted`]; their samples stay
//!    readable.
//! 3. **Lossless queue.** [`RunWriter::push`] never blocks and never drops: a full queue or
//!    a failed writer (full disk: [`StoreError::is_disk_full`]) is an error the run task turns
//!    into a fault that stops motion. Samples committed before the failure are kept.
//! 4. **Streaming reads.** [`SampleReader`] runs one short query per batch and holds nothing
//!    open between them, so exports of any length use constant memory and can be read while
//!    the run is being written.
//! 5. **Threads.** [`Store`] is `Clone + Send + Sync`; one mutex-guarded connection writes run
//!    documents and the audit log, a small pool serves reads, and each live run's writer
//!    thread has its own connection (SQLite serialises the commits; writes are short).
//!    Every write transaction is `IMMEDIATE`: it takes the write lock up front and waits
//!    (busy timeout 5 s) instead of failing on a read-to-write upgrade.
//! 6. **Soft delete, audited.** [`Store::soft_delete`] hides a run from lists and appends an
//!    audit entry in the same transaction; the audit table refuses UPDATE and DELETE by
//!    trigger.

mod audit;
pub mod codec;
mod db;
mod error;
mod export;
pub mod model;
pub mod pending_stops;
mod query;
mod runs;
mod samples;
pub mod schema;
pub mod synthetic;
pub mod writer;

pub use audit::MAX_AUDIT_LIMIT;
pub use db::{DB_FILE_NAME, DEFAULT_DATA_DIR, INTERRUPTED_REASON, Store, StoreHealth};
pub use error::{Result, StoreError, StoreErrorKind};
pub use export::{ChunkWriter, csv_header};
pub use model::{
    AuditEntry, AuditRecord, Deletion, Page, RunEvent, RunFilter, RunId, RunRecord, RunStart,
    RunState, RunStop, RunSummary, SampleRange,
};
pub use samples::SampleReader;
pub use writer::{RunWriter, WriterConfig, WriterStats};

#[cfg(test)]
mod tests;
