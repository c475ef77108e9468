//! The audit log's one writer: HTTP handlers hand entries to a bounded queue; one thread
//! commits them in batches (everything queued, up to [`MAX_BATCH`] rows, in one transaction).
//!
//! **Why a queue and one writer.** A request that writes its own audit row on a blocking task
//! of its own lets a flood of requests occupy the blocking pool and the database's write lock
//! (one commit, one fsync per request): an outside probe made 268 000 rows in 10 s that way and
//! faulted a run with "database is locked". Here a flood costs one transaction per batch, the
//! thread count is one, and a busy database is retried, never dropped.
//!
//! **Who is written.** Callers with a valid token (and the e-stop, which anyone may press) are
//! written row by row. Requests without a valid token are not: they are counted
//! ([`crate::metrics::Metrics::http_unauthenticated`]) and logged at most once per
//! [`REFUSED_LOG_INTERVAL`] with the count, so an anonymous client cannot grow the database.
//!
//! **Backpressure.** [`AuditSink::record`] waits for room when the queue is full, so a flood of
//! authenticated requests slows down its own senders instead of losing rows;
//! [`AuditSink::try_record`] (the e-stop's path, which must never wait) counts a drop instead.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, oneshot};

use crate::store::{AuditEntry, Store};

/// Entries waiting for the writer before [`AuditSink::record`] waits.
pub const QUEUE_CAPACITY: usize = 4096;

/// The most rows one transaction commits.
pub const MAX_BATCH: usize = 1000;

/// How often a refused (unauthenticated) request is logged at most.
pub const REFUSED_LOG_INTERVAL: Duration = Duration::from_secs(10);

/// How long the writer waits before retrying a batch the database refused.
const RETRY_DELAY: Duration = Duration::from_millis(200);

enum Message {
    Entry(AuditEntry),
    /// Answered once everything queued before it is committed (or given up on).
    Flush(oneshot::Sender<()>),
}

/// The audit writer's counters, for `/metrics`.
#[derive(Debug, Default)]
pub struct AuditStats {
    /// Rows committed.
    pub rows_written: AtomicU64,
    /// Transactions committed.
    pub commits: AtomicU64,
    /// Batches the database refused (retried).
    pub write_errors: AtomicU64,
    /// Entries dropped because the queue was full on a path that must not wait.
    pub dropped: AtomicU64,
}

/// The handle the HTTP layer holds. Cheap to clone.
#[derive(Debug, Clone)]
pub struct AuditSink {
    tx: mpsc::Sender<Message>,
    stats: Arc<AuditStats>,
}

impl std::fmt::Debug for Message {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Message::Entry(e) => f.debug_tuple("Entry").field(&e.action).finish(),
            Message::Flush(_) => f.write_str("Flush"),
        }
    }
}

impl AuditSink {
    /// Starts the writer thread on `store`.
    pub fn start(store: Store) -> std::io::Result<AuditSink> {
        let (tx, rx) = mpsc::channel(QUEUE_CAPACITY);
        let stats = Arc::new(AuditStats::default());
        let thread_stats = stats.clone();
        std::thread::Builder::new()
            .name("biax-audit".into())
            .spawn(move || write_loop(store, rx, &thread_stats))?;
        Ok(AuditSink { tx, stats })
    }

