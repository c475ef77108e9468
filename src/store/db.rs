//! [`Store`]: the data directory, its SQLite database, connections and crash recovery.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use rusqlite::{Connection, OpenFlags};

use serde::Serialize;

use super::error::{Result, StoreError};
use super::model::{RunId, now_rfc3339};
use super::pending_stops::PendingStops;
use super::schema::{self, LATEST_VERSION, Migration};

/// The database file inside the data directory.
pub const DB_FILE_NAME: &str = "biax.sqlite";

/// The data directory used when none is given.
pub const DEFAULT_DATA_DIR: &str = "./biax-data";

/// Why [`Store::open`] marks a run it finds still `running` or `queued`.
pub const INTERRUPTED_REASON: &str = "daemon stopped without closing the run (crash or kill)";

/// How long a connection waits for another connection's write lock before failing. Writes
/// are short (one batch commit), so this is only ever reached if something is stuck.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// Read connections kept open for reuse.
const READ_POOL_SIZE: usize = 4;

/// The run store: one SQLite database in a data directory. Cheap to clone (an `Arc`); every
/// method is blocking and safe to call from several threads (call it from `spawn_blocking`
/// or a dedicated thread in async code).
///
/// Writes of run documents, events and the audit log go through one connection behind a
/// mutex; reads take a connection from a small pool (WAL lets them run beside the writes);
/// each live run's [`RunWriter`](super::RunWriter) has a connection of its own.
#[derive(Debug, Clone)]
pub struct Store {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    data_dir: PathBuf,
    db_path: PathBuf,
    read_only: bool,
    /// The one connection for run documents, events and audit entries.
    write: Mutex<Connection>,
    /// Idle read connections.
    readers: Mutex<Vec<Connection>>,
    /// Runs found still open at [`Store::open`] and marked interrupted.
    interrupted_at_open: Vec<RunId>,
    /// Stop records the database has not taken yet.
    pending_stops: PendingStops,
    /// The last write that failed for want of space or an I/O error, until one succeeds.
    write_failure: Mutex<Option<String>>,
}

/// Whether the store can be written, for `/healthz`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StoreHealth {
    /// False while the last attempt to write failed (full disk, file-size limit, I/O).
    pub writable: bool,
    /// That failure.
    pub last_error: Option<String>,
    /// Runs whose stop record waits for the database (kept in `pending-stops.json`).
    pub pending_stops: Vec<i64>,
}

impl Store {
    /// Opens (creating if needed) the store in `data_dir`: creates the directory and
    /// `biax.sqlite`, sets WAL mode and `synchronous = FULL`, runs the migrations, and marks
    /// every run still `running` or `queued` as `interrupted` (see
    /// [`Store::interrupted_at_open`]). Only the daemon should open a store this way: the
    /// recovery assumes nobody else is writing. Tools use [`Store::open_read_only`].
    pub fn open(data_dir: &Path) -> Result<Store> {
        let created = !data_dir.exists();
        std::fs::create_dir_all(data_dir).map_err(|source| StoreError::Io {
            context: "creating the data directory".into(),
            path: data_dir.to_path_buf(),
            source,
        })?;
        let db_path = data_dir.join(DB_FILE_NAME);
        make_private(data_dir, created, &db_path)?;
        let mut conn = open_connection(&db_path, false)?;
        let err = |context: &str| {
            let path = db_path.clone();
            let context = context.to_owned();
            move |e| StoreError::sqlite(context.clone(), &path, e)
        };
        match schema::migrate(&mut conn).map_err(err("migrating the schema"))? {
            Migration::TooNew { found } => {
                return Err(StoreError::SchemaTooNew {
                    path: db_path,
                    found,
                    supported: LATEST_VERSION,
                });
            }
            Migration::Upgraded { from } => {
                tracing::info!(
                    message = "Run store schema migrated.",
                    path = %db_path.display(),
                    from,
                    to = LATEST_VERSION
                );
            }
            Migration::UpToDate => {}
        }
        let pending = PendingStops::open(data_dir, true);
        let (interrupted, closed_late) =
            mark_interrupted(&mut conn, &pending).map_err(err("marking interrupted runs"))?;
        for run in &closed_late {
            pending.remove(*run);
            tracing::warn!(
                message = "A run's stop record had not reached the database before the daemon stopped; recorded now with its reason.",
                run = run.0
            );
        }
        for run in &interrupted {
            tracing::warn!(
                message = "Run was still open when the store was opened; marked interrupted.",
                run = run.0,
                path = %db_path.display()
            );
        }
        Ok(Store::from_parts(
            data_dir,
            db_path,
            conn,
            false,
            interrupted,
            pending,
        ))
    }

