//! Drive register maps (`hardware/drives/*.toml`): where a drive keeps its control word, status
//! word, setpoints and readbacks, their types, scaling and 32-bit word order, and which bits of
//! the control and status words mean what. A map is data, so a new drive model needs a file,
//! not code. Maps are validated as a whole: overlapping registers, duplicate bits and bad
//! scales are reported with the key they concern.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::checked_file::{CheckedFile, FileError};
use biax_rig::description::{Problem, Provenance};

/// The two register tables a drive value can live in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Table {
    /// Read/write (function codes 3, 6, 16).
    Holding,
    /// Read-only (function code 4).
    Input,
}

/// How a value is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ValueType {
    /// One register, unsigned.
    U16,
    /// One register, two's complement.
    I16,
    /// Two registers, unsigned.
    U32,
    /// Two registers, two's complement.
    I32,
}

impl ValueType {
    /// Registers the value occupies.
    pub fn width(self) -> u16 {
        match self {
            ValueType::U16 | ValueType::I16 => 1,
            ValueType::U32 | ValueType::I32 => 2,
        }
    }

    fn range(self) -> (i64, i64) {
        match self {
            ValueType::U16 => (0, u16::MAX as i64),
            ValueType::I16 => (i16::MIN as i64, i16::MAX as i64),
            ValueType::U32 => (0, u32::MAX as i64),
            ValueType::I32 => (i32::MIN as i64, i32::MAX as i64),
        }
    }
}

/// Which half of a 32-bit value comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WordOrder {
    /// High word at the lower address (Modbus "big-endian").
    HighFirst,
    /// Low word at the lower address.
    LowFirst,
}

/// One value in the map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Register {
    /// Which table.
    pub table: Table,
    /// Address of the (first) register, 0-based as on the wire.
    pub address: u16,
    /// How it is stored.
    #[serde(rename = "type")]
    pub value_type: ValueType,
    /// SI units per count (m, m/s, m/s²); absent for words and codes.
    #[serde(default)]
    pub scale: Option<f64>,
}

/// The drive as a whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveInfo {
    /// A name people recognise.
    pub name: String,
    /// Where the map came from.
    pub provenance: Provenance,
    /// Word order of 32-bit values.
    pub word_order: WordOrder,
    /// How long one request may take before it counts as timed out (s).
    pub timeout_s: f64,
}

/// A drive register map, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveMap {
    /// The drive.
    pub drive: DriveInfo,
    /// Registers by role: control_word, status_word, target_position, profile_velocity,
    /// profile_acceleration, actual_position, actual_velocity, fault_code.
    pub registers: BTreeMap<String, Register>,
    /// Control word bits: enable, start_move, stop, fault_reset, velocity_mode.
    pub control_bits: BTreeMap<String, u8>,
    /// Status word bits: ready, moving, target_reached, fault.
    pub status_bits: BTreeMap<String, u8>,
}

/// Registers every map must have, and the table each may live in (`None`: either).
const REGISTERS: [(&str, Option<Table>, bool); 8] = [
    ("control_word", Some(Table::Holding), false),
    ("status_word", None, false),
    ("target_position", Some(Table::Holding), true),
    ("profile_velocity", Some(Table::Holding), true),
    ("profile_acceleration", Some(Table::Holding), true),
    ("actual_position", None, true),
    ("actual_velocity", None, true),
    ("fault_code", None, false),
];
const CONTROL_BITS: [&str; 5] = [
    "enable",
    "start_move",
    "stop",
    "fault_reset",
    "velocity_mode",
];
const STATUS_BITS: [&str; 4] = ["ready", "moving", "target_reached", "fault"];

/// A drive map that cannot be used, with every problem.
pub type MapError = FileError;

impl CheckedFile for DriveMap {
    const WHAT: &'static str = "drive map";

    fn problems(&self) -> Vec<Problem> {
        DriveMap::problems(self)
    }
}

impl DriveMap {
    /// Parse and validate TOML text.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self, MapError> {
        Self::parse_checked(text, source_name)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, MapError> {
        Self::read_checked(path)
    }

