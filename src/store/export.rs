//! Export of a run's samples as CSV or JSON, streamed: one stored batch is decoded at a time
//! and rows go straight to the writer, so a run of any length exports in constant memory.
//!
//! CSV keeps every field of every sample (raw channels beside calibrated values), with the
//! unit in each column name; numbers are written in their shortest form that parses back to
//! the same `f64`, so a CSV export is lossless. JSON cannot hold NaN or infinities: serde_json
//! writes them as `null`.

use std::io::Write;

use biax_rig::types::{AxisState, LoadCellId, PlateId, Sample};

use super::db::Store;
use super::error::{Result, StoreError};
use super::model::{RunId, SampleRange};

/// The CSV header: one column per field, the unit in its name.
pub fn csv_header() -> Vec<String> {
    // `time_s` is the rig's clock (the daemon's uptime); `t_run_s` the time into the run.
    let mut columns = vec![
        "time_s".to_owned(),
        "t_run_s".to_owned(),
        "sequence".to_owned(),
    ];
    for plate in PlateId::ALL {
        let p = plate.key();
        for field in [
            "position_m",
            "velocity_m_per_s",
            "state",
            "fault_code",
            "time_s",
        ] {
            columns.push(format!("{p}_{field}"));
        }
    }
    for plate in PlateId::ALL {
        let p = plate.key();
        columns.push(format!("{p}_setpoint_position_m"));
        columns.push(format!("{p}_setpoint_velocity_m_per_s"));
    }
    for cell in LoadCellId::ALL {
        let c = cell.key();
        columns.push(format!("{c}_calibration_id"));
        columns.push(format!("{c}_tare_count"));
        for k in 1..=5 {
            columns.push(format!("{c}_raw_{k}"));
        }
        for field in [
            "normal_force_n",
            "shear_force_1_n",
            "shear_force_2_n",
            "moment_1_nm",
            "moment_2_nm",
            "time_s",
        ] {
            columns.push(format!("{c}_{field}"));
        }
    }
    for field in [
        "lx_m",
        "ly_m",
        "lz_m",
        "volume_m3",
        "stress_x_pa",
        "stress_y_pa",
        "stress_z_pa",
        "void_ratio",
        "porosity",
    ] {
        columns.push(field.to_owned());
    }
    columns
}

impl Store {
    /// Writes the run's samples in `range` (every `every`-th) as CSV with a header row;
    /// returns the number of rows after the header.
    pub fn write_csv(
        &self,
        run: RunId,
        range: SampleRange,
        every: u64,
        out: impl Write,
    ) -> Result<u64> {
        let mut csv = csv::WriterBuilder::new()
            .buffer_capacity(64 * 1024)
            .from_writer(out);
        let csv_err = |e: csv::Error| {
            if e.is_io_error() {
                match e.into_kind() {
                    csv::ErrorKind::Io(source) => StoreError::Export { run, source },
                    _ => unreachable_kind(run),
                }
            } else {
                StoreError::Csv { run, source: e }
            }
        };
        let time_zero_s = self.run_time_zero(run)?;
        csv.write_record(csv_header()).map_err(csv_err)?;
        let mut record = csv::ByteRecord::new();
        let mut text = String::new();
        let rows = self.for_each_sample(run, range, every, |sample| {
            record.clear();
            let t0 = time_zero_s.unwrap_or(sample.time_s);
            sample_fields(sample, t0, &mut text, &mut record);
            csv.write_byte_record(&record).map_err(csv_err)
        })?;
        csv.flush()
            .map_err(|source| StoreError::Export { run, source })?;
        Ok(rows)
    }

    /// Writes `{"run": RunRecord, "events": [...], "samples": [Sample, ...]}`, piece by
    /// piece; returns the number of samples written.
    pub fn write_json(
        &self,
        run: RunId,
        range: SampleRange,
        every: u64,
        out: impl Write,
    ) -> Result<u64> {
        let record = self.get_run(run)?;
        let mut out = std::io::BufWriter::with_capacity(64 * 1024, out);
        let io = |source: std::io::Error| StoreError::Export { run, source };
        let json = |source: serde_json::Error| {
            if source.is_io() {
                StoreError::Export {
                    run,
                    source: source.into(),
                }
            } else {
                StoreError::Json {
                    context: format!("exporting run {run}"),
                    source,
                }
            }
        };
        out.write_all(b"{\"run\":").map_err(io)?;
        serde_json::to_writer(&mut out, &record).map_err(json)?;
        out.write_all(b",\"events\":[").map_err(io)?;
        let mut first = true;
        self.for_each_event(run, |event| {
            if !std::mem::take(&mut first) {
                out.write_all(b",").map_err(io)?;
            }
            serde_json::to_writer(&mut out, &event).map_err(json)
        })?;
        out.write_all(b"],\"samples\":[").map_err(io)?;
        let mut first = true;
        let samples = self.for_each_sample(run, range, every, |sample| {
            if !std::mem::take(&mut first) {
                out.write_all(b",").map_err(io)?;
            }
            serde_json::to_writer(&mut out, sample).map_err(json)
        })?;
        out.write_all(b"]}\n").map_err(io)?;
        out.flush().map_err(io)?;
        Ok(samples)
    }
}

