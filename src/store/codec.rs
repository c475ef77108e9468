//! The sample codec: a batch of consecutive [`Sample`]s packed losslessly into one blob.
//!
//! **Decision (lossless, compact, no dependency).** Each sample is flattened into
//! [`COLUMNS`] 64-bit words: floats as their IEEE bit patterns (so every value, NaN payloads
//! and signed zeros included, comes back bit for bit), enums and counters as integers,
//! calibration ids as indices into a per-batch string table. The batch is then written
//! column by column, each word transformed against the word above it in its column: floats
//! by XOR (slowly varying values share sign, exponent and high mantissa bits, so the XOR has
//! leading zero bytes), integers by zigzag delta (a sequence number becomes 1, a constant 0).
//! Each transformed word is stored as its significant low-order bytes only, with the byte
//! count (0..=8) in a nibble; two nibbles share a control byte. A constant column costs half
//! a byte per sample, a noisy reading about seven bytes.
//!
//! Blob layout (all integers little-endian), version [`CODEC_V1`]:
//!
//! ```text
//! u8  codec version (1)
//! u32 sample count n
//! u16 column count (COLUMNS)
//! u16 string count s, then s × (u32 byte length, UTF-8 bytes)
//! COLUMNS × column stream: ceil(n/2) × (control byte: low nibble = byte count of the first
//!         value, high nibble = of the second; then the first's bytes, then the second's)
//! ```
//!
//! The version byte (also stored per row, `sample_batches.codec`) lets a later codec be added
//! beside this one; readers keep decoding every version ever written.

use biax_rig::types::{
    AxisSetpoint, AxisState, AxisStatus, Derived, LoadCellId, LoadCellReading, PlateId, Sample,
    Wrench5,
};

/// The first (and so far only) codec version.
pub const CODEC_V1: u8 = 1;

/// Words per sample.
pub const COLUMNS: usize = 91;

// Column layout: where each part of a sample starts in its row of words.
const COL_SEQUENCE: usize = 0;
const COL_TIME: usize = 1;
const COL_AXES: usize = 2; // 4 × [plate, position, velocity, state tag, fault code, time]
const AXIS_WORDS: usize = 6;
const COL_SETPOINTS: usize = COL_AXES + 4 * AXIS_WORDS; // 4 × [plate, target, velocity]
const SETPOINT_WORDS: usize = 3;
const COL_CELLS: usize = COL_SETPOINTS + 4 * SETPOINT_WORDS; // 3 × [cell, cal, tare, raw×5, wrench×5, time]
const CELL_WORDS: usize = 14;
const COL_DERIVED: usize = COL_CELLS + 3 * CELL_WORDS; // 7 floats, then void (flag, value), porosity (flag, value)
const _: () = assert!(COL_DERIVED + 11 == COLUMNS);

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    /// IEEE bit pattern, XOR against the previous row.
    Float,
    /// Integer, zigzag delta against the previous row.
    Int,
}

const KINDS: [Kind; COLUMNS] = column_kinds();

const fn column_kinds() -> [Kind; COLUMNS] {
    let mut kinds = [Kind::Float; COLUMNS];
    kinds[COL_SEQUENCE] = Kind::Int;
    let mut a = 0;
    while a < 4 {
        let base = COL_AXES + a * AXIS_WORDS;
        kinds[base] = Kind::Int; // plate
        kinds[base + 3] = Kind::Int; // state tag
        kinds[base + 4] = Kind::Int; // fault code
        kinds[COL_SETPOINTS + a * SETPOINT_WORDS] = Kind::Int; // plate
        a += 1;
    }
    let mut c = 0;
    while c < 3 {
        let base = COL_CELLS + c * CELL_WORDS;
        kinds[base] = Kind::Int; // cell
        kinds[base + 1] = Kind::Int; // calibration id (string index)
        kinds[base + 2] = Kind::Int; // tare count
        c += 1;
    }
    kinds[COL_DERIVED + 7] = Kind::Int; // void ratio present
    kinds[COL_DERIVED + 9] = Kind::Int; // porosity present
    kinds
}

/// Reusable scratch for encoding batches (the writer keeps one, so steady-state encoding
/// allocates nothing).
#[derive(Debug, Default)]
pub struct Encoder {
    strings: Vec<String>,
    rows: Vec<[u64; COLUMNS]>,
}