    /// Opens an existing store for reading only (exports, inspection), without migrating or
    /// recovering anything: safe while the daemon has the store open. Refuses a database
    /// whose schema is not exactly this code's.
    pub fn open_read_only(data_dir: &Path) -> Result<Store> {
        let db_path = data_dir.join(DB_FILE_NAME);
        if !db_path.is_file() {
            return Err(StoreError::Io {
                context: "opening the run store for reading".into(),
                path: db_path,
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let conn = open_connection(&db_path, true)?;
        let found = schema::version(&conn)
            .map_err(|e| StoreError::sqlite("reading the schema version", &db_path, e))?;
        if found > LATEST_VERSION {
            return Err(StoreError::SchemaTooNew {
                path: db_path,
                found,
                supported: LATEST_VERSION,
            });
        }
        if found < LATEST_VERSION {
            return Err(StoreError::InvalidArgument(format!(
                "{} has schema version {found}, older than this biax's {LATEST_VERSION}: start \
                 the daemon on it once to migrate it, then read it",
                db_path.display()
            )));
        }
        let pending = PendingStops::open(data_dir, false);
        Ok(Store::from_parts(
            data_dir,
            db_path,
            conn,
            true,
            Vec::new(),
            pending,
        ))
    }

    fn from_parts(
        data_dir: &Path,
        db_path: PathBuf,
        conn: Connection,
        read_only: bool,
        interrupted_at_open: Vec<RunId>,
        pending_stops: PendingStops,
    ) -> Store {
        Store {
            inner: Arc::new(Inner {
                data_dir: data_dir.to_path_buf(),
                db_path,
                read_only,
                write: Mutex::new(conn),
                readers: Mutex::new(Vec::new()),
                interrupted_at_open,
                pending_stops,
                write_failure: Mutex::new(None),
            }),
        }
    }

    /// Stop records waiting for the database (see [`super::pending_stops`]).
    pub(crate) fn pending_stops(&self) -> &PendingStops {
        &self.inner.pending_stops
    }

    /// Notes a write that failed for want of space or by I/O (not a busy database).
    pub(crate) fn note_write_failure(&self, message: String) {
        *lock(&self.inner.write_failure) = Some(message);
    }

    /// Notes a write that succeeded: the store is writable again.
    pub(crate) fn note_write_ok(&self) {
        let mut g = lock(&self.inner.write_failure);
        if g.is_some() {
            *g = None;
        }
    }

    /// Whether the store can be written now, and what waits for it.
    pub fn health(&self) -> StoreHealth {
        let last_error = lock(&self.inner.write_failure).clone();
        let pending_stops: Vec<i64> = self
            .inner
            .pending_stops
            .list()
            .iter()
            .map(|p| p.run)
            .collect();
        StoreHealth {
            writable: last_error.is_none() && pending_stops.is_empty(),
            last_error,
            pending_stops,
        }
    }

    /// The data directory.
    pub fn data_dir(&self) -> &Path {
        &self.inner.data_dir
    }

    /// The database file.
    pub fn db_path(&self) -> &Path {
        &self.inner.db_path
    }

    /// The runs that [`Store::open`] found still `running` or `queued` and marked
    /// `interrupted`, oldest first.
    pub fn interrupted_at_open(&self) -> &[RunId] {
        &self.inner.interrupted_at_open
    }

    /// Wraps an SQLite error with what was being done.
    pub(crate) fn sqlite_err(
        &self,
        context: impl Into<String>,
    ) -> impl Fn(rusqlite::Error) -> StoreError + '_ {
        let context = context.into();
        move |e| StoreError::sqlite(context.clone(), &self.inner.db_path, e)
    }

    /// Runs `f` on the write connection (one at a time).
    pub(crate) fn with_write<T>(&self, f: impl FnOnce(&mut Connection) -> Result<T>) -> Result<T> {
        let mut conn = lock(&self.inner.write);
        f(&mut conn)
    }

    /// Runs `f` on a pooled read connection.
    pub(crate) fn with_read<T>(&self, f: impl FnOnce(&Connection) -> Result<T>) -> Result<T> {
        let pooled = lock(&self.inner.readers).pop();
        let conn = match pooled {
            Some(conn) => conn,
            None => open_connection(&self.inner.db_path, true)?,
        };
        let result = f(&conn);
        let mut readers = lock(&self.inner.readers);
        if readers.len() < READ_POOL_SIZE {
            readers.push(conn);
        }
        result
    }

    /// A fresh read-write connection for a live run's writer thread.
    pub(crate) fn open_writer_connection(&self) -> Result<Connection> {
        if self.inner.read_only {
            return Err(StoreError::InvalidArgument(format!(
                "{} was opened read-only: runs cannot be written",
                self.inner.db_path.display()
            )));
        }
        open_connection(&self.inner.db_path, false)
    }
}

/// The data directory is the operator's alone (0700, when the store creates it; an existing
/// one that others can read is reported, not changed, since it may be shared on purpose) and
/// so is the database (0600): runs, the audit log and the admin token are not for other
/// users of the machine. The database
/// file is created here, before SQLite opens it, because SQLite gives its `-wal` and `-shm`
/// files the database file's permissions; an older store's files are tightened in place.
fn make_private(data_dir: &Path, created: bool, db_path: &Path) -> Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
        let io = |context: &str, path: &Path| {
            let context = context.to_owned();
            let path = path.to_path_buf();
            move |source| StoreError::Io {
                context: context.clone(),
                path: path.clone(),
                source,
            }
        };
        if created {
            std::fs::set_permissions(data_dir, std::fs::Permissions::from_mode(0o700))
                .map_err(io("making the data directory private (0700)", data_dir))?;
        } else if let Ok(meta) = std::fs::metadata(data_dir)
            && meta.permissions().mode() & 0o077 != 0
        {
            tracing::warn!(
                message = "The data directory can be read by other users; `chmod 700` it unless that is meant.",
                path = %data_dir.display(),
                mode = format!("{:o}", meta.permissions().mode() & 0o777)
            );
        }
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .mode(0o600)
            .open(db_path)
            .map_err(io("creating the database file", db_path))?;
        for suffix in ["", "-wal", "-shm"] {
            let path = PathBuf::from(format!("{}{suffix}", db_path.display()));
            if path.exists() {
                std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
                    .map_err(io("making the database private (0600)", &path))?;
            }
        }
    }
    #[cfg(not(unix))]
    let _ = (data_dir, created, db_path);
    Ok(())
}

