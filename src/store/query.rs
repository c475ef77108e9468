//! Listing runs: filters and pagination (`GET /runs`).

use rusqlite::types::Value;

use super::db::Store;
use super::error::{Result, StoreError};
use super::model::{Page, RunFilter, RunId, RunState, RunSummary, rfc3339};

impl Store {
    /// The runs matching `filter`, newest first, one page of them. Soft-deleted runs are
    /// left out unless `include_deleted`. Dates filter on the creation time; `limit` is
    /// clamped to 1 ..= [`RunFilter::MAX_LIMIT`].
    pub fn list_runs(&self, filter: &RunFilter) -> Result<Page<RunSummary>> {
        let mut conditions: Vec<&str> = Vec::new();
        let mut params: Vec<Value> = Vec::new();
        if !filter.include_deleted {
            conditions.push("deleted_at IS NULL");
        }
        if let Some(state) = filter.state {
            conditions.push("state = ?");
            params.push(Value::Text(state.key().into()));
        }
        if let Some(tag) = &filter.tag {
            conditions
                .push("EXISTS (SELECT 1 FROM run_tags t WHERE t.run_id = runs.id AND t.tag = ?)");
            params.push(Value::Text(tag.clone()));
        }
        if let Some(specimen) = &filter.specimen {
            conditions.push("json_extract(start_doc, '$.specimen.powder') LIKE ? ESCAPE '\\'");
            params.push(Value::Text(format!("%{}%", escape_like(specimen))));
        }
        if let Some(from) = filter.created_from {
            conditions.push("created_at >= ?");
            params.push(Value::Text(rfc3339(from)));
        }
        if let Some(to) = filter.created_to {
            conditions.push("created_at < ?");
            params.push(Value::Text(rfc3339(to)));
        }
        let where_clause = if conditions.is_empty() {
            String::new()
        } else {
            format!("WHERE {}", conditions.join(" AND "))
        };
        let limit = filter.limit.clamp(1, RunFilter::MAX_LIMIT);
        let offset = i64::try_from(filter.offset).map_err(|_| {
            StoreError::InvalidArgument(format!("offset {} too large", filter.offset))
        })?;

        self.with_read(|conn| {
            let err = self.sqlite_err("listing runs");
            let total: i64 = conn
                .query_row(
                    &format!("SELECT count(*) FROM runs {where_clause}"),
                    rusqlite::params_from_iter(params.iter()),
                    |row| row.get(0),
                )
                .map_err(&err)?;
            let sql = format!(
                "SELECT id, name, operator, state, \
                 (SELECT json_group_array(tag) FROM run_tags WHERE run_id = runs.id), \
                 json_extract(start_doc, '$.specimen.powder'), backend, created_at, started_at, \
                 stopped_at, stop_reason, sample_count, deleted_at IS NOT NULL, \
                 json_extract(start_doc, '$.rig_description.rig.name') \
                 FROM runs {where_clause} ORDER BY id DESC LIMIT {limit} OFFSET {offset}"
            );
            let mut stmt = conn.prepare(&sql).map_err(&err)?;
            let mut rows = stmt
                .query(rusqlite::params_from_iter(params.iter()))
                .map_err(&err)?;
            let mut items = Vec::new();
            while let Some(row) = rows.next().map_err(&err)? {
                let id = RunId(row.get(0).map_err(&err)?);
                let corrupt = |detail: String| StoreError::Corrupt { run: id, detail };
                let state: String = row.get(3).map_err(&err)?;
                let state: RunState = state.parse().map_err(corrupt)?;
                let tags: String = row.get(4).map_err(&err)?;
                let mut tags: Vec<String> =
                    serde_json::from_str(&tags).map_err(|e| corrupt(format!("tags: {e}")))?;
                tags.sort();
                // A powder given as something other than a string is shown as its JSON.
                let powder: Option<Value> = row.get(5).map_err(&err)?;
                let specimen_powder = match powder {
                    None | Some(Value::Null) => None,
                    Some(Value::Text(s)) => Some(s),
                    Some(Value::Integer(i)) => Some(i.to_string()),
                    Some(Value::Real(r)) => Some(r.to_string()),
                    Some(Value::Blob(_)) => None,
                };
                let count: i64 = row.get(11).map_err(&err)?;
                let started_at: Option<String> = row.get(8).map_err(&err)?;
                let stopped_at: Option<String> = row.get(9).map_err(&err)?;
                let rig = match row.get_ref(13).map_err(&err)? {
                    rusqlite::types::ValueRef::Text(t) => {
                        Some(String::from_utf8_lossy(t).into_owned())
                    }
                    _ => None,
                };
                items.push(RunSummary {
                    duration_s: duration_s(started_at.as_deref(), stopped_at.as_deref()),
                    rig,
                    id,
                    name: row.get(1).map_err(&err)?,
                    operator: row.get(2).map_err(&err)?,
                    state,
                    tags,
                    specimen_powder,
                    backend: row.get(6).map_err(&err)?,
                    created_at: row.get(7).map_err(&err)?,
                    started_at,
                    stopped_at,
                    stop_reason: row.get(10).map_err(&err)?,
                    sample_count: count.max(0) as u64,
                    deleted: row.get(12).map_err(&err)?,
                });
            }
            let total = total.max(0) as u64;
            let end = filter.offset + items.len() as u64;
            Ok(Page {
                next_offset: (end < total).then_some(end),
                items,
                total,
            })
        })
    }
}

/// Seconds from the start of acquisition to the stop (None while running or never started).
fn duration_s(started: Option<&str>, stopped: Option<&str>) -> Option<f64> {
    let parse = |t: &str| chrono::DateTime::parse_from_rfc3339(t).ok();
    let (a, b) = (parse(started?)?, parse(stopped?)?);
    Some((b - a).num_milliseconds() as f64 / 1000.0)
}

/// Escapes `%`, `_` and `\` so a user's text matches literally inside a LIKE pattern.
fn escape_like(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if matches!(c, '%' | '_' | '\\') {
            out.push('\\');
        }
        out.push(c);
    }
    out
}