impl Encoder {
    /// Packs `samples` (consecutive, at least one) into `out`, which is cleared first.
    pub fn encode(&mut self, samples: &[Sample], out: &mut Vec<u8>) {
        self.strings.clear();
        self.rows.clear();
        for sample in samples {
            let row = flatten(sample, &mut self.strings);
            self.rows.push(row);
        }
        out.clear();
        out.push(CODEC_V1);
        out.extend_from_slice(&(samples.len() as u32).to_le_bytes());
        out.extend_from_slice(&(COLUMNS as u16).to_le_bytes());
        out.extend_from_slice(&(self.strings.len() as u16).to_le_bytes());
        for s in &self.strings {
            out.extend_from_slice(&(s.len() as u32).to_le_bytes());
            out.extend_from_slice(s.as_bytes());
        }
        for (col, kind) in KINDS.iter().enumerate() {
            let mut previous = 0u64;
            let mut pair = self.rows.chunks_exact(2);
            for rows in &mut pair {
                let a = transform(*kind, rows[0][col], previous);
                let b = transform(*kind, rows[1][col], rows[0][col]);
                previous = rows[1][col];
                let (na, nb) = (significant_bytes(a), significant_bytes(b));
                out.push(na as u8 | ((nb as u8) << 4));
                out.extend_from_slice(&a.to_le_bytes()[..na]);
                out.extend_from_slice(&b.to_le_bytes()[..nb]);
            }
            if let [last] = pair.remainder() {
                let a = transform(*kind, last[col], previous);
                let na = significant_bytes(a);
                out.push(na as u8);
                out.extend_from_slice(&a.to_le_bytes()[..na]);
            }
        }
    }
}

/// Unpacks a blob written by [`Encoder::encode`], calling `visit` with each sample in order.
/// `visit` returns `false` to stop early. Errors describe what is damaged.
pub fn decode(blob: &[u8], mut visit: impl FnMut(Sample) -> bool) -> Result<(), String> {
    let mut r = Reader { blob, at: 0 };
    let version = r.u8()?;
    if version != CODEC_V1 {
        return Err(format!("unknown sample codec version {version}"));
    }
    let count = r.u32()? as usize;
    let columns = r.u16()? as usize;
    if columns != COLUMNS {
        return Err(format!("{columns} columns per sample, expected {COLUMNS}"));
    }
    let string_count = r.u16()? as usize;
    let mut strings = Vec::with_capacity(string_count);
    for _ in 0..string_count {
        let len = r.u32()? as usize;
        let bytes = r.take(len)?;
        let s = std::str::from_utf8(bytes).map_err(|e| format!("calibration id: {e}"))?;
        strings.push(s.to_owned());
    }
    // Column-major words, count per column.
    let mut words = vec![0u64; COLUMNS * count];
    for (col, kind) in KINDS.iter().enumerate() {
        let column = &mut words[col * count..(col + 1) * count];
        let mut previous = 0u64;
        let mut i = 0;
        while i < count {
            let control = r.u8()?;
            let first_len = (control & 0x0f) as usize;
            let second_len = (control >> 4) as usize;
            let a = untransform(*kind, r.word(first_len)?, previous);
            column[i] = a;
            previous = a;
            i += 1;
            if i < count {
                let b = untransform(*kind, r.word(second_len)?, previous);
                column[i] = b;
                previous = b;
                i += 1;
            } else if second_len != 0 {
                return Err("padding nibble of the last control byte is not zero".into());
            }
        }
    }
    if r.at != blob.len() {
        return Err(format!(
            "{} trailing bytes after the samples",
            blob.len() - r.at
        ));
    }
    let mut row = [0u64; COLUMNS];
    for i in 0..count {
        for (col, word) in row.iter_mut().enumerate() {
            *word = words[col * count + i];
        }
        let sample = unflatten(&row, &strings).map_err(|e| format!("sample {i} of batch: {e}"))?;
        if !visit(sample) {
            break;
        }
    }
    Ok(())
}

fn transform(kind: Kind, value: u64, previous: u64) -> u64 {
    match kind {
        Kind::Float => value ^ previous,
        Kind::Int => {
            let delta = value.wrapping_sub(previous) as i64;
            ((delta << 1) ^ (delta >> 63)) as u64
        }
    }
}

fn untransform(kind: Kind, stored: u64, previous: u64) -> u64 {
    match kind {
        Kind::Float => stored ^ previous,
        Kind::Int => {
            let delta = ((stored >> 1) as i64) ^ -((stored & 1) as i64);
            previous.wrapping_add(delta as u64)
        }
    }
}

fn significant_bytes(word: u64) -> usize {
    (64 - word.leading_zeros() as usize).div_ceil(8)
}

