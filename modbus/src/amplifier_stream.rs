//! Load-cell amplifiers that stream their five channels as ASCII lines on a serial port, e.g.
//! `$12034,-55,310,7,-2*5A\r\n`: a format file (`hardware/amplifiers/*.toml` with a `[stream]`
//! table) gives the line start, separator, line end, scale and checksum. A reader task keeps the
//! latest good line; [`StreamLoadCell::read`] takes it if it is fresh, so a stream that stops is
//! a timeout, not a frozen value. Lines that fail their checksum or do not parse are counted and
//! skipped.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use tokio::io::{AsyncBufReadExt, AsyncRead, AsyncWrite, AsyncWriteExt};

use crate::checked_file::{CheckedFile, FileError};
use biax_rig::calibration::{Calibration, TareRecord};
use biax_rig::clock::Clock;
use biax_rig::description::{Problem, Provenance};
use biax_rig::error::{Error, ErrorKind};
use biax_rig::traits::LoadCell;
use biax_rig::types::{LoadCellId, LoadCellReading};

/// The checksum a line carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Checksum {
    /// None.
    None,
    /// NMEA style: `*HH` after the payload, the XOR of the payload's bytes in two hex digits.
    XorHex,
}

/// The amplifier as a whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamInfo {
    /// A name people recognise.
    pub name: String,
    /// Where the format came from.
    pub provenance: Provenance,
}

/// How a line is framed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamFraming {
    /// What every line starts with (may be empty).
    #[serde(default)]
    pub prefix: String,
    /// Between the five values.
    pub separator: String,
    /// `"\n"` or `"\r\n"`.
    pub line_end: String,
    /// Amplifier units (what the calibration takes) per printed unit.
    pub scale: f64,
    /// The line's checksum.
    pub checksum: Checksum,
    /// A reading older than this is stale (ms).
    pub max_age_ms: u64,
}

/// A streaming amplifier's format file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamFormat {
    /// The amplifier.
    pub amplifier: StreamInfo,
    /// The framing.
    pub stream: StreamFraming,
}

/// A stream format that cannot be used, with every problem.
pub type StreamFormatError = FileError;

impl CheckedFile for StreamFormat {
    const WHAT: &'static str = "amplifier stream format";

    fn problems(&self) -> Vec<Problem> {
        let mut problems = Vec::new();
        let s = &self.stream;
        if s.separator.is_empty() {
            problems.push(Problem {
                key: "stream.separator".into(),
                message: "must not be empty".into(),
            });
        }
        if s.line_end != "\n" && s.line_end != "\r\n" {
            problems.push(Problem {
                key: "stream.line_end".into(),
                message: format!("= {:?} must be \"\\n\" or \"\\r\\n\"", s.line_end),
            });
        }
        if !(s.scale.is_finite() && s.scale > 0.0) {
            problems.push(Problem {
                key: "stream.scale".into(),
                message: format!("= {} must be a finite number > 0", s.scale),
            });
        }
        if !(1..=10_000).contains(&s.max_age_ms) {
            problems.push(Problem {
                key: "stream.max_age_ms".into(),
                message: format!("= {} must be 1–10000 ms", s.max_age_ms),
            });
        }
        problems
    }
}

/// Why a line was not taken.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    /// It does not start with the prefix.
    #[error("the line does not start with {0:?}")]
    Prefix(String),
    /// No checksum, or one that does not match.
    #[error("checksum: {0}")]
    Checksum(String),
    /// Not five numbers.
    #[error("{0}")]
    Values(String),
}

impl StreamFormat {
    /// Parse and validate TOML text.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self, StreamFormatError> {
        Self::parse_checked(text, source_name)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, StreamFormatError> {
        Self::read_checked(path)
    }