/// Locks a mutex, recovering from poisoning: a panic elsewhere never leaves a connection in
/// a half-written transaction (rusqlite rolls back on drop), so the data behind it is sound.
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Opens one connection with the store's settings.
fn open_connection(db_path: &Path, read_only: bool) -> Result<Connection> {
    let flags = if read_only {
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX
    } else {
        OpenFlags::SQLITE_OPEN_READ_WRITE
            | OpenFlags::SQLITE_OPEN_CREATE
            | OpenFlags::SQLITE_OPEN_NO_MUTEX
    };
    let err = |context: &str| {
        let context = context.to_owned();
        move |e| StoreError::sqlite(context.clone(), db_path, e)
    };
    let conn = Connection::open_with_flags(db_path, flags).map_err(err("opening the database"))?;
    conn.busy_timeout(BUSY_TIMEOUT)
        .map_err(err("setting the busy timeout"))?;
    if !read_only {
        // Large pages suit the sample blobs (fewer overflow pages per batch); this only
        // takes effect when the file is created, before WAL mode is set.
        conn.pragma_update(None, "page_size", 16384)
            .map_err(err("setting the page size"))?;
        let mode: String = conn
            .pragma_update_and_check(None, "journal_mode", "wal", |row| row.get(0))
            .map_err(err("setting WAL mode"))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError::InvalidArgument(format!(
                "{} cannot use WAL journaling (got `{mode}`): is it on a network file system?",
                db_path.display()
            )));
        }
        // Keep the WAL file from staying huge after a burst of writes.
        conn.pragma_update(None, "journal_size_limit", 64 * 1024 * 1024)
            .map_err(err("limiting the WAL size"))?;
    }
    // WAL + FULL: a commit survives a process crash at once (it is in the WAL file) and a
    // power loss too (the WAL is fsynced at each commit). NORMAL would skip that fsync and
    // could lose everything since the last checkpoint (up to 16 MB of WAL, ~50 s at 1 kHz)
    // on power loss; with the writer committing at most 5 times a second, the fsync costs
    // no measurable ingest rate (see benches/store_ingest.rs).
    conn.pragma_update(None, "synchronous", "FULL")
        .map_err(err("setting synchronous"))?;
    conn.pragma_update(None, "foreign_keys", true)
        .map_err(err("enabling foreign keys"))?;
    Ok(conn)
}

