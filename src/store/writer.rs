//! [`RunWriter`]: the live run's path to the store, through a bounded queue to a thread of
//! its own.
//!
//! **Decision (never block the control loop, never drop).** [`RunWriter::push`] is a
//! `try_send` into a bounded queue: it returns at once, and when the queue is full it
//! returns [`StoreError::QueueFull`] instead of waiting or discarding; the caller must fault
//! the run. Once the writer thread has failed (full disk, I/O error), every further `push`
//! returns that error, so the run task sees it within one sample.
//!
//! **Decision (batching and durability).** The thread packs up to
//! [`WriterConfig::max_batch_samples`] samples per row ([`codec`](super::codec)) and
//! commits all pending rows, events and the run's counters in one transaction at least
//! every [`WriterConfig::commit_interval`] (200 ms). In WAL mode a commit is in the OS's
//! hands at once, so a `kill -9` loses at most the samples of the last interval; with
//! `synchronous = FULL` so does a power loss. Keep the interval well under a second.
//!
//! **Decision (failure).** A commit that fails is rolled back and its samples are kept in
//! memory; the thread retries every interval (space may be freed) and keeps draining the
//! queue. At [`RunWriter::finish`] it tries once more with the stop record; if the samples
//! still cannot be written it records the stop alone and reports how many samples were not
//! stored. If even that fails, the run stays `running` in the file and the next
//! [`Store::open`] marks it interrupted.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rusqlite::Connection;
use serde::Serialize;

use biax_rig::types::Sample;

use super::codec::{CODEC_V1, Encoder};
use super::db::Store;
use super::error::{Result, StoreError};
use super::model::{RunEvent, RunId, RunStart, RunState, RunStop};
use super::runs::{check_stop, insert_event, read_state, write_stop};

/// How a [`RunWriter`] batches and queues. The defaults suit 1 kHz acquisition.
#[derive(Debug, Clone)]
pub struct WriterConfig {
    /// Samples the queue holds before `push` fails (default 8192: 8 s at 1 kHz, far more
    /// than a healthy writer ever lets build up).
    pub queue_capacity: usize,
    /// The longest time samples wait in memory before they are committed (default 200 ms):
    /// what a `kill -9` can lose.
    pub commit_interval: Duration,
    /// Samples packed into one stored batch row (default 1000).
    pub max_batch_samples: usize,
    /// Test knob: let the database grow by only this many pages from its size at start
    /// (`PRAGMA max_page_count` on the writer's connection), to simulate a full disk.
    pub test_disk_limit_extra_pages: Option<u64>,
}

impl Default for WriterConfig {
    fn default() -> Self {
        WriterConfig {
            queue_capacity: 8192,
            commit_interval: Duration::from_millis(200),
            max_batch_samples: 1000,
            test_disk_limit_extra_pages: None,
        }
    }
}

/// The writer's counters, for the run task and the dashboard.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WriterStats {
    /// The run being written.
    pub run: RunId,
    /// Samples accepted by `push`.
    pub samples_pushed: u64,
    /// Samples committed to the database.
    pub samples_stored: u64,
    /// Batch rows committed.
    pub batches_stored: u64,
    /// Events committed.
    pub events_stored: u64,
    /// Transactions committed.
    pub commits: u64,
    /// Samples that were accepted but could not be stored (only after a failure).
    pub samples_unsaved: u64,
    /// The first error the writer met, if any.
    pub error: Option<String>,
    /// True when that error was a full disk.
    pub disk_full: bool,
}

/// What the run task sends the writer thread.
// Samples are nearly every message: boxing them to shrink the rare ones would cost an
// allocation per sample.
#[allow(clippy::large_enum_variant)]
enum Message {
    Sample(Sample),
    Event(RunEvent),
    Finish(RunStop, SyncSender<Result<WriterStats>>),
}

/// State shared between the [`RunWriter`] handle and its thread.
#[derive(Debug, Default)]
struct Shared {
    samples_pushed: AtomicU64,
    samples_stored: AtomicU64,
    batches_stored: AtomicU64,
    events_stored: AtomicU64,
    commits: AtomicU64,
    samples_unsaved: AtomicU64,
    /// Set with the first error, so `push` can check it without locking.
    failed: AtomicBool,
    /// The first error: its message and whether it was a full disk.
    error: Mutex<Option<(String, bool)>>,
    /// Test knob: the thread stops taking messages while set.
    paused: AtomicBool,
    /// Test knob: every write fails as on a full disk while set.
    fail_writes: AtomicBool,
}