    /// The five channel values (amplifier units) of one line, without its line end.
    pub fn parse_line(&self, line: &str) -> Result<[f64; 5], LineError> {
        let s = &self.stream;
        let body = line
            .strip_prefix(s.prefix.as_str())
            .ok_or_else(|| LineError::Prefix(s.prefix.clone()))?;
        let payload = match s.checksum {
            Checksum::None => body,
            Checksum::XorHex => {
                let (payload, hex) = body
                    .rsplit_once('*')
                    .ok_or_else(|| LineError::Checksum("no *HH at the end".into()))?;
                let given = u8::from_str_radix(hex, 16)
                    .map_err(|_| LineError::Checksum(format!("{hex:?} is not two hex digits")))?;
                let actual = xor(payload);
                if given != actual {
                    return Err(LineError::Checksum(format!(
                        "{given:02X} given, {actual:02X} computed"
                    )));
                }
                payload
            }
        };
        let values: Vec<&str> = payload.split(s.separator.as_str()).collect();
        if values.len() != 5 {
            return Err(LineError::Values(format!(
                "{} values, 5 expected",
                values.len()
            )));
        }
        let mut out = [0.0; 5];
        for (k, v) in values.iter().enumerate() {
            let x: f64 = v.trim().parse().map_err(|_| {
                LineError::Values(format!("channel {}: {v:?} is not a number", k + 1))
            })?;
            if !x.is_finite() {
                return Err(LineError::Values(format!(
                    "channel {}: {v:?} is not finite",
                    k + 1
                )));
            }
            out[k] = x * s.scale;
        }
        Ok(out)
    }

    /// The line an amplifier sends for five channel values (amplifier units), line end included.
    pub fn format_line(&self, raw: &[f64; 5]) -> String {
        let s = &self.stream;
        let payload = raw
            .iter()
            .map(|v| format!("{}", (v / s.scale).round() as i64))
            .collect::<Vec<_>>()
            .join(&s.separator);
        match s.checksum {
            Checksum::None => format!("{}{payload}{}", s.prefix, s.line_end),
            Checksum::XorHex => {
                format!("{}{payload}*{:02X}{}", s.prefix, xor(&payload), s.line_end)
            }
        }
    }
}

fn xor(s: &str) -> u8 {
    s.bytes().fold(0, |a, b| a ^ b)
}

#[derive(Debug, Default)]
struct Latest {
    raw: Option<([f64; 5], f64)>,
    /// Why the stream ended, if it did.
    ended: Option<String>,
}

/// Counters of one stream.
#[derive(Debug, Default)]
pub struct StreamStats {
    /// Lines taken.
    pub lines: AtomicU64,
    /// Lines skipped (bad checksum, unparsable).
    pub rejected: AtomicU64,
}

/// A load cell read from a streaming amplifier.
#[derive(Debug)]
pub struct StreamLoadCell {
    id: LoadCellId,
    calibration: Calibration,
    clock: Clock,
    max_age_s: f64,
    latest: Arc<Mutex<Latest>>,
    stats: Arc<StreamStats>,
    source: String,
    last_time_s: Option<f64>,
}

impl StreamLoadCell {
    /// Start reading lines from `port` (on the current tokio runtime).
    pub fn spawn<T>(
        id: LoadCellId,
        port: T,
        source: &str,
        format: StreamFormat,
        calibration: Calibration,
        clock: Clock,
    ) -> Self
    where
        T: AsyncRead + Unpin + Send + 'static,
    {
        let latest = Arc::new(Mutex::new(Latest::default()));
        let stats = Arc::new(StreamStats::default());
        let max_age_s = format.stream.max_age_ms as f64 / 1000.0;
        tokio::spawn(read_lines(
            port,
            format,
            clock.clone(),
            latest.clone(),
            stats.clone(),
        ));
        StreamLoadCell {
            id,
            calibration,
            clock,
            max_age_s,
            latest,
            stats,
            source: source.to_string(),
            last_time_s: None,
        }
    }

    /// The stream's counters.
    pub fn stats(&self) -> &StreamStats {
        &self.stats
    }

    /// The latest raw channels, if fresh and newer than the last one taken.
    fn take_raw(&mut self) -> Result<([f64; 5], f64), Error> {
        let latest = self.latest.lock().unwrap_or_else(|e| e.into_inner());
        let now = self.clock.now_s();
        match (latest.raw, &latest.ended) {
            (_, Some(why)) => Err(Error::new(
                ErrorKind::Disconnected,
                format!(
                    "load cell {}: the stream on {} ended: {why}",
                    self.id, self.source
                ),
            )),
            (Some((raw, t)), None) if now - t <= self.max_age_s => {
                self.last_time_s = Some(t);
                Ok((raw, t))
            }
            (last, None) => Err(Error::new(
                ErrorKind::Timeout,
                format!(
                    "load cell {}: no good line from {} for {} ms{}",
                    self.id,
                    self.source,
                    (self.max_age_s * 1000.0).round(),
                    if last.is_none() { " (none yet)" } else { "" }
                ),
            )),
        }
    }
}

