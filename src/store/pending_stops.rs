//! Stop records the database could not take yet (a full disk, a file-size limit), kept in a
//! small file whose space is reserved when the store opens, so that writing it never needs a
//! new block of the disk.
//!
//! **Why.** When a run faults because the disk is full, its stop record is a database write
//! too, and it fails for the same reason. Without this file the run stays `running` in the
//! database until space is freed; if the daemon stops first, the next start can only mark the
//! run "interrupted (crash or kill)" and the real reason (the full disk, the operator's abort)
//! is lost. With it: the writer keeps retrying the stop record until it is written, and a
//! restart applies the reason kept here to any run the database still has open.
//!
//! **Format.** [`RESERVE_BYTES`] bytes: a JSON array of `{run, stop}` followed by spaces. It is
//! overwritten in place (never grown, never truncated), then fsynced.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use super::model::{RunId, RunStop};

/// The journal file inside the data directory.
pub const FILE_NAME: &str = "pending-stops.json";

/// The space reserved for it: room for dozens of stop records with long reasons.
pub const RESERVE_BYTES: usize = 64 * 1024;

/// One stop record waiting for the database.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PendingStop {
    /// The run.
    pub run: i64,
    /// How it ended.
    pub stop: RunStop,
}

/// The journal: its file and what is in it.
#[derive(Debug)]
pub struct PendingStops {
    path: PathBuf,
    state: Mutex<(Option<File>, Vec<PendingStop>)>,
}

impl PendingStops {
    /// Opens (creating and reserving its space if needed) the journal in `data_dir` and reads
    /// what an earlier daemon left there. A journal that cannot be created (read-only store)
    /// is kept in memory only; one that cannot be parsed is reported and read as empty.
    pub fn open(data_dir: &Path, writable: bool) -> PendingStops {
        let path = data_dir.join(FILE_NAME);
        let mut entries = Vec::new();
        if let Ok(mut f) = File::open(&path) {
            let mut text = String::new();
            if f.read_to_string(&mut text).is_ok() {
                let text = text.trim();
                if !text.is_empty() {
                    match serde_json::from_str::<Vec<PendingStop>>(text) {
                        Ok(found) => entries = found,
                        Err(e) => tracing::error!(
                            message = "The pending-stops journal cannot be read; ignoring it.",
                            path = %path.display(),
                            error = %e
                        ),
                    }
                }
            }
        }
        let file = if writable {
            match reserve(&path) {
                Ok(f) => Some(f),
                Err(e) => {
                    tracing::error!(
                        message = "Cannot reserve the pending-stops journal; a stop record that the database refuses would live in memory only.",
                        path = %path.display(),
                        error = %e
                    );
                    None
                }
            }
        } else {
            None
        };
        PendingStops {
            path,
            state: Mutex::new((file, entries)),
        }
    }

    /// The stop records waiting for the database.
    pub fn list(&self) -> Vec<PendingStop> {
        self.lock().1.clone()
    }

    /// The waiting stop record of `run`, if any.
    pub fn get(&self, run: RunId) -> Option<RunStop> {
        self.lock()
            .1
            .iter()
            .find(|p| p.run == run.0)
            .map(|p| p.stop.clone())
    }

    /// Keeps `stop` for `run` until [`PendingStops::remove`] (replacing an earlier one).
    pub fn insert(&self, run: RunId, stop: &RunStop) {
        let mut g = self.lock();
        g.1.retain(|p| p.run != run.0);
        g.1.push(PendingStop {
            run: run.0,
            stop: stop.clone(),
        });
        self.save(&mut g);
    }

    /// Forgets `run`'s stop record (the database has it now).
    pub fn remove(&self, run: RunId) {
        let mut g = self.lock();
        let before = g.1.len();
        g.1.retain(|p| p.run != run.0);
        if g.1.len() != before {
            self.save(&mut g);
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, (Option<File>, Vec<PendingStop>)> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Overwrites the reserved file with the entries, padded with spaces, and fsyncs it.
    fn save(&self, g: &mut (Option<File>, Vec<PendingStop>)) {
        let Some(file) = g.0.as_mut() else { return };
        let mut entries = g.1.clone();
        let mut text = serde_json::to_string(&entries).unwrap_or_else(|_| "[]".into());
        // Too many to fit: the oldest go first (they are also in the log).
        while text.len() > RESERVE_BYTES && !entries.is_empty() {
            entries.remove(0);
            text = serde_json::to_string(&entries).unwrap_or_else(|_| "[]".into());
        }
        let mut bytes = text.into_bytes();
        bytes.resize(RESERVE_BYTES, b' ');
        let written = file
            .seek(SeekFrom::Start(0))
            .and_then(|_| file.write_all(&bytes))
            .and_then(|_| file.sync_data());
        if let Err(e) = written {
            tracing::error!(
                message = "Writing the pending-stops journal failed.",
                path = %self.path.display(),
                error = %e
            );
        }
    }
}

/// Opens the journal file and makes sure its whole space is allocated now, while there is
/// space: later writes only overwrite these blocks.
fn reserve(path: &Path) -> std::io::Result<File> {
    let mut options = OpenOptions::new();
    options.read(true).write(true).create(true).truncate(false);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    let mut file = options.open(path)?;
    let len = file.metadata()?.len() as usize;
    if len < RESERVE_BYTES {
        // Written out, not just set_len: a sparse file would need blocks later.
        let mut current = Vec::new();
        file.read_to_end(&mut current)?;
        current.resize(RESERVE_BYTES, b' ');
        file.seek(SeekFrom::Start(0))?;
        file.write_all(&current)?;
        file.sync_all()?;
    }
    Ok(file)
}