/// A [`Write`] that hands its output on in chunks of about `chunk_bytes`: the bridge from the
/// blocking exports to a streamed HTTP body. In an axum handler, run the export in
/// `spawn_blocking` with a `ChunkWriter` whose `send` does
/// `tx.blocking_send(Ok(Bytes::from(chunk)))` on a bounded `tokio::sync::mpsc` channel, and
/// answer with `Body::from_stream` over the receiver. When the client goes away, `send`
/// fails, the export stops with [`StoreError::Export`], and nothing more is read.
#[derive(Debug)]
pub struct ChunkWriter<F> {
    buffer: Vec<u8>,
    chunk_bytes: usize,
    send: F,
}

impl<F: FnMut(Vec<u8>) -> std::io::Result<()>> ChunkWriter<F> {
    /// Chunks of at least `chunk_bytes` (typically 64 KiB) go to `send`; the rest at `flush`.
    pub fn new(chunk_bytes: usize, send: F) -> Self {
        ChunkWriter {
            buffer: Vec::with_capacity(chunk_bytes.max(1)),
            chunk_bytes: chunk_bytes.max(1),
            send,
        }
    }

    fn send_buffer(&mut self) -> std::io::Result<()> {
        if self.buffer.is_empty() {
            return Ok(());
        }
        let chunk = std::mem::replace(&mut self.buffer, Vec::with_capacity(self.chunk_bytes));
        (self.send)(chunk)
    }
}

impl<F: FnMut(Vec<u8>) -> std::io::Result<()>> Write for ChunkWriter<F> {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.buffer.extend_from_slice(bytes);
        if self.buffer.len() >= self.chunk_bytes {
            self.send_buffer()?;
        }
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.send_buffer()
    }
}

/// `csv::Error::is_io_error` was true but the kind was not `Io`: cannot happen; reported as
/// a plain I/O error rather than a panic.
fn unreachable_kind(run: RunId) -> StoreError {
    StoreError::Export {
        run,
        source: std::io::Error::other("CSV I/O error of unknown kind"),
    }
}

/// Appends the CSV fields of `sample` to `record`, in [`csv_header`] order; `time_zero_s` is
/// the run's first sample time. `text` is scratch.
fn sample_fields(
    sample: &Sample,
    time_zero_s: f64,
    text: &mut String,
    record: &mut csv::ByteRecord,
) {
    let mut number = |record: &mut csv::ByteRecord, v: f64| {
        text.clear();
        write_f64(text, v);
        record.push_field(text.as_bytes());
    };
    number(record, sample.time_s);
    number(record, sample.time_s - time_zero_s);
    record.push_field(sample.sequence.to_string().as_bytes());
    for axis in &sample.axes {
        number(record, axis.position_m);
        number(record, axis.velocity_m_per_s);
        let (state, code) = match axis.state {
            AxisState::Idle => ("idle", None),
            AxisState::Moving => ("moving", None),
            AxisState::Disabled => ("disabled", None),
            AxisState::Fault { code } => ("fault", Some(code)),
        };
        record.push_field(state.as_bytes());
        record.push_field(code.map(|c| c.to_string()).unwrap_or_default().as_bytes());
        number(record, axis.time_s);
    }
    for setpoint in &sample.setpoints {
        number(record, setpoint.target_position_m);
        number(record, setpoint.velocity_m_per_s);
    }
    for cell in &sample.load_cells {
        record.push_field(cell.calibration_id.as_bytes());
        record.push_field(cell.tare_count.to_string().as_bytes());
        for raw in cell.raw {
            number(record, raw);
        }
        for component in cell.wrench.to_array() {
            number(record, component);
        }
        number(record, cell.time_s);
    }
    let d = &sample.derived;
    for v in [
        d.lx_m,
        d.ly_m,
        d.lz_m,
        d.volume_m3,
        d.stress_x_pa,
        d.stress_y_pa,
        d.stress_z_pa,
    ] {
        number(record, v);
    }
    for v in [d.void_ratio, d.porosity] {
        match v {
            Some(v) => number(record, v),
            None => record.push_field(b""),
        }
    }
}