    /// Queues an entry, waiting for room if the queue is full (backpressure on the caller).
    pub async fn record(&self, entry: AuditEntry) {
        if self.tx.send(Message::Entry(entry)).await.is_err() {
            self.stats.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Queues an entry without waiting; a full queue drops it and counts the drop.
    pub fn try_record(&self, entry: AuditEntry) {
        if let Err(e) = self.tx.try_send(Message::Entry(entry)) {
            self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                message = "Audit queue full; an entry was dropped.",
                error = %e
            );
        }
    }

    /// Waits until every entry queued so far has been committed (or the writer gave up on
    /// it), for at most `wait`.
    pub async fn flush(&self, wait: Duration) -> bool {
        let (tx, rx) = oneshot::channel();
        let sent = tokio::time::timeout(wait, self.tx.send(Message::Flush(tx))).await;
        if !matches!(sent, Ok(Ok(()))) {
            return false;
        }
        tokio::time::timeout(wait, rx).await.is_ok()
    }

    /// The writer's counters.
    pub fn stats(&self) -> &AuditStats {
        &self.stats
    }
}

/// The writer thread: take everything queued, commit it as one batch, repeat.
fn write_loop(store: Store, mut rx: mpsc::Receiver<Message>, stats: &AuditStats) {
    let mut batch: Vec<AuditEntry> = Vec::with_capacity(MAX_BATCH);
    let mut flushes: Vec<oneshot::Sender<()>> = Vec::new();
    while let Some(first) = rx.blocking_recv() {
        let mut next = Some(first);
        while let Some(msg) = next.take() {
            match msg {
                Message::Entry(e) => batch.push(e),
                Message::Flush(reply) => flushes.push(reply),
            }
            if batch.len() < MAX_BATCH {
                next = rx.try_recv().ok();
            }
        }
        commit_with_retry(&store, &batch, stats);
        batch.clear();
        for reply in flushes.drain(..) {
            let _ = reply.send(());
        }
    }
}

/// Commits a batch, retrying while the database refuses it. A batch is given up on (and
/// logged with its size) only when the store cannot be written at all for a minute, so that
/// a full disk does not make the queue, and so the callers of `record`, wait forever.
fn commit_with_retry(store: &Store, batch: &[AuditEntry], stats: &AuditStats) {
    if batch.is_empty() {
        return;
    }
    let give_up = Instant::now() + Duration::from_secs(60);
    loop {
        match store.audit_append_batch(batch) {
            Ok(()) => {
                stats
                    .rows_written
                    .fetch_add(batch.len() as u64, Ordering::Relaxed);
                stats.commits.fetch_add(1, Ordering::Relaxed);
                return;
            }
            Err(e) => {
                let first = stats.write_errors.fetch_add(1, Ordering::Relaxed) == 0;
                if Instant::now() >= give_up {
                    tracing::error!(
                        message = "Writing the audit log failed for a minute; these entries are lost.",
                        entries = batch.len(),
                        error = %e
                    );
                    stats
                        .dropped
                        .fetch_add(batch.len() as u64, Ordering::Relaxed);
                    return;
                }
                if first {
                    tracing::warn!(message = "Writing the audit log failed; retrying.", error = %e);
                }
                std::thread::sleep(RETRY_DELAY);
            }
        }
    }
}

/// Logs refused requests at most once per [`REFUSED_LOG_INTERVAL`], with how many there were.
#[derive(Debug, Default)]
pub struct RefusedLog {
    state: std::sync::Mutex<RefusedLogState>,
}

#[derive(Debug, Default)]
struct RefusedLogState {
    last_logged: Option<Instant>,
    since_last: u64,
}

impl RefusedLog {
    /// Notes one refused request; logs (with the count since the last line) if the interval
    /// has passed.
    pub fn note(&self, what: &str, peer: Option<std::net::SocketAddr>, status: u16) {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.since_last += 1;
        let now = Instant::now();
        if s.last_logged
            .is_none_or(|t| now.duration_since(t) >= REFUSED_LOG_INTERVAL)
        {
            tracing::warn!(
                message = "Requests without a valid token were refused (not audited row by row; counted in biax_http_unauthenticated_total).",
                count = s.since_last,
                latest = %what,
                status,
                peer = %peer.map_or_else(|| "unknown".to_string(), |p| p.to_string()),
            );
            s.since_last = 0;
            s.last_logged = Some(now);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::synthetic::ScratchDir;

    fn entry(i: usize) -> AuditEntry {
        AuditEntry {
            who: "olga".into(),
            action: "POST /api/v1/rig/jog".into(),
            target: format!("/api/v1/rig/jog#{i}"),
            outcome: "ok".into(),
            detail: serde_json::json!({ "i": i }),
        }
    }

    #[tokio::test]
    async fn a_burst_of_entries_is_committed_in_batches_and_none_is_lost() {
        let dir = ScratchDir::new("audit-batch").unwrap();
        let store = Store::open(dir.path()).unwrap();
        let sink = AuditSink::start(store.clone()).unwrap();
        const N: usize = 5000;
        for i in 0..N {
            sink.record(entry(i)).await;
        }
        assert!(sink.flush(Duration::from_secs(30)).await);
        let stats = sink.stats();
        assert_eq!(stats.rows_written.load(Ordering::Relaxed), N as u64);
        let commits = stats.commits.load(Ordering::Relaxed);
        assert!(
            commits < N as u64 / 2,
            "{commits} commits for {N} rows: not batched"
        );
        assert_eq!(stats.dropped.load(Ordering::Relaxed), 0);
        let page = store.audit_list(1, 0).unwrap();
        assert_eq!(page.total, N as u64);
        // In order: the newest is the last recorded.
        assert_eq!(
            page.items[0].entry.target,
            format!("/api/v1/rig/jog#{}", N - 1)
        );
    }
}