impl Shared {
    fn record_error(&self, e: &StoreError) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some((e.to_string(), e.is_disk_full()));
        }
        self.failed.store(true, Ordering::Release);
    }

    fn error(&self) -> Option<(String, bool)> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

/// The live run's handle to the store: owned by the run task. See the module docs.
#[derive(Debug)]
pub struct RunWriter {
    store: Store,
    run: RunId,
    capacity: usize,
    sender: Option<SyncSender<Message>>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Store {
    /// Creates a run from `start` and starts it at once: the usual way a run begins.
    pub fn begin_run(&self, start: &RunStart, config: WriterConfig) -> Result<RunWriter> {
        let run = self.create_run(start)?;
        RunWriter::start(self, run, config)
    }
}

impl RunWriter {
    /// Moves a `queued` run to `running` and starts its writer thread.
    pub fn start(store: &Store, run: RunId, config: WriterConfig) -> Result<RunWriter> {
        if config.queue_capacity == 0 || config.max_batch_samples == 0 {
            return Err(StoreError::InvalidArgument(
                "the writer's queue capacity and batch size must be at least 1".into(),
            ));
        }
        // Starting the run waits for other connections as long as any of the store's
        // statements does (the previous run's writer may still be committing its last batch on
        // a loaded machine); only the writer thread's commits use the short timeout below.
        let conn = store.open_writer_connection()?;
        if let Some(extra) = config.test_disk_limit_extra_pages {
            let pages: i64 = conn
                .pragma_query_value(None, "page_count", |row| row.get(0))
                .map_err(store.sqlite_err("reading the page count"))?;
            let limit = pages + extra as i64;
            conn.pragma_update(None, "max_page_count", limit)
                .map_err(store.sqlite_err("setting the test disk limit"))?;
        }
        let state = read_state(store, &conn, run)?;
        let changed = conn
            .execute(
                "UPDATE runs SET state = 'running', started_at = ?2 \
                 WHERE id = ?1 AND state = 'queued'",
                (run.0, super::model::now_rfc3339()),
            )
            .map_err(store.sqlite_err(format!("starting run {run}")))?;
        if changed != 1 {
            return Err(StoreError::InvalidState {
                run,
                state,
                action: "start it (only a queued run can start)".into(),
            });
        }
        conn.busy_timeout(WRITER_BUSY_TIMEOUT)
            .map_err(store.sqlite_err("setting the writer's busy timeout"))?;
        let (sender, receiver) = mpsc::sync_channel(config.queue_capacity);
        let shared = Arc::new(Shared::default());
        let worker = Worker {
            store: store.clone(),
            run,
            conn,
            config: config.clone(),
            shared: shared.clone(),
            encoder: Encoder::default(),
            batch: Vec::with_capacity(config.max_batch_samples),
            rows: Vec::new(),
            events: Vec::new(),
            next_batch_no: 0,
            busy_retries: 0,
        };
        let thread = std::thread::Builder::new()
            .name(format!("biax-store-run-{run}"))
            .spawn(move || worker.run(receiver))
            .map_err(|source| StoreError::Io {
                context: format!("starting the writer thread of run {run}"),
                path: store.db_path().to_path_buf(),
                source,
            })?;
        Ok(RunWriter {
            store: store.clone(),
            run,
            capacity: config.queue_capacity,
            sender: Some(sender),
            shared,
            thread: Some(thread),
        })
    }

    /// The run being written.
    pub fn run(&self) -> RunId {
        self.run
    }