async fn read_lines<T: AsyncRead + Unpin>(
    port: T,
    format: StreamFormat,
    clock: Clock,
    latest: Arc<Mutex<Latest>>,
    stats: Arc<StreamStats>,
) {
    let mut lines = tokio::io::BufReader::new(port);
    let mut buf = Vec::with_capacity(128);
    let ended = loop {
        buf.clear();
        match lines.read_until(b'\n', &mut buf).await {
            Ok(0) => break "end of stream".to_string(),
            Ok(_) => {}
            Err(e) => break e.to_string(),
        }
        let text = String::from_utf8_lossy(&buf);
        let line = text.trim_end_matches(['\r', '\n']);
        match format.parse_line(line) {
            Ok(raw) => {
                stats.lines.fetch_add(1, Ordering::Relaxed);
                latest.lock().unwrap_or_else(|e| e.into_inner()).raw = Some((raw, clock.now_s()));
            }
            Err(_) => {
                stats.rejected.fetch_add(1, Ordering::Relaxed);
            }
        }
    };
    latest.lock().unwrap_or_else(|e| e.into_inner()).ended = Some(ended);
}

impl LoadCell for StreamLoadCell {
    fn id(&self) -> LoadCellId {
        self.id
    }

    async fn read(&mut self) -> Result<LoadCellReading, Error> {
        let (raw, time_s) = self.take_raw()?;
        Ok(LoadCellReading {
            cell: self.id,
            calibration_id: self.calibration.id.clone(),
            tare_count: self.calibration.tares.len() as u32,
            raw,
            wrench: self.calibration.apply(&raw),
            time_s,
        })
    }

    async fn tare(&mut self) -> Result<TareRecord, Error> {
        // Average the next 16 distinct lines, so one line's noise does not become the zero.
        const N: usize = 16;
        let mut sum = [0.0; 5];
        let mut taken = 0;
        let mut last = None;
        for _ in 0..N * 200 {
            if taken == N {
                break;
            }
            let (raw, t) = self.take_raw()?;
            if last != Some(t) {
                last = Some(t);
                taken += 1;
                for k in 0..5 {
                    sum[k] += raw[k] / N as f64;
                }
            } else {
                tokio::time::sleep(std::time::Duration::from_millis(1)).await;
            }
        }
        if taken < N {
            return Err(Error::new(
                ErrorKind::Timeout,
                format!("load cell {}: too few lines for a tare", self.id),
            ));
        }
        Ok(self.calibration.tare(sum, self.clock.now_s()))
    }
}

/// Stream a cell's raw channels as lines at `rate_hz` until the port fails (the simulated
/// amplifier side). `raw` is asked for each line's values.
pub async fn stream_lines<T, F>(
    mut port: T,
    format: StreamFormat,
    rate_hz: f64,
    mut raw: F,
) -> std::io::Result<()>
where
    T: AsyncWrite + Unpin,
    F: FnMut() -> Option<[f64; 5]>,
{
    let mut tick = tokio::time::interval(std::time::Duration::from_secs_f64(
        1.0 / rate_hz.clamp(0.1, 10_000.0),
    ));
    loop {
        tick.tick().await;
        if let Some(r) = raw() {
            port.write_all(format.format_line(&r).as_bytes()).await?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn format() -> StreamFormat {
        StreamFormat::from_file(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../hardware/amplifiers/ascii_stream.toml"),
        )
        .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn lines_round_trip_and_bad_ones_are_refused() {
        let f = format();
        let raw = [1.2345, -0.5, 0.0, 0.01, -2.0];
        let line = f.format_line(&raw);
        assert!(line.starts_with('$') && line.ends_with("\r\n"), "{line:?}");
        let back = f.parse_line(line.trim_end()).unwrap();
        for k in 0..5 {
            assert!((back[k] - raw[k]).abs() <= f.stream.scale / 2.0, "{back:?}");
        }
        // One flipped digit: the checksum catches it.
        let bad = line.trim_end().replacen('1', "7", 1);
        assert!(
            matches!(f.parse_line(&bad), Err(LineError::Checksum(_))),
            "{bad}"
        );
        assert!(matches!(f.parse_line("12,3*00"), Err(LineError::Prefix(_))));
        let four = format!("$1,2,3,4*{:02X}", xor("1,2,3,4"));
        assert!(matches!(f.parse_line(&four), Err(LineError::Values(_))));
    }

    #[test]
    fn bad_formats_name_their_keys() {
        let text = include_str!("../../hardware/amplifiers/ascii_stream.toml")
            .replace("scale = 1e-5", "scale = 0");
        let e = StreamFormat::from_toml(&text, "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("stream.scale = 0 must be a finite number > 0"),
            "{e}"
        );
    }
}