struct Reader<'a> {
    blob: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, len: usize) -> Result<&'a [u8], String> {
        let end = self
            .at
            .checked_add(len)
            .filter(|&end| end <= self.blob.len());
        let Some(end) = end else {
            return Err(format!(
                "truncated: wanted {len} bytes at offset {}, blob has {}",
                self.at,
                self.blob.len()
            ));
        };
        let bytes = &self.blob[self.at..end];
        self.at = end;
        Ok(bytes)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, String> {
        let mut b = [0u8; 2];
        b.copy_from_slice(self.take(2)?);
        Ok(u16::from_le_bytes(b))
    }
    fn u32(&mut self) -> Result<u32, String> {
        let mut b = [0u8; 4];
        b.copy_from_slice(self.take(4)?);
        Ok(u32::from_le_bytes(b))
    }
    fn word(&mut self, len: usize) -> Result<u64, String> {
        if len > 8 {
            return Err(format!("byte count {len} in a control nibble (at most 8)"));
        }
        let mut b = [0u8; 8];
        b[..len].copy_from_slice(self.take(len)?);
        Ok(u64::from_le_bytes(b))
    }
}

fn string_index(strings: &mut Vec<String>, s: &str) -> u64 {
    match strings.iter().position(|known| known == s) {
        Some(i) => i as u64,
        None => {
            strings.push(s.to_owned());
            (strings.len() - 1) as u64
        }
    }
}

fn state_words(state: AxisState) -> (u64, u64) {
    match state {
        AxisState::Idle => (0, 0),
        AxisState::Moving => (1, 0),
        AxisState::Disabled => (2, 0),
        AxisState::Fault { code } => (3, u64::from(code)),
    }
}

fn optional(value: Option<f64>) -> (u64, u64) {
    match value {
        Some(v) => (1, v.to_bits()),
        None => (0, 0),
    }
}

fn flatten(s: &Sample, strings: &mut Vec<String>) -> [u64; COLUMNS] {
    let mut row = [0u64; COLUMNS];
    row[COL_SEQUENCE] = s.sequence;
    row[COL_TIME] = s.time_s.to_bits();
    for (a, axis) in s.axes.iter().enumerate() {
        let w = &mut row[COL_AXES + a * AXIS_WORDS..][..AXIS_WORDS];
        let (tag, code) = state_words(axis.state);
        w[0] = axis.plate.index() as u64;
        w[1] = axis.position_m.to_bits();
        w[2] = axis.velocity_m_per_s.to_bits();
        w[3] = tag;
        w[4] = code;
        w[5] = axis.time_s.to_bits();
    }
    for (p, setpoint) in s.setpoints.iter().enumerate() {
        let w = &mut row[COL_SETPOINTS + p * SETPOINT_WORDS..][..SETPOINT_WORDS];
        w[0] = setpoint.plate.index() as u64;
        w[1] = setpoint.target_position_m.to_bits();
        w[2] = setpoint.velocity_m_per_s.to_bits();
    }
    for (c, cell) in s.load_cells.iter().enumerate() {
        let w = &mut row[COL_CELLS + c * CELL_WORDS..][..CELL_WORDS];
        w[0] = cell.cell.index() as u64;
        w[1] = string_index(strings, &cell.calibration_id);
        w[2] = u64::from(cell.tare_count);
        for (k, raw) in cell.raw.iter().enumerate() {
            w[3 + k] = raw.to_bits();
        }
        for (k, component) in cell.wrench.to_array().iter().enumerate() {
            w[8 + k] = component.to_bits();
        }
        w[13] = cell.time_s.to_bits();
    }
    let d = &s.derived;
    let w = &mut row[COL_DERIVED..];
    for (k, v) in [
        d.lx_m,
        d.ly_m,
        d.lz_m,
        d.volume_m3,
        d.stress_x_pa,
        d.stress_y_pa,
        d.stress_z_pa,
    ]
    .iter()
    .enumerate()
    {
        w[k] = v.to_bits();
    }
    (w[7], w[8]) = optional(d.void_ratio);
    (w[9], w[10]) = optional(d.porosity);
    row
}

fn small(word: u64, what: &str, below: u64) -> Result<usize, String> {
    if word < below {
        Ok(word as usize)
    } else {
        Err(format!("{what} {word} out of range (below {below})"))
    }
}