    fn problems(&self) -> Vec<Problem> {
        let mut out = Vec::new();
        let mut bad = |key: String, message: String| out.push(Problem { key, message });
        if !(self.drive.timeout_s.is_finite()
            && self.drive.timeout_s > 0.0
            && self.drive.timeout_s <= 10.0)
        {
            bad(
                "drive.timeout_s".into(),
                format!("= {} s must be in (0, 10] s", self.drive.timeout_s),
            );
        }
        for (name, table, scaled) in REGISTERS {
            let key = format!("registers.{name}");
            let Some(r) = self.registers.get(name) else {
                bad(key, "is missing".into());
                continue;
            };
            if let Some(t) = table
                && r.table != t
            {
                bad(
                    key.clone(),
                    format!("must be in the {t:?} table (it is written)").to_lowercase(),
                );
            }
            match (scaled, r.scale) {
                (true, None) => bad(key.clone(), "needs a scale (SI units per count)".into()),
                (true, Some(s)) if !(s.is_finite() && s > 0.0) => bad(
                    key.clone(),
                    format!("scale = {s} must be a finite number > 0"),
                ),
                (false, Some(_)) => {
                    bad(key.clone(), "is a word or a code: it takes no scale".into())
                }
                _ => {}
            }
            if !scaled && r.value_type.width() != 1 {
                bad(key.clone(), "must be a 16-bit register (u16 or i16)".into());
            }
            if u32::from(r.address) + u32::from(r.value_type.width()) > 65_536 {
                bad(
                    key,
                    format!("address {} leaves the 16-bit address space", r.address),
                );
            }
        }
        for name in self.registers.keys() {
            if !REGISTERS.iter().any(|(n, _, _)| n == name) {
                bad(
                    format!("registers.{name}"),
                    "is not a register role biax knows".into(),
                );
            }
        }
        // No two values may share a register of the same table.
        let regs: Vec<(&String, &Register)> = self.registers.iter().collect();
        for (i, (na, a)) in regs.iter().enumerate() {
            for (nb, b) in &regs[i + 1..] {
                let overlap = a.table == b.table
                    && a.address < b.address + b.value_type.width()
                    && b.address < a.address + a.value_type.width();
                if overlap {
                    bad(
                        format!("registers.{nb}"),
                        format!("overlaps registers.{na} ({:?} {})", a.table, a.address)
                            .to_lowercase(),
                    );
                }
            }
        }
        for (section, names, bits) in [
            ("control_bits", &CONTROL_BITS[..], &self.control_bits),
            ("status_bits", &STATUS_BITS[..], &self.status_bits),
        ] {
            for name in names {
                match bits.get(*name) {
                    None => bad(format!("{section}.{name}"), "is missing".into()),
                    Some(b) if *b > 15 => bad(
                        format!("{section}.{name}"),
                        format!("= {b} is not a bit of a 16-bit word (0-15)"),
                    ),
                    Some(_) => {}
                }
            }
            for (name, bit) in bits {
                if !names.contains(&name.as_str()) {
                    bad(
                        format!("{section}.{name}"),
                        "is not a bit biax knows".into(),
                    );
                }
                if let Some((other, _)) = bits.iter().find(|(n, b)| *n < name && *b == bit) {
                    bad(
                        format!("{section}.{name}"),
                        format!("uses bit {bit}, already {section}.{other}"),
                    );
                }
            }
        }
        out
    }

    /// A register by role (validated maps have them all).
    pub fn register(&self, role: &str) -> Option<&Register> {
        self.registers.get(role)
    }
}

/// Why a value cannot be encoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// Not a finite number.
    #[error("{0} is not a finite number")]
    NotFinite(f64),
    /// Outside what the register can hold.
    #[error("{value} is {counts} counts, outside the register's range [{min}, {max}]")]
    OutOfRange {
        /// The value (SI).
        value: f64,
        /// In counts.
        counts: i64,
        /// Smallest count.
        min: i64,
        /// Largest count.
        max: i64,
    },
}

/// Encode an SI value (or a raw count, with no scale) into the register words, in order.
pub fn encode(reg: &Register, order: WordOrder, value: f64) -> Result<Vec<u16>, EncodeError> {
    if !value.is_finite() {
        return Err(EncodeError::NotFinite(value));
    }
    let counts_f = (value / reg.scale.unwrap_or(1.0)).round();
    let (min, max) = reg.value_type.range();
    if counts_f < min as f64 || counts_f > max as f64 {
        return Err(EncodeError::OutOfRange {
            value,
            counts: counts_f as i64,
            min,
            max,
        });
    }
    let counts = counts_f as i64;
    Ok(match reg.value_type {
        // Truncating to 16 bits keeps two's complement for i16.
        ValueType::U16 | ValueType::I16 => vec![counts as u16],
        ValueType::U32 | ValueType::I32 => {
            let bits = counts as u32;
            let (hi, lo) = ((bits >> 16) as u16, bits as u16);
            match order {
                WordOrder::HighFirst => vec![hi, lo],
                WordOrder::LowFirst => vec![lo, hi],
            }
        }
    })
}

/// Decode register words (in address order) into an SI value (or a raw count, with no scale).
pub fn decode(reg: &Register, order: WordOrder, words: &[u16]) -> Option<f64> {
    let counts: i64 = match (reg.value_type, words) {
        (ValueType::U16, [w]) => i64::from(*w),
        (ValueType::I16, [w]) => i64::from(*w as i16),
        (t @ (ValueType::U32 | ValueType::I32), [a, b]) => {
            let (hi, lo) = match order {
                WordOrder::HighFirst => (*a, *b),
                WordOrder::LowFirst => (*b, *a),
            };
            let bits = (u32::from(hi) << 16) | u32::from(lo);
            if t == ValueType::I32 {
                i64::from(bits as i32)
            } else {
                i64::from(bits)
            }
        }
        _ => return None,
    };
    Some(counts as f64 * reg.scale.unwrap_or(1.0))
}

