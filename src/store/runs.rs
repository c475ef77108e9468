//! Run documents: create, read, stop, events, soft delete.

use rusqlite::{Connection, OptionalExtension, Row};

use super::audit::insert_audit;
use super::db::Store;
use super::error::{Result, StoreError};
use super::model::{
    AuditEntry, Deletion, RunEvent, RunId, RunRecord, RunStart, RunState, RunStop, now_rfc3339,
};

/// The columns [`record_from_row`] reads, in order.
pub(crate) const RECORD_COLUMNS: &str = "id, state, created_at, started_at, stopped_at, \
     start_doc, stop_reason, stop_fault, sample_count, first_sample_time_s, last_sample_time_s, \
     first_sequence, last_sequence, deleted_at, deleted_by, delete_reason";

impl Store {
    /// Creates a run in state `queued` from its start document.
    pub fn create_run(&self, start: &RunStart) -> Result<RunId> {
        let doc = serde_json::to_string(start).map_err(|source| StoreError::Json {
            context: format!("encoding the start document of run `{}`", start.name),
            source,
        })?;
        self.with_write(|conn| {
            let err = self.sqlite_err(format!("creating run `{}`", start.name));
            let tx = conn
                .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
                .map_err(&err)?;
            tx.execute(
                "INSERT INTO runs (name, operator, backend, state, created_at, start_doc) \
                 VALUES (?1, ?2, ?3, 'queued', ?4, ?5)",
                (
                    &start.name,
                    &start.operator,
                    &start.backend,
                    now_rfc3339(),
                    &doc,
                ),
            )
            .map_err(&err)?;
            let run = RunId(tx.last_insert_rowid());
            for tag in &start.tags {
                tx.execute(
                    "INSERT OR IGNORE INTO run_tags (run_id, tag) VALUES (?1, ?2)",
                    (run.0, tag),
                )
                .map_err(&err)?;
            }
            tx.commit().map_err(&err)?;
            Ok(run)
        })
    }

    /// Everything known of a run, deleted or not.
    pub fn get_run(&self, run: RunId) -> Result<RunRecord> {
        self.with_read(|conn| read_record(self, conn, run))
    }

    /// The run's state (cheaper than [`Store::get_run`]).
    pub fn run_state(&self, run: RunId) -> Result<RunState> {
        self.with_read(|conn| read_state(self, conn, run))
    }

    /// Records how a run ended, for a run with no live writer (a queued run that never
    /// started, or cleanup after a writer thread died). Live runs end with
    /// [`RunWriter::finish`](super::RunWriter::finish) instead, which flushes the samples.
    pub fn stop_run(&self, run: RunId, stop: &RunStop) -> Result<()> {
        check_stop(stop)?;
        let result = self.stop_run_once(run, stop);
        // A store that cannot take the stop (full disk) keeps it in the journal, so a restart
        // records the real reason instead of "interrupted".
        if let Err(e) = &result
            && matches!(e, StoreError::DiskFull { .. } | StoreError::Sqlite { .. })
        {
            self.note_write_failure(e.to_string());
            self.pending_stops().insert(run, stop);
        }
        result
    }

    fn stop_run_once(&self, run: RunId, stop: &RunStop) -> Result<()> {
        self.with_write(|conn| {
            let state = read_state(self, conn, run)?;
            if state.is_terminal() {
                return Err(StoreError::InvalidState {
                    run,
                    state,
                    action: "stop it again".into(),
                });
            }
            let tx = conn
                .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
                .map_err(self.sqlite_err(format!("stopping run {run}")))?;
            write_stop(&tx, run, stop).map_err(self.sqlite_err(format!("stopping run {run}")))?;
            tx.commit()
                .map_err(self.sqlite_err(format!("stopping run {run}")))?;
            Ok(())
        })
    }

    /// Appends an event to a run that has no live writer (live runs use
    /// [`RunWriter::push_event`](super::RunWriter::push_event), which keeps events in order
    /// with the samples).
    pub fn append_event(&self, run: RunId, event: &RunEvent) -> Result<()> {
        self.with_write(|conn| {
            read_state(self, conn, run)?;
            insert_event(conn, run, event)
                .map_err(self.sqlite_err(format!("appending an event to run {run}")))?;
            Ok(())
        })
    }