/// The shortest text that parses back to exactly `v`: plain decimals for everyday
/// magnitudes, exponent form for very small or large ones (so 1e-300 is not 300 zeros).
fn write_f64(out: &mut String, v: f64) {
    use std::fmt::Write as _;
    let magnitude = v.abs();
    // Writing into a String cannot fail.
    let _ = if v == 0.0 || !v.is_finite() || (1e-5..1e16).contains(&magnitude) {
        write!(out, "{v}")
    } else {
        write!(out, "{v:e}")
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_written_so_they_parse_back_exactly() {
        for v in [
            0.0,
            -0.0,
            1.0,
            0.1 + 0.2,
            1e-7,
            -3.2e-12,
            6.02e23,
            f64::MIN_POSITIVE,
            f64::MAX,
            123456.789,
        ] {
            let mut text = String::new();
            write_f64(&mut text, v);
            let back: f64 = text.parse().expect("parses");
            assert_eq!(back.to_bits(), v.to_bits(), "{v} written as {text}");
            assert!(text.len() < 26, "{text}");
        }
    }

    #[test]
    fn chunk_writer_passes_everything_on_and_stops_when_the_reader_goes() {
        use crate::store::synthetic::{SampleGenerator, ScratchDir};
        use crate::store::{RunStart, WriterConfig};
        let dir = ScratchDir::new("chunks").expect("dir");
        let store = Store::open(dir.path()).expect("store");
        let start = RunStart {
            name: "chunks".into(),
            operator: "ada".into(),
            tags: vec![],
            backend: "kinematic".into(),
            software_version: "0".into(),
            protocol: serde_json::Value::Null,
            rig_description: serde_json::Value::Null,
            calibration_ids: vec![],
            specimen: serde_json::Value::Null,
        };
        let mut writer = store
            .begin_run(&start, WriterConfig::default())
            .expect("run");
        let mut generator = SampleGenerator::new(3);
        for _ in 0..2000 {
            writer.push_blocking(generator.next_sample()).expect("push");
        }
        let stop = crate::store::RunStop {
            state: crate::store::RunState::Done,
            reason: "ok".into(),
            fault: None,
        };
        writer.finish(stop).expect("finish");
        let run = writer.run();

        let mut direct = Vec::new();
        store
            .write_csv(run, SampleRange::ALL, 1, &mut direct)
            .expect("direct");
        let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
        let chunked = ChunkWriter::new(16 * 1024, |chunk| {
            tx.send(chunk)
                .map_err(|_| std::io::Error::from(std::io::ErrorKind::BrokenPipe))
        });
        store
            .write_csv(run, SampleRange::ALL, 1, chunked)
            .expect("chunked");
        let chunks: Vec<Vec<u8>> = rx.try_iter().collect();
        assert!(chunks.len() > 10, "{} chunks", chunks.len());
        assert_eq!(chunks.concat(), direct);

        // The client goes away after three chunks: the export stops with an Export error.
        let mut sent = 0;
        let gone = ChunkWriter::new(16 * 1024, |_chunk| {
            sent += 1;
            if sent > 3 {
                Err(std::io::Error::from(std::io::ErrorKind::BrokenPipe))
            } else {
                Ok(())
            }
        });
        let error = store
            .write_json(run, SampleRange::ALL, 1, gone)
            .expect_err("stops");
        assert!(
            matches!(error, StoreError::Export { run: r, .. } if r == run),
            "{error}"
        );
        // The fourth send failed; dropping the export's buffer may try once more.
        assert!((4..=5).contains(&sent), "{sent} sends");
    }

    #[test]
    fn header_names_every_field_once_with_units() {
        let header = csv_header();
        assert_eq!(header.len(), 3 + 4 * 5 + 4 * 2 + 3 * 13 + 9);
        let mut unique = header.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), header.len());
        for expected in [
            "x_minus_position_m",
            "lc2_raw_1",
            "lc2_normal_force_n",
            "stress_x_pa",
        ] {
            assert!(header.iter().any(|c| c == expected), "{expected} missing");
        }
    }
}