    /// Queues a sample without blocking. Fails with [`StoreError::QueueFull`] when the
    /// queue is full and with [`StoreError::WriterFailed`] once the writer has failed (a
    /// full disk among them: [`StoreError::is_disk_full`]); either way the sample was not
    /// accepted and the run must be faulted.
    pub fn push(&self, sample: Sample) -> Result<()> {
        self.check_failed()?;
        let sender = self.sender()?;
        // Counted before the send so `samples_stored` never runs ahead of it.
        self.shared.samples_pushed.fetch_add(1, Ordering::Relaxed);
        let refused = match sender.try_send(Message::Sample(sample)) {
            Ok(()) => return Ok(()),
            Err(TrySendError::Full(_)) => StoreError::QueueFull {
                run: self.run,
                capacity: self.capacity,
            },
            Err(TrySendError::Disconnected(_)) => self.stopped(),
        };
        self.shared.samples_pushed.fetch_sub(1, Ordering::Relaxed);
        Err(refused)
    }

    /// Queues a sample, waiting for room: for producers that may run ahead of the store
    /// (imports, a simulation faster than real time, benchmarks), never for the control loop.
    pub fn push_blocking(&self, sample: Sample) -> Result<()> {
        self.check_failed()?;
        let sender = self.sender()?;
        self.shared.samples_pushed.fetch_add(1, Ordering::Relaxed);
        if sender.send(Message::Sample(sample)).is_err() {
            self.shared.samples_pushed.fetch_sub(1, Ordering::Relaxed);
            return Err(self.stopped());
        }
        Ok(())
    }

    /// Queues an event, committed in order with the samples around it. Fails like
    /// [`RunWriter::push`].
    pub fn push_event(&self, event: RunEvent) -> Result<()> {
        self.check_failed()?;
        match self.sender()?.try_send(Message::Event(event)) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => Err(StoreError::QueueFull {
                run: self.run,
                capacity: self.capacity,
            }),
            Err(TrySendError::Disconnected(_)) => Err(self.stopped()),
        }
    }

    /// The writer's first error, if it has failed: poll it each tick if not pushing.
    pub fn error(&self) -> Option<StoreError> {
        self.check_failed().err()
    }

    /// A snapshot of the counters.
    pub fn stats(&self) -> WriterStats {
        stats(self.run, &self.shared)
    }

    /// Flushes every queued sample and event, records the stop, and ends the thread.
    /// Waits for the queue to drain. `Ok` means the stop was recorded; check
    /// [`WriterStats::samples_unsaved`] and [`WriterStats::error`] for samples that could
    /// not be stored. After `finish`, every push fails.
    pub fn finish(&mut self, stop: RunStop) -> Result<WriterStats> {
        check_stop(&stop)?;
        let Some(sender) = self.sender.take() else {
            return Err(self.stopped());
        };
        let (reply_to, reply) = mpsc::sync_channel(1);
        let outcome = match sender.send(Message::Finish(stop.clone(), reply_to)) {
            Ok(()) => reply.recv().map_err(|_| self.stopped()),
            Err(_) => Err(self.stopped()),
        };
        drop(sender);
        if let Ok(Err(StoreError::StopPending { .. })) = &outcome {
            // The thread goes on retrying the stop record until the store takes it; the
            // caller (the control loop's closing task) must not wait for that.
            self.thread = None;
            return outcome.unwrap_or_else(Err);
        }
        self.join();
        match outcome {
            Ok(result) => result,
            Err(thread_gone) => {
                // The thread died (a panic): close the run from here so it is not left open.
                tracing::error!(
                    message = "Store writer thread ended early; closing the run directly.",
                    run = self.run.0,
                    error = %thread_gone
                );
                self.store.stop_run(self.run, &stop)?;
                Err(thread_gone)
            }
        }
    }

    /// Test knob: while set, every write of this run (samples, events, the stop) fails as on
    /// a full disk (`SQLITE_FULL`); cleared, the disk has room again.
    #[doc(hidden)]
    pub fn fail_writes_for_tests(&self, fail: bool) {
        self.shared.fail_writes.store(fail, Ordering::Release);
    }

    /// Test knob: while paused, the writer thread takes nothing from the queue (a stalled
    /// disk), so the queue fills.
    #[doc(hidden)]
    pub fn pause_for_tests(&self, paused: bool) {
        self.shared.paused.store(paused, Ordering::Release);
    }

    fn sender(&self) -> Result<&SyncSender<Message>> {
        self.sender
            .as_ref()
            .ok_or_else(|| StoreError::WriterFailed {
                run: self.run,
                message: "the run is finished; no more samples can be written".into(),
                disk_full: false,
            })
    }