    /// The run's events, in the order they were recorded.
    pub fn events(&self, run: RunId) -> Result<Vec<RunEvent>> {
        let mut events = Vec::new();
        self.for_each_event(run, |event| {
            events.push(event);
            Ok::<(), StoreError>(())
        })?;
        Ok(events)
    }

    /// Visits the run's events in order without collecting them.
    pub fn for_each_event<E: From<StoreError>>(
        &self,
        run: RunId,
        mut visit: impl FnMut(RunEvent) -> Result<(), E>,
    ) -> Result<(), E> {
        self.with_read(|conn| {
            read_state(self, conn, run)?;
            let err = self.sqlite_err(format!("reading the events of run {run}"));
            let mut stmt = conn
                .prepare_cached(
                    "SELECT time_s, wall_time, kind, message, data FROM run_events \
                     WHERE run_id = ?1 ORDER BY id",
                )
                .map_err(&err)?;
            let mut rows = stmt.query([run.0]).map_err(&err)?;
            let mut outcome = Ok(());
            while let Some(row) = rows.next().map_err(&err)? {
                let data: String = row.get(4).map_err(&err)?;
                let data = serde_json::from_str(&data).map_err(|e| StoreError::Corrupt {
                    run,
                    detail: format!("event data is not JSON: {e}"),
                })?;
                let event = RunEvent {
                    time_s: row.get(0).map_err(&err)?,
                    wall_time: row.get(1).map_err(&err)?,
                    kind: row.get(2).map_err(&err)?,
                    message: row.get(3).map_err(&err)?,
                    data,
                };
                if let Err(e) = visit(event) {
                    outcome = Err(e);
                    break;
                }
            }
            Ok(outcome)
        })?
    }

    /// Soft-deletes a run: it disappears from [`Store::list_runs`] unless `include_deleted`,
    /// its data stays, and an audit entry (`DELETE /runs/{id}`, who, why, outcome) is
    /// appended in the same transaction. Refused for a run that is still queued or running,
    /// or already deleted; refusals are audited too, so the API must not audit this again.
    pub fn soft_delete(&self, run: RunId, who: &str, reason: &str) -> Result<()> {
        let entry = |outcome: String| AuditEntry {
            who: who.to_owned(),
            action: format!("DELETE /runs/{run}"),
            target: format!("run {run}"),
            outcome,
            detail: serde_json::json!({ "reason": reason }),
        };
        let result = self.with_write(|conn| {
            let state = read_state(self, conn, run)?;
            if !state.is_terminal() {
                return Err(StoreError::InvalidState {
                    run,
                    state,
                    action: "delete it while it may still acquire; stop it first".into(),
                });
            }
            let err = self.sqlite_err(format!("deleting run {run}"));
            let tx = conn
                .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
                .map_err(&err)?;
            let changed = tx
                .execute(
                    "UPDATE runs SET deleted_at = ?2, deleted_by = ?3, delete_reason = ?4 \
                     WHERE id = ?1 AND deleted_at IS NULL",
                    (run.0, now_rfc3339(), who, reason),
                )
                .map_err(&err)?;
            if changed == 0 {
                return Err(StoreError::AlreadyDeleted(run));
            }
            insert_audit(&tx, &entry("ok".into())).map_err(&err)?;
            tx.commit().map_err(&err)?;
            Ok(())
        });
        if let Err(e) = &result {
            // The refusal goes to the log too; if even that fails, the first error matters more.
            if let Err(audit_error) = self.audit_append(&entry(format!("refused: {e}"))) {
                tracing::warn!(
                    message = "Could not audit a refused delete.",
                    run = run.0,
                    %audit_error
                );
            }
        }
        result
    }
}

/// Refuses a stop whose state is not terminal.
pub(crate) fn check_stop(stop: &RunStop) -> Result<()> {
    if stop.state.is_terminal() {
        Ok(())
    } else {
        Err(StoreError::InvalidArgument(format!(
            "a run cannot stop in state `{}`: use done, aborted, faulted or interrupted",
            stop.state
        )))
    }
}

/// Writes the stop (state, reason, fault, time) of a run that is not yet terminal.
pub(crate) fn write_stop(conn: &Connection, run: RunId, stop: &RunStop) -> rusqlite::Result<()> {
    conn.execute(
        "UPDATE runs SET state = ?2, stop_reason = ?3, stop_fault = ?4, stopped_at = ?5 \
         WHERE id = ?1 AND state IN ('queued', 'running')",
        (
            run.0,
            stop.state.key(),
            &stop.reason,
            &stop.fault,
            now_rfc3339(),
        ),
    )?;
    Ok(())
}

