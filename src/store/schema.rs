//! The database layout and its migrations.
//!
//! The schema version is SQLite's `PRAGMA user_version`. [`MIGRATIONS`]`[i]` takes a
//! database from version `i` to `i + 1`; each runs in its own transaction together with the
//! version bump, so a crash mid-migration leaves the previous version intact. A database
//! newer than [`LATEST_VERSION`] is refused: this code cannot know what the newer one changed.
//! Migrations are append-only: never edit one that has shipped, add the next.

use rusqlite::Connection;

/// Marks a biax store (`PRAGMA application_id`), so tools like `file` can tell it apart.
pub const APPLICATION_ID: i32 = 0x6269_6178; // "biax"

/// The ordered migrations. Index `i` upgrades version `i` to `i + 1`.
pub const MIGRATIONS: &[&str] = &[
    // 1: runs, their tags and events, and samples packed in batches.
    r#"
    CREATE TABLE runs (
        id                  INTEGER PRIMARY KEY AUTOINCREMENT,
        name                TEXT NOT NULL,
        operator            TEXT NOT NULL,
        backend             TEXT NOT NULL,
        state               TEXT NOT NULL CHECK (state IN
                                ('queued','running','done','aborted','faulted','interrupted')),
        created_at          TEXT NOT NULL,
        started_at          TEXT,
        stopped_at          TEXT,
        -- The whole RunStart, as JSON: protocol, rig description, calibrations, specimen.
        start_doc           TEXT NOT NULL,
        stop_reason         TEXT,
        stop_fault          TEXT,
        -- Kept in step with sample_batches by the writer, in the same transactions.
        sample_count        INTEGER NOT NULL DEFAULT 0,
        first_sample_time_s REAL,
        last_sample_time_s  REAL,
        first_sequence      INTEGER,
        last_sequence       INTEGER
    );
    CREATE INDEX runs_state ON runs(state);
    CREATE INDEX runs_created ON runs(created_at);

    CREATE TABLE run_tags (
        run_id INTEGER NOT NULL REFERENCES runs(id),
        tag    TEXT NOT NULL,
        PRIMARY KEY (run_id, tag)
    );
    CREATE INDEX run_tags_tag ON run_tags(tag);

    CREATE TABLE run_events (
        id        INTEGER PRIMARY KEY,
        run_id    INTEGER NOT NULL REFERENCES runs(id),
        time_s    REAL NOT NULL,
        wall_time TEXT NOT NULL,
        kind      TEXT NOT NULL,
        message   TEXT NOT NULL,
        data      TEXT NOT NULL
    );
    CREATE INDEX run_events_run ON run_events(run_id, id);

    -- One row per batch of consecutive samples; `data` is the codec's blob and comes last so
    -- the other columns are read without touching its overflow pages.
    CREATE TABLE sample_batches (
        id             INTEGER PRIMARY KEY,
        run_id         INTEGER NOT NULL REFERENCES runs(id),
        batch_no       INTEGER NOT NULL,
        first_sequence INTEGER NOT NULL,
        last_sequence  INTEGER NOT NULL,
        first_time_s   REAL NOT NULL,
        last_time_s    REAL NOT NULL,
        sample_count   INTEGER NOT NULL,
        codec          INTEGER NOT NULL,
        data           BLOB NOT NULL,
        UNIQUE (run_id, batch_no)
    );
    "#,
    // 2: the append-only audit log; triggers refuse any change to a written entry.
    r#"
    CREATE TABLE audit_log (
        id      INTEGER PRIMARY KEY AUTOINCREMENT,
        time    TEXT NOT NULL,
        who     TEXT NOT NULL,
        action  TEXT NOT NULL,
        target  TEXT NOT NULL,
        outcome TEXT NOT NULL,
        detail  TEXT NOT NULL
    );
    CREATE TRIGGER audit_log_no_update BEFORE UPDATE ON audit_log
        BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
    CREATE TRIGGER audit_log_no_delete BEFORE DELETE ON audit_log
        BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
    "#,
    // 3: soft delete, and an index to find the first batch of a time range quickly.
    r#"
    ALTER TABLE runs ADD COLUMN deleted_at TEXT;
    ALTER TABLE runs ADD COLUMN deleted_by TEXT;
    ALTER TABLE runs ADD COLUMN delete_reason TEXT;
    CREATE INDEX sample_batches_time ON sample_batches(run_id, last_time_s);
    "#,
    // 4: covering indexes that find the first batch of a time or sequence range in one
    // lookup (version 3's time index made SQLite visit every later batch row for batch_no).
    r#"
    DROP INDEX sample_batches_time;
    CREATE INDEX sample_batches_by_time ON sample_batches(run_id, last_time_s, batch_no);
    CREATE INDEX sample_batches_by_sequence ON sample_batches(run_id, last_sequence, batch_no);
    "#,
];

/// The schema version this code writes.
pub const LATEST_VERSION: i64 = MIGRATIONS.len() as i64;

/// What [`migrate`] found and did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Migration {
    /// The database was already at [`LATEST_VERSION`].
    UpToDate,
    /// The database was upgraded from `from` to [`LATEST_VERSION`].
    Upgraded {
        /// The version found.
        from: i64,
    },
    /// The database is newer than this code: nothing was touched.
    TooNew {
        /// The version found.
        found: i64,
    },
}

/// The schema version of an open database.
pub fn version(conn: &Connection) -> rusqlite::Result<i64> {
    conn.pragma_query_value(None, "user_version", |row| row.get(0))
}

/// Brings the database up to `target` (at most [`LATEST_VERSION`]). Exposed for tests that
/// need an old-version database.
pub fn migrate_to(conn: &mut Connection, target: i64) -> rusqlite::Result<Migration> {
    let found = version(conn)?;
    if found > LATEST_VERSION {
        return Ok(Migration::TooNew { found });
    }
    if found >= target {
        return Ok(Migration::UpToDate);
    }
    for (index, sql) in MIGRATIONS
        .iter()
        .enumerate()
        .take(target as usize)
        .skip(found as usize)
    {
        let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
        tx.execute_batch(sql)?;
        // PRAGMA takes no bound parameters; the value is our own integer.
        tx.execute_batch(&format!("PRAGMA user_version = {}", index + 1))?;
        tx.commit()?;
    }
    conn.pragma_update(None, "application_id", APPLICATION_ID)?;
    Ok(Migration::Upgraded { from: found })
}

/// Brings the database up to [`LATEST_VERSION`].
pub fn migrate(conn: &mut Connection) -> rusqlite::Result<Migration> {
    migrate_to(conn, LATEST_VERSION)
}
