//! Reading samples back: a streaming reader that decodes one stored batch at a time.
//!
//! Each step of [`SampleReader`] is its own short query (`batch_no > last`, `LIMIT 1`), so the
//! reader holds no statement or transaction between batches: it is an owned value that can
//! be moved into a blocking task, interleaved with other work, and read while the run is
//! still being written (it sees every batch committed before it gets there).
//!
//! Within a run, samples are stored in acquisition order and `time_s` and `sequence` only
//! grow (the rig guarantees both), so the reader can start at the first batch that reaches
//! the range and stop at the first batch that begins past it.

use std::collections::VecDeque;

use rusqlite::OptionalExtension;

use biax_rig::types::Sample;

use super::codec::{self, CODEC_V1};
use super::db::Store;
use super::error::{Result, StoreError};
use super::model::{RunId, SampleRange};
use super::runs::read_state;

impl Store {
    /// The rig-clock time of the run's first stored sample (s): time zero of "time into the
    /// run". None while nothing is stored yet.
    pub fn run_time_zero(&self, run: RunId) -> Result<Option<f64>> {
        self.with_read(|conn| {
            let err = self.sqlite_err(format!("finding the first sample time of run {run}"));
            conn.query_row(
                "SELECT min(first_time_s) FROM sample_batches WHERE run_id = ?1",
                [run.0],
                |row| row.get(0),
            )
            .map_err(&err)
        })
    }

    /// A streaming reader over the run's samples in `range`, keeping every `every`-th of them
    /// (1 keeps all; counted from the first sample in the range). Fails with `NotFound` for
    /// an unknown run.
    pub fn samples(&self, run: RunId, range: SampleRange, every: u64) -> Result<SampleReader> {
        SampleReader::new(self.clone(), run, range, every)
    }

    /// Visits the run's samples in `range` (every `every`-th) in order, one decoded batch in
    /// memory at a time; stops at the first error `visit` returns. Returns how many samples
    /// were visited.
    pub fn for_each_sample<E: From<StoreError>>(
        &self,
        run: RunId,
        range: SampleRange,
        every: u64,
        mut visit: impl FnMut(&Sample) -> Result<(), E>,
    ) -> Result<u64, E> {
        let mut reader = self.samples(run, range, every)?;
        let mut visited = 0;
        while let Some(sample) = reader.next_sample()? {
            visit(&sample)?;
            visited += 1;
        }
        Ok(visited)
    }
}

/// Streams a run's samples batch by batch (see the module docs). Also an [`Iterator`] of
/// `Result<Sample>`; after an error it yields nothing more.
#[derive(Debug)]
pub struct SampleReader {
    store: Store,
    run: RunId,
    range: SampleRange,
    every: u64,
    /// The next batch to look at is the first with `batch_no >= next_batch_no`.
    next_batch_no: i64,
    /// Samples in the range seen so far (for `every`).
    in_range: u64,
    buffer: VecDeque<Sample>,
    done: bool,
}

impl SampleReader {
    fn new(store: Store, run: RunId, range: SampleRange, every: u64) -> Result<Self> {
        if every == 0 {
            return Err(StoreError::InvalidArgument(
                "`every` must be at least 1 (1 keeps every sample)".into(),
            ));
        }
        let first = store.with_read(|conn| {
            read_state(&store, conn, run)?;
            // Jump straight to the first batch that can reach the range: one lookup in a
            // covering index (time and sequence grow with batch_no).
            let err = store.sqlite_err(format!("finding the first batch of run {run}"));
            let by_time: Option<i64> = match range.from_time_s {
                Some(from) => conn
                    .query_row(
                        "SELECT batch_no FROM sample_batches \
                         WHERE run_id = ?1 AND last_time_s >= ?2 ORDER BY last_time_s LIMIT 1",
                        (run.0, from),
                        |row| row.get(0),
                    )
                    .optional()
                    .map_err(&err)?,
                None => Some(0),
            };
            let by_sequence: Option<i64> = match range.from_sequence {
                Some(from) => conn
                    .query_row(
                        "SELECT batch_no FROM sample_batches \
                         WHERE run_id = ?1 AND last_sequence >= ?2 ORDER BY last_sequence LIMIT 1",
                        (run.0, from as i64),
                        |row| row.get(0),
                    )
                    .optional()
                    .map_err(&err)?,
                None => Some(0),
            };
            // `None`: no stored batch reaches the range (yet); start past the end.
            Ok(match (by_time, by_sequence) {
                (Some(a), Some(b)) => a.max(b),
                _ => i64::MAX,
            })
        })?;
        Ok(SampleReader {
            store,
            run,
            range,
            every,
            next_batch_no: first,
            in_range: 0,
            buffer: VecDeque::new(),
            done: first == i64::MAX,
        })
    }

    /// The next sample, or `None` at the end.
    pub fn next_sample(&mut self) -> Result<Option<Sample>> {
        loop {
            if let Some(sample) = self.buffer.pop_front() {
                return Ok(Some(sample));
            }
            if self.done {
                return Ok(None);
            }
            if let Err(e) = self.fill() {
                self.done = true;
                return Err(e);
            }
        }
    }

    /// Decodes the next stored batch into the buffer (or marks the end).
    fn fill(&mut self) -> Result<()> {
        let run = self.run;
        let next = self.next_batch_no;
        let batch = self.store.with_read(|conn| {
            conn.query_row(
                "SELECT batch_no, sample_count, first_time_s, first_sequence, codec, data \
                 FROM sample_batches WHERE run_id = ?1 AND batch_no >= ?2 \
                 ORDER BY batch_no LIMIT 1",
                (run.0, next),
                |row| {
                    Ok((
                        row.get::<_, i64>(0)?,
                        row.get::<_, i64>(1)?,
                        row.get::<_, f64>(2)?,
                        row.get::<_, i64>(3)?,
                        row.get::<_, i64>(4)?,
                        row.get::<_, Vec<u8>>(5)?,
                    ))
                },
            )
            .optional()
            .map_err(
                self.store
                    .sqlite_err(format!("reading samples of run {run}")),
            )
        })?;
        let Some((batch_no, count, first_time_s, first_sequence, codec, blob)) = batch else {
            self.done = true;
            return Ok(());
        };
        self.next_batch_no = batch_no + 1;
        let past_time = self.range.to_time_s.is_some_and(|to| first_time_s > to);
        let past_sequence = self
            .range
            .to_sequence
            .is_some_and(|to| first_sequence as u64 > to);
        if past_time || past_sequence {
            self.done = true;
            return Ok(());
        }
        if codec != i64::from(CODEC_V1) {
            return Err(StoreError::Corrupt {
                run,
                detail: format!("batch {batch_no}: unknown sample codec {codec}"),
            });
        }
        let (range, every) = (self.range, self.every);
        let mut decoded = 0i64;
        let in_range = &mut self.in_range;
        let buffer = &mut self.buffer;
        codec::decode(&blob, |sample| {
            decoded += 1;
            if range.contains(sample.time_s, sample.sequence) {
                if in_range.is_multiple_of(every) {
                    buffer.push_back(sample);
                }
                *in_range += 1;
            }
            true
        })
        .map_err(|detail| StoreError::Corrupt {
            run,
            detail: format!("batch {batch_no}: {detail}"),
        })?;
        if decoded != count {
            return Err(StoreError::Corrupt {
                run,
                detail: format!("batch {batch_no}: {decoded} samples decoded, {count} recorded"),
            });
        }
        Ok(())
    }
}

impl Iterator for SampleReader {
    type Item = Result<Sample>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_sample().transpose()
    }
}