/// Closes every run left `running` or `queued`: with the stop record waiting in the journal
/// if there is one (the real reason: a full disk, an abort), as interrupted otherwise, each
/// with an event saying so. Returns (interrupted, closed from the journal).
fn mark_interrupted(
    conn: &mut Connection,
    pending: &PendingStops,
) -> rusqlite::Result<(Vec<RunId>, Vec<RunId>)> {
    let now = now_rfc3339();
    let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    let mut closed_late = Vec::new();
    for p in pending.list() {
        let run = RunId(p.run);
        let changed = tx.execute(
            "UPDATE runs SET state = ?2, stop_reason = ?3, stop_fault = ?4, stopped_at = ?5 \
             WHERE id = ?1 AND state IN ('running', 'queued')",
            (
                p.run,
                p.stop.state.key(),
                &p.stop.reason,
                &p.stop.fault,
                &now,
            ),
        )?;
        if changed == 1 {
            tx.execute(
                "INSERT INTO run_events (run_id, time_s, wall_time, kind, message, data) \
                 VALUES (?1, coalesce((SELECT last_sample_time_s FROM runs WHERE id = ?1), 0.0), \
                 ?2, 'stop_recorded_late', ?3, 'null')",
                (
                    p.run,
                    &now,
                    "the stop record could not be written before the daemon stopped (the store \
                     was full or failing); recorded at the next start from pending-stops.json",
                ),
            )?;
        }
        // Written now, or the database had it already: either way it is done.
        closed_late.push(run);
    }
    let runs: Vec<(RunId, f64)> = {
        let mut stmt = tx.prepare(
            "UPDATE runs SET state = 'interrupted', stop_reason = ?1, stop_fault = NULL, \
             stopped_at = ?2 WHERE state IN ('running', 'queued') \
             RETURNING id, coalesce(last_sample_time_s, 0.0)",
        )?;
        let rows = stmt.query_map((INTERRUPTED_REASON, &now), |row| {
            Ok((RunId(row.get(0)?), row.get(1)?))
        })?;
        rows.collect::<rusqlite::Result<_>>()?
    };
    for (run, last_time_s) in &runs {
        tx.execute(
            "INSERT INTO run_events (run_id, time_s, wall_time, kind, message, data) \
             VALUES (?1, ?2, ?3, 'interrupted', ?4, 'null')",
            (run.0, last_time_s, &now, INTERRUPTED_REASON),
        )?;
    }
    tx.commit()?;
    let mut runs: Vec<RunId> = runs.into_iter().map(|(run, _)| run).collect();
    runs.sort();
    Ok((runs, closed_late))
}