fn unflatten(row: &[u64; COLUMNS], strings: &[String]) -> Result<Sample, String> {
    let f = |word: u64| f64::from_bits(word);
    let axis = |a: usize| -> Result<AxisStatus, String> {
        let w = &row[COL_AXES + a * AXIS_WORDS..][..AXIS_WORDS];
        let state = match w[3] {
            0 => AxisState::Idle,
            1 => AxisState::Moving,
            2 => AxisState::Disabled,
            3 => AxisState::Fault {
                code: u32::try_from(w[4]).map_err(|_| format!("fault code {} too large", w[4]))?,
            },
            tag => return Err(format!("axis state tag {tag} unknown")),
        };
        Ok(AxisStatus {
            plate: PlateId::ALL[small(w[0], "plate index", 4)?],
            position_m: f(w[1]),
            velocity_m_per_s: f(w[2]),
            state,
            time_s: f(w[5]),
        })
    };
    let setpoint = |p: usize| -> Result<AxisSetpoint, String> {
        let w = &row[COL_SETPOINTS + p * SETPOINT_WORDS..][..SETPOINT_WORDS];
        Ok(AxisSetpoint {
            plate: PlateId::ALL[small(w[0], "setpoint plate index", 4)?],
            target_position_m: f(w[1]),
            velocity_m_per_s: f(w[2]),
        })
    };
    let cell = |c: usize| -> Result<LoadCellReading, String> {
        let w = &row[COL_CELLS + c * CELL_WORDS..][..CELL_WORDS];
        let calibration = small(w[1], "calibration id index", strings.len() as u64)?;
        let mut raw = [0.0; 5];
        let mut wrench = [0.0; 5];
        for k in 0..5 {
            raw[k] = f(w[3 + k]);
            wrench[k] = f(w[8 + k]);
        }
        Ok(LoadCellReading {
            cell: LoadCellId::ALL[small(w[0], "load cell index", 3)?],
            calibration_id: strings[calibration].clone(),
            tare_count: u32::try_from(w[2])
                .map_err(|_| format!("tare count {} too large", w[2]))?,
            raw,
            wrench: Wrench5::from_array(wrench),
            time_s: f(w[13]),
        })
    };
    let d = &row[COL_DERIVED..];
    let flagged = |flag: u64, value: u64, what: &str| -> Result<Option<f64>, String> {
        match flag {
            0 => Ok(None),
            1 => Ok(Some(f(value))),
            other => Err(format!("{what} presence flag {other} (0 or 1)")),
        }
    };
    Ok(Sample {
        sequence: row[COL_SEQUENCE],
        time_s: f(row[COL_TIME]),
        axes: [axis(0)?, axis(1)?, axis(2)?, axis(3)?],
        setpoints: [setpoint(0)?, setpoint(1)?, setpoint(2)?, setpoint(3)?],
        load_cells: [cell(0)?, cell(1)?, cell(2)?],
        derived: Derived {
            lx_m: f(d[0]),
            ly_m: f(d[1]),
            lz_m: f(d[2]),
            volume_m3: f(d[3]),
            stress_x_pa: f(d[4]),
            stress_y_pa: f(d[5]),
            stress_z_pa: f(d[6]),
            void_ratio: flagged(d[7], d[8], "void ratio")?,
            porosity: flagged(d[9], d[10], "porosity")?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::synthetic::SampleGenerator;

    fn decode_all(blob: &[u8]) -> Vec<Sample> {
        let mut out = Vec::new();
        decode(blob, |s| {
            out.push(s);
            true
        })
        .expect("decodes");
        out
    }

    #[test]
    fn batches_round_trip_bit_for_bit_including_odd_values() {
        let mut generator = SampleGenerator::new(7);
        let mut samples: Vec<Sample> = (0..257).map(|_| generator.next_sample()).collect();
        // Values a naive codec would mangle: NaN payloads, signed zero, infinities, faults,
        // calibrations changing mid-batch, missing void ratio.
        samples[3].load_cells[1].raw[2] = f64::from_bits(0x7ff8_dead_beef_0001);
        samples[4].derived.stress_x_pa = -0.0;
        samples[5].axes[2].velocity_m_per_s = f64::NEG_INFINITY;
        samples[6].axes[1].state = AxisState::Fault { code: u32::MAX };
        samples[7].load_cells[0].calibration_id = "lc1-2026-12-01-retare".into();
        samples[7].load_cells[0].tare_count = 4;
        samples[8].derived.void_ratio = None;
        samples[9].sequence = u64::MAX;
        samples[10].sequence = 0;
        let mut blob = Vec::new();
        Encoder::default().encode(&samples, &mut blob);
        let back = decode_all(&blob);
        assert_eq!(back.len(), samples.len());
        for (a, b) in samples.iter().zip(&back) {
            // Compare bit patterns via the flattened words: NaN != NaN under PartialEq.
            let mut sa = Vec::new();
            let mut sb = Vec::new();
            assert_eq!(flatten(a, &mut sa), flatten(b, &mut sb));
            assert_eq!(sa, sb);
        }
        assert_eq!(back[4].derived.stress_x_pa.to_bits(), (-0.0f64).to_bits());
        assert_eq!(back[6].axes[1].state, AxisState::Fault { code: u32::MAX });
        assert_eq!(back[8].derived.void_ratio, None);
        assert_eq!(back[100], samples[100]);
    }

    #[test]
    fn arbitrary_bit_patterns_round_trip() {
        // Every float column random bits (NaNs, subnormals, infinities included), every
        // integer column a random valid value: what comes back must be the same words.
        let mut state = 0x1234_5678_9abc_def0u64;
        let mut next = move || {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        };
        let strings = vec!["a".to_owned(), "lc2-ß".to_owned(), String::new()];
        let mut rows = Vec::new();
        for _ in 0..777 {
            let mut row = [0u64; COLUMNS];
            for word in row.iter_mut() {
                *word = next();
            }
            for a in 0..4 {
                let base = COL_AXES + a * AXIS_WORDS;
                row[base] %= 4;
                row[base + 3] %= 4;
                row[base + 4] = if row[base + 3] == 3 {
                    row[base + 4] >> 32
                } else {
                    0
                };
                row[COL_SETPOINTS + a * SETPOINT_WORDS] %= 4;
            }
            for c in 0..3 {
                let base = COL_CELLS + c * CELL_WORDS;
                row[base] %= 3;
                row[base + 1] %= strings.len() as u64;
                row[base + 2] >>= 32;
            }
            for flag in [COL_DERIVED + 7, COL_DERIVED + 9] {
                row[flag] %= 2;
                if row[flag] == 0 {
                    row[flag + 1] = 0;
                }
            }
            rows.push(row);
        }
        let samples: Vec<Sample> = rows
            .iter()
            .map(|row| unflatten(row, &strings).expect("valid row"))
            .collect();
        let mut blob = Vec::new();
        Encoder::default().encode(&samples, &mut blob);
        let back = decode_all(&blob);
        assert_eq!(back.len(), rows.len());
        // The encoder builds its own string table, so compare through it.
        let mut table = Vec::new();
        for (sample, row) in back.iter().zip(&rows) {
            let words = flatten(sample, &mut table);
            for (col, (got, want)) in words.iter().zip(row).enumerate() {
                let is_calibration = (0..3).any(|c| col == COL_CELLS + c * CELL_WORDS + 1);
                if is_calibration {
                    assert_eq!(table[*got as usize], strings[*want as usize]);
                } else {
                    assert_eq!(got, want, "column {col}");
                }
            }
        }
    }

    #[test]
    fn realistic_batches_are_well_under_the_raw_size() {
        let mut generator = SampleGenerator::new(1);
        let samples: Vec<Sample> = (0..1000).map(|_| generator.next_sample()).collect();
        let mut blob = Vec::new();
        Encoder::default().encode(&samples, &mut blob);
        let bytes_per_sample = blob.len() as f64 / samples.len() as f64;
        // 91 words of 8 bytes is 728 raw; constant columns must cost almost nothing.
        assert!(bytes_per_sample < 500.0, "{bytes_per_sample} bytes/sample");
        assert!(
            bytes_per_sample > 100.0,
            "{bytes_per_sample} bytes/sample: noise vanished?"
        );
    }

    #[test]
    fn damaged_blobs_are_reported_not_misread() {
        let mut generator = SampleGenerator::new(2);
        let samples: Vec<Sample> = (0..10).map(|_| generator.next_sample()).collect();
        let mut blob = Vec::new();
        Encoder::default().encode(&samples, &mut blob);
        let truncated = decode(&blob[..blob.len() - 3], |_| true).unwrap_err();
        assert!(truncated.contains("truncated"), "{truncated}");
        let mut longer = blob.clone();
        longer.push(0);
        assert!(decode(&longer, |_| true).unwrap_err().contains("trailing"));
        let mut other_version = blob.clone();
        other_version[0] = 9;
        assert!(
            decode(&other_version, |_| true)
                .unwrap_err()
                .contains("version 9")
        );
    }

    #[test]
    fn zigzag_and_xor_invert_exactly() {
        for (value, previous) in [(0u64, 0u64), (1, 0), (0, 1), (u64::MAX, 0), (5, u64::MAX)] {
            for kind in [Kind::Float, Kind::Int] {
                let stored = transform(kind, value, previous);
                assert_eq!(untransform(kind, stored, previous), value);
            }
        }
        assert_eq!(transform(Kind::Int, 101, 100), 2);
        assert_eq!(significant_bytes(0), 0);
        assert_eq!(significant_bytes(0x100), 2);
        assert_eq!(significant_bytes(u64::MAX), 8);
    }
}