    fn check_failed(&self) -> Result<()> {
        if !self.shared.failed.load(Ordering::Acquire) {
            return Ok(());
        }
        let (message, disk_full) = self
            .shared
            .error()
            .unwrap_or_else(|| ("unknown failure".into(), false));
        Err(StoreError::WriterFailed {
            run: self.run,
            message,
            disk_full,
        })
    }

    fn stopped(&self) -> StoreError {
        self.check_failed()
            .err()
            .unwrap_or(StoreError::WriterFailed {
                run: self.run,
                message: "the writer thread has stopped".into(),
                disk_full: false,
            })
    }

    fn join(&mut self) {
        if let Some(thread) = self.thread.take()
            && thread.join().is_err()
        {
            tracing::error!(message = "Store writer thread panicked.", run = self.run.0);
        }
    }
}

impl Drop for RunWriter {
    /// Dropped without `finish` (the run task panicked or forgot): the thread flushes what
    /// it has and marks the run interrupted, so nothing acquired is lost.
    fn drop(&mut self) {
        self.shared.paused.store(false, Ordering::Release);
        self.sender = None;
        self.join();
    }
}

fn stats(run: RunId, shared: &Shared) -> WriterStats {
    let error = shared.error();
    WriterStats {
        run,
        samples_pushed: shared.samples_pushed.load(Ordering::Relaxed),
        samples_stored: shared.samples_stored.load(Ordering::Relaxed),
        batches_stored: shared.batches_stored.load(Ordering::Relaxed),
        events_stored: shared.events_stored.load(Ordering::Relaxed),
        commits: shared.commits.load(Ordering::Relaxed),
        samples_unsaved: shared.samples_unsaved.load(Ordering::Relaxed),
        disk_full: error.as_ref().is_some_and(|(_, full)| *full),
        error: error.map(|(message, _)| message),
    }
}

/// One encoded batch, waiting for its commit.
struct Row {
    batch_no: i64,
    count: usize,
    first_sequence: u64,
    last_sequence: u64,
    first_time_s: f64,
    last_time_s: f64,
    blob: Vec<u8>,
}

/// The writer thread's state.
struct Worker {
    store: Store,
    run: RunId,
    conn: Connection,
    config: WriterConfig,
    shared: Arc<Shared>,
    encoder: Encoder,
    /// Samples not yet encoded.
    batch: Vec<Sample>,
    /// Encoded batches not yet committed.
    rows: Vec<Row>,
    /// Events not yet committed.
    events: Vec<RunEvent>,
    next_batch_no: i64,
    /// Commits that found the database busy (retried, never a fault).
    busy_retries: u64,
}

/// How long the writer's connection waits for another connection's lock before it gives the
/// thread back to draining its queue (the commit is retried at the next interval).
const WRITER_BUSY_TIMEOUT: Duration = Duration::from_millis(100);