/// Inserts one event.
pub(crate) fn insert_event(
    conn: &Connection,
    run: RunId,
    event: &RunEvent,
) -> rusqlite::Result<()> {
    let mut stmt = conn.prepare_cached(
        "INSERT INTO run_events (run_id, time_s, wall_time, kind, message, data) \
         VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
    )?;
    stmt.execute((
        run.0,
        event.time_s,
        &event.wall_time,
        &event.kind,
        &event.message,
        event.data.to_string(),
    ))?;
    Ok(())
}

/// The state of a run, or `NotFound`.
pub(crate) fn read_state(store: &Store, conn: &Connection, run: RunId) -> Result<RunState> {
    let state: Option<String> = conn
        .query_row("SELECT state FROM runs WHERE id = ?1", [run.0], |row| {
            row.get(0)
        })
        .optional()
        .map_err(store.sqlite_err(format!("reading run {run}")))?;
    let state = state.ok_or(StoreError::NotFound(run))?;
    state
        .parse()
        .map_err(|detail| StoreError::Corrupt { run, detail })
}

/// The full record of a run, or `NotFound`.
pub(crate) fn read_record(store: &Store, conn: &Connection, run: RunId) -> Result<RunRecord> {
    let sql = format!("SELECT {RECORD_COLUMNS} FROM runs WHERE id = ?1");
    let record = conn
        .query_row(&sql, [run.0], |row| Ok(record_from_row(row)))
        .optional()
        .map_err(store.sqlite_err(format!("reading run {run}")))?;
    record.ok_or(StoreError::NotFound(run))?
}

/// Builds a record from a row of [`RECORD_COLUMNS`].
pub(crate) fn record_from_row(row: &Row<'_>) -> Result<RunRecord> {
    let id = RunId(row.get(0).map_err(row_err)?);
    let get_err = |e: rusqlite::Error| StoreError::Corrupt {
        run: id,
        detail: format!("unreadable column: {e}"),
    };
    let state: String = row.get(1).map_err(get_err)?;
    let state: RunState = state
        .parse()
        .map_err(|detail| StoreError::Corrupt { run: id, detail })?;
    let start_doc: String = row.get(5).map_err(get_err)?;
    let start: RunStart = serde_json::from_str(&start_doc).map_err(|e| StoreError::Corrupt {
        run: id,
        detail: format!("start document: {e}"),
    })?;
    let stop_reason: Option<String> = row.get(6).map_err(get_err)?;
    let stop = match (state.is_terminal(), stop_reason) {
        (true, reason) => Some(RunStop {
            state,
            reason: reason.unwrap_or_default(),
            fault: row.get(7).map_err(get_err)?,
        }),
        (false, _) => None,
    };
    let deleted_at: Option<String> = row.get(13).map_err(get_err)?;
    let deletion = match deleted_at {
        Some(at) => Some(Deletion {
            at,
            by: row
                .get::<_, Option<String>>(14)
                .map_err(get_err)?
                .unwrap_or_default(),
            reason: row
                .get::<_, Option<String>>(15)
                .map_err(get_err)?
                .unwrap_or_default(),
        }),
        None => None,
    };
    let count: i64 = row.get(8).map_err(get_err)?;
    Ok(RunRecord {
        id,
        state,
        created_at: row.get(2).map_err(get_err)?,
        started_at: row.get(3).map_err(get_err)?,
        stopped_at: row.get(4).map_err(get_err)?,
        start,
        stop,
        sample_count: count.max(0) as u64,
        first_sample_time_s: row.get(9).map_err(get_err)?,
        last_sample_time_s: row.get(10).map_err(get_err)?,
        first_sequence: row
            .get::<_, Option<i64>>(11)
            .map_err(get_err)?
            .map(|s| s as u64),
        last_sequence: row
            .get::<_, Option<i64>>(12)
            .map_err(get_err)?
            .map(|s| s as u64),
        deleted: deletion.is_some(),
        deletion,
    })
}

/// A runs row whose id cannot be read: the table itself is damaged.
fn row_err(e: rusqlite::Error) -> StoreError {
    StoreError::Corrupt {
        run: RunId(0),
        detail: format!("a runs row has no readable id: {e}"),
    }
}