/// A shipped drive map (`hardware/drives/NAME`), for tests.
#[cfg(test)]
pub(crate) fn shipped(name: &str) -> DriveMap {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../hardware/drives")
        .join(name);
    DriveMap::from_file(&path).unwrap_or_else(|e| panic!("{e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_shipped_maps_are_valid_and_differ() {
        let a = shipped("generic_positioning.toml");
        let b = shipped("compact_servo.toml");
        assert_ne!(a.drive.word_order, b.drive.word_order);
        assert_ne!(
            a.register("target_position").unwrap().address,
            b.register("target_position").unwrap().address
        );
        assert_ne!(a.status_bits["moving"], b.status_bits["moving"]);
    }

    #[test]
    fn values_round_trip_through_both_word_orders() {
        for map in [
            shipped("generic_positioning.toml"),
            shipped("compact_servo.toml"),
        ] {
            let reg = *map.register("target_position").unwrap();
            for x in [-0.065, -1e-6, 0.0, 0.0123456, 0.065] {
                let words = encode(&reg, map.drive.word_order, x).unwrap();
                assert_eq!(words.len(), 2);
                let back = decode(&reg, map.drive.word_order, &words).unwrap();
                assert!(
                    (back - x).abs() <= reg.scale.unwrap() / 2.0 + 1e-15,
                    "{x} → {words:?} → {back}"
                );
            }
        }
        // High word first: −1 count is 0xFFFF 0xFFFF; 65536 counts is 0x0001 0x0000.
        let reg = Register {
            table: Table::Holding,
            address: 0,
            value_type: ValueType::I32,
            scale: None,
        };
        assert_eq!(
            encode(&reg, WordOrder::HighFirst, 65536.0).unwrap(),
            vec![1, 0]
        );
        assert_eq!(
            encode(&reg, WordOrder::LowFirst, 65536.0).unwrap(),
            vec![0, 1]
        );
        assert_eq!(
            decode(&reg, WordOrder::HighFirst, &[0xFFFF, 0xFFFF]),
            Some(-1.0)
        );
        let r16 = Register {
            value_type: ValueType::I16,
            ..reg
        };
        assert_eq!(
            decode(
                &r16,
                WordOrder::HighFirst,
                &encode(&r16, WordOrder::HighFirst, -5.0).unwrap()
            ),
            Some(-5.0)
        );
    }

    #[test]
    fn out_of_range_and_non_finite_values_are_refused() {
        let reg = Register {
            table: Table::Holding,
            address: 0,
            value_type: ValueType::U32,
            scale: Some(1e-7),
        };
        assert!(matches!(
            encode(&reg, WordOrder::HighFirst, -0.001),
            Err(EncodeError::OutOfRange { .. })
        ));
        assert!(matches!(
            encode(&reg, WordOrder::HighFirst, f64::NAN),
            Err(EncodeError::NotFinite(_))
        ));
        assert!(
            encode(&reg, WordOrder::HighFirst, 400.0).is_ok(),
            "4.0e9 counts fit a u32"
        );
        assert!(
            encode(&reg, WordOrder::HighFirst, 500.0).is_err(),
            "5.0e9 counts fit no u32"
        );
    }

    fn text() -> String {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../hardware/drives/generic_positioning.toml");
        std::fs::read_to_string(path).unwrap()
    }

    fn problems(t: &str) -> String {
        DriveMap::from_toml(t, "test.toml").unwrap_err().to_string()
    }

    #[test]
    fn overlapping_registers_are_refused() {
        let t = text().replace(
            "profile_velocity = { table = \"holding\", address = 4",
            "profile_velocity = { table = \"holding\", address = 3",
        );
        let e = problems(&t);
        assert!(e.contains("overlaps registers."), "{e}");
    }

    #[test]
    fn duplicate_bits_missing_roles_and_bad_scales_are_refused() {
        let e = problems(&text().replace("moving = 1", "moving = 0"));
        assert!(
            e.contains("status_bits.ready") || e.contains("status_bits.moving"),
            "{e}"
        );
        assert!(e.contains("uses bit 0"), "{e}");
        let e = problems(&text().replace(
            "fault_code = { table = \"input\", address = 6, type = \"u16\" }\n",
            "",
        ));
        assert!(e.contains("registers.fault_code is missing"), "{e}");
        let e = problems(&text().replace(
            "scale = 1e-7 }     # m per count (0.1 µm)",
            "scale = -1.0 }",
        ));
        assert!(
            e.contains("registers.target_position scale = -1 must be a finite number > 0"),
            "{e}"
        );
        let e = problems(&text().replace(
            "target_position = { table = \"holding\"",
            "target_position = { table = \"input\"",
        ));
        assert!(
            e.contains("registers.target_position must be in the holding table"),
            "{e}"
        );
        let e = problems(&text().replace("enable = 0", "enable = 16"));
        assert!(e.contains("control_bits.enable = 16 is not a bit"), "{e}");
    }
}