impl Worker {
    fn run(mut self, receiver: Receiver<Message>) {
        // When the oldest uncommitted message must be committed.
        let mut due: Option<Instant> = None;
        loop {
            if self.shared.paused.load(Ordering::Acquire) {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
            let wait = due.map_or(Duration::from_secs(1), |due| {
                due.saturating_duration_since(Instant::now())
            });
            match receiver.recv_timeout(wait) {
                Ok(Message::Sample(sample)) => {
                    self.batch.push(sample);
                    if self.batch.len() >= self.config.max_batch_samples {
                        self.encode_batch();
                    }
                    due.get_or_insert_with(|| Instant::now() + self.config.commit_interval);
                }
                Ok(Message::Event(event)) => {
                    self.events.push(event);
                    due.get_or_insert_with(|| Instant::now() + self.config.commit_interval);
                }
                Ok(Message::Finish(stop, reply)) => {
                    let result = self.close(&stop);
                    let pending = matches!(result, Err(StoreError::StopPending { .. }));
                    // The handle may be gone (finish called from a dropped future): nothing to do.
                    let _ = reply.send(result);
                    if pending {
                        self.retry_stop_until_written(&stop);
                    }
                    return;
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    let stop = RunStop {
                        state: RunState::Interrupted,
                        reason: "the run's writer was dropped without finishing the run".into(),
                        fault: None,
                    };
                    if let Err(e) = self.close_once(&stop) {
                        tracing::error!(
                            message = "Could not close a run whose writer was dropped.",
                            run = self.run.0,
                            error = %e
                        );
                    }
                    return;
                }
            }
            if due.is_some_and(|due| Instant::now() >= due) {
                due = match self.commit(None) {
                    Ok(()) => None,
                    // Kept in memory; retry after another interval.
                    Err(_) => Some(Instant::now() + self.config.commit_interval),
                };
            }
        }
    }

    /// Packs the samples gathered so far into one pending row.
    fn encode_batch(&mut self) {
        let (Some(first), Some(last)) = (self.batch.first(), self.batch.last()) else {
            return;
        };
        let mut blob = Vec::with_capacity(self.batch.len() * 400);
        self.encoder.encode(&self.batch, &mut blob);
        self.rows.push(Row {
            batch_no: self.next_batch_no,
            count: self.batch.len(),
            first_sequence: first.sequence,
            last_sequence: last.sequence,
            first_time_s: first.time_s,
            last_time_s: last.time_s,
            blob,
        });
        self.next_batch_no += 1;
        self.batch.clear();
    }

    /// Commits every pending row and event (and the stop, if given) in one transaction.
    /// On failure nothing is lost from memory and the error is recorded for the handle.
    fn commit(&mut self, stop: Option<&RunStop>) -> Result<()> {
        self.encode_batch();
        if self.rows.is_empty() && self.events.is_empty() && stop.is_none() {
            return Ok(());
        }
        let result = self.write(true, stop).map_err(|e| {
            StoreError::sqlite(
                format!("storing samples of run {}", self.run),
                self.store.db_path(),
                e,
            )
        });
        match result {
            Ok(()) => {
                let samples: usize = self.rows.iter().map(|row| row.count).sum();
                let s = &self.shared;
                s.samples_stored
                    .fetch_add(samples as u64, Ordering::Relaxed);
                s.batches_stored
                    .fetch_add(self.rows.len() as u64, Ordering::Relaxed);
                s.events_stored
                    .fetch_add(self.events.len() as u64, Ordering::Relaxed);
                s.commits.fetch_add(1, Ordering::Relaxed);
                self.rows.clear();
                self.events.clear();
                self.store.note_write_ok();
                Ok(())
            }
            // Another connection holding the write lock (the audit writer, a checkpoint, a
            // tool) is no fault of the run: the rows stay in memory and the next interval
            // retries. Only a failure of the disk or the file faults the run.
            Err(e) if e.is_busy() => {
                self.busy_retries += 1;
                if self.busy_retries.is_power_of_two() {
                    tracing::warn!(
                        message = "The database is busy; the run's samples are kept and the commit retried.",
                        run = self.run.0,
                        retries = self.busy_retries
                    );
                }
                Err(e)
            }
            Err(e) => {
                if !self.shared.failed.load(Ordering::Acquire) {
                    tracing::error!(
                        message = "Store writer failed; the run must be faulted.",
                        run = self.run.0,
                        error = %e
                    );
                }
                self.shared.record_error(&e);
                self.store.note_write_failure(e.to_string());
                Err(e)
            }
        }
    }

    /// [`write_pending`] of the pending rows and events (or none of them), and the stop.
    fn write(&mut self, with_rows: bool, stop: Option<&RunStop>) -> rusqlite::Result<()> {
        if self.shared.fail_writes.load(Ordering::Acquire) {
            return Err(rusqlite::Error::SqliteFailure(
                rusqlite::ffi::Error::new(rusqlite::ffi::SQLITE_FULL),
                Some("database or disk is full (test knob)".into()),
            ));
        }
        if with_rows {
            write_pending(&mut self.conn, self.run, &self.rows, &self.events, stop)
        } else {
            write_pending(&mut self.conn, self.run, &[], &[], stop)
        }
    }

    /// The last commit, with the stop; if the samples cannot be written, the stop alone. A
    /// busy database is waited for (it is no failure). If the stop cannot be written either,
    /// it goes to the pending-stops journal and [`StoreError::StopPending`] is returned.
    fn close(&mut self, stop: &RunStop) -> Result<WriterStats> {
        loop {
            match self.close_once(stop) {
                Err(e) if e.is_busy() => std::thread::sleep(self.config.commit_interval),
                Err(e) => {
                    self.store
                        .pending_stops()
                        .insert(self.run, &self.stop_with_unsaved(stop));
                    return Err(StoreError::StopPending {
                        run: self.run,
                        message: e.to_string(),
                    });
                }
                Ok(stats) => return Ok(stats),
            }
        }
    }

    /// After [`Worker::close`] failed: retries (samples and stop, or the stop alone) until the
    /// store takes it, then forgets the journal's copy. Ends with the process otherwise; the
    /// next start applies the journal.
    fn retry_stop_until_written(&mut self, stop: &RunStop) {
        let mut tries = 0u64;
        loop {
            std::thread::sleep(self.config.commit_interval.max(Duration::from_millis(500)));
            tries += 1;
            if self.close_once(stop).is_ok() {
                self.store.pending_stops().remove(self.run);
                tracing::warn!(
                    message = "The store took the run's stop record after all.",
                    run = self.run.0,
                    tries
                );
                return;
            }
        }
    }

    /// `stop`, its reason saying how many samples could not be stored, if any.
    fn stop_with_unsaved(&self, stop: &RunStop) -> RunStop {
        let unsaved: usize =
            self.rows.iter().map(|row| row.count).sum::<usize>() + self.batch.len();
        let mut stop = stop.clone();
        if unsaved > 0 {
            stop.reason = format!(
                "{} ({unsaved} samples acquired at the end could not be stored)",
                stop.reason
            );
        }
        stop
    }

    /// One try of [`Worker::close`].
    fn close_once(&mut self, stop: &RunStop) -> Result<WriterStats> {
        if let Err(e) = self.commit(Some(stop)) {
            if e.is_busy() {
                return Err(e);
            }
            let unsaved: usize =
                self.rows.iter().map(|row| row.count).sum::<usize>() + self.batch.len();
            let stop = self.stop_with_unsaved(stop);
            self.write(false, Some(&stop)).map_err(|e| {
                StoreError::sqlite(
                    format!("recording the stop of run {}", self.run),
                    self.store.db_path(),
                    e,
                )
            })?;
            self.shared
                .samples_unsaved
                .store(unsaved as u64, Ordering::Relaxed);
            self.rows.clear();
            self.batch.clear();
        }
        self.store.note_write_ok();
        Ok(stats(self.run, &self.shared))
    }
}

/// One transaction: the rows, the run's counters, the events, and the stop if given.
fn write_pending(
    conn: &mut Connection,
    run: RunId,
    rows: &[Row],
    events: &[RunEvent],
    stop: Option<&RunStop>,
) -> rusqlite::Result<()> {
    let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    {
        let mut insert = tx.prepare_cached(
            "INSERT INTO sample_batches (run_id, batch_no, first_sequence, last_sequence, \
             first_time_s, last_time_s, sample_count, codec, data) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
        )?;
        for row in rows {
            insert.execute((
                run.0,
                row.batch_no,
                row.first_sequence as i64,
                row.last_sequence as i64,
                row.first_time_s,
                row.last_time_s,
                row.count as i64,
                i64::from(CODEC_V1),
                &row.blob,
            ))?;
        }
    }
    if let (Some(first), Some(last)) = (rows.first(), rows.last()) {
        let count: usize = rows.iter().map(|row| row.count).sum();
        tx.execute(
            "UPDATE runs SET sample_count = sample_count + ?2, \
             first_sample_time_s = coalesce(first_sample_time_s, ?3), \
             first_sequence = coalesce(first_sequence, ?4), \
             last_sample_time_s = ?5, last_sequence = ?6 WHERE id = ?1",
            (
                run.0,
                count as i64,
                first.first_time_s,
                first.first_sequence as i64,
                last.last_time_s,
                last.last_sequence as i64,
            ),
        )?;
    }
    for event in events {
        insert_event(&tx, run, event)?;
    }
    if let Some(stop) = stop {
        write_stop(&tx, run, stop)?;
    }
    tx.commit()
}
