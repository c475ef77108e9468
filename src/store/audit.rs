//! The append-only audit log: who asked for what, when, and how it ended.
//!
//! Append-only is enforced by the database itself (triggers abort any UPDATE or DELETE of
//! `audit_log`), not only by this API having no such method.

use rusqlite::Connection;

use super::db::Store;
use super::error::Result;
use super::model::{AuditEntry, AuditRecord, Page, now_rfc3339};

/// The largest audit page the store returns.
pub const MAX_AUDIT_LIMIT: u32 = 1000;

impl Store {
    /// Appends an entry, stamped with the current wall time; returns its id.
    pub fn audit_append(&self, entry: &AuditEntry) -> Result<i64> {
        self.with_write(|conn| {
            insert_audit(conn, entry)
                .map_err(self.sqlite_err(format!("appending `{}` to the audit log", entry.action)))
        })
    }

    /// Appends entries in one transaction (the audit writer's batches): all or none.
    pub fn audit_append_batch(&self, entries: &[AuditEntry]) -> Result<()> {
        self.with_write(|conn| {
            let err = self.sqlite_err(format!(
                "appending {} entries to the audit log",
                entries.len()
            ));
            let tx = conn
                .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
                .map_err(&err)?;
            for entry in entries {
                insert_audit(&tx, entry).map_err(&err)?;
            }
            tx.commit().map_err(&err)
        })
    }

    /// A page of the audit log, newest first. `limit` is clamped to 1 ..= [`MAX_AUDIT_LIMIT`].
    pub fn audit_list(&self, limit: u32, offset: u64) -> Result<Page<AuditRecord>> {
        let limit = limit.clamp(1, MAX_AUDIT_LIMIT);
        self.with_read(|conn| {
            let err = self.sqlite_err("reading the audit log");
            let total: i64 = conn
                .query_row("SELECT count(*) FROM audit_log", [], |row| row.get(0))
                .map_err(&err)?;
            let mut stmt = conn
                .prepare_cached(
                    "SELECT id, time, who, action, target, outcome, detail FROM audit_log \
                     ORDER BY id DESC LIMIT ?1 OFFSET ?2",
                )
                .map_err(&err)?;
            let mut rows = stmt
                .query((i64::from(limit), offset as i64))
                .map_err(&err)?;
            let mut items = Vec::new();
            while let Some(row) = rows.next().map_err(&err)? {
                let detail: String = row.get(6).map_err(&err)?;
                items.push(AuditRecord {
                    id: row.get(0).map_err(&err)?,
                    time: row.get(1).map_err(&err)?,
                    entry: AuditEntry {
                        who: row.get(2).map_err(&err)?,
                        action: row.get(3).map_err(&err)?,
                        target: row.get(4).map_err(&err)?,
                        outcome: row.get(5).map_err(&err)?,
                        // A detail that is not JSON is kept as text rather than lost.
                        detail: serde_json::from_str(&detail)
                            .unwrap_or(serde_json::Value::String(detail)),
                    },
                });
            }
            let total = total.max(0) as u64;
            let end = offset + items.len() as u64;
            Ok(Page {
                next_offset: (end < total).then_some(end),
                items,
                total,
            })
        })
    }
}

/// Inserts one audit entry (inside the caller's transaction, if any).
pub(crate) fn insert_audit(conn: &Connection, entry: &AuditEntry) -> rusqlite::Result<i64> {
    conn.execute(
        "INSERT INTO audit_log (time, who, action, target, outcome, detail) \
         VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
        (
            now_rfc3339(),
            &entry.who,
            &entry.action,
            &entry.target,
            &entry.outcome,
            entry.detail.to_string(),
        ),
    )?;
    Ok(conn.last_insert_rowid())
}
