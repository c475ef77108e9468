//! Load-cell amplifiers on Modbus: a map file (`hardware/amplifiers/*.toml`) says where the five
//! channel values of a cell are, their type, word order and scale (amplifier units per count),
//! and optionally a status word with an overload bit; [`ModbusLoadCell`] reads them in one
//! request and puts them through the cell's calibration.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::bus::Device;
use crate::checked_file::{CheckedFile, FileError};
use crate::map::{Register, Table, WordOrder, decode};
use biax_rig::calibration::{Calibration, TareRecord};
use biax_rig::clock::Clock;
use biax_rig::description::{Problem, Provenance};
use biax_rig::error::{Error, ErrorKind};
use biax_rig::traits::LoadCell;
use biax_rig::types::{LoadCellId, LoadCellReading};

/// The amplifier as a whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AmplifierInfo {
    /// A name people recognise.
    pub name: String,
    /// Where the map came from.
    pub provenance: Provenance,
    /// Word order of 32-bit values.
    pub word_order: WordOrder,
    /// How long one request may take (s).
    pub timeout_s: f64,
}

/// An optional status word.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AmplifierStatus {
    /// The register (16 bits).
    pub register: Register,
    /// The bit that says a channel is overloaded (0–15).
    pub overload_bit: u8,
}

/// An amplifier register map, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AmplifierMap {
    /// The amplifier.
    pub amplifier: AmplifierInfo,
    /// Channel 1; channels 2–5 follow at consecutive addresses, one value width apart. The
    /// scale is in amplifier units (what the calibration takes) per count.
    pub channels: Register,
    /// An overload flag, if the amplifier has one.
    #[serde(default)]
    pub status: Option<AmplifierStatus>,
}

/// An amplifier map that cannot be used, with every problem.
pub type AmplifierMapError = FileError;

impl CheckedFile for AmplifierMap {
    const WHAT: &'static str = "amplifier map";

    fn problems(&self) -> Vec<Problem> {
        AmplifierMap::problems(self)
    }
}

impl AmplifierMap {
    /// Parse and validate TOML text.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self, AmplifierMapError> {
        Self::parse_checked(text, source_name)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, AmplifierMapError> {
        Self::read_checked(path)
    }

    fn problems(&self) -> Vec<Problem> {
        let mut out = Vec::new();
        let mut bad = |key: &str, message: String| {
            out.push(Problem {
                key: key.into(),
                message,
            })
        };
        let t = self.amplifier.timeout_s;
        if !(t.is_finite() && t > 0.0 && t <= 10.0) {
            bad(
                "amplifier.timeout_s",
                format!("= {t} s must be in (0, 10] s"),
            );
        }
        match self.channels.scale {
            None => bad(
                "channels",
                "needs a scale (amplifier units per count)".into(),
            ),
            Some(s) if !(s.is_finite() && s > 0.0) => bad(
                "channels",
                format!("scale = {s} must be a finite number > 0"),
            ),
            Some(_) => {}
        }
        if u32::from(self.channels.address) + self.channels_len() > 65_536 {
            bad(
                "channels",
                format!(
                    "address {} leaves the 16-bit address space",
                    self.channels.address
                ),
            );
        }
        if let Some(s) = &self.status {
            if s.register.value_type.width() != 1 || s.register.scale.is_some() {
                bad(
                    "status.register",
                    "must be a 16-bit word (u16 or i16) without a scale".into(),
                );
            }
            if s.overload_bit > 15 {
                bad(
                    "status.overload_bit",
                    format!("= {} is not a bit of a 16-bit word (0-15)", s.overload_bit),
                );
            }
            let (a, n) = (u32::from(self.channels.address), self.channels_len());
            let sa = u32::from(s.register.address);
            if s.register.table == self.channels.table && sa >= a && sa < a + n {
                bad(
                    "status.register",
                    format!("overlaps the channels ({a}..{})", a + n),
                );
            }
        }
        out
    }

    /// Registers the five channels occupy.
    pub fn channels_len(&self) -> u32 {
        5 * u32::from(self.channels.value_type.width())
    }

    /// The five channel values (amplifier units) from the words read at `channels.address`.
    pub fn decode_channels(&self, words: &[u16]) -> Option<[f64; 5]> {
        let w = usize::from(self.channels.value_type.width());
        if words.len() != 5 * w {
            return None;
        }
        let mut out = [0.0; 5];
        for (k, v) in out.iter_mut().enumerate() {
            *v = decode(
                &self.channels,
                self.amplifier.word_order,
                &words[k * w..(k + 1) * w],
            )?;
        }
        Some(out)
    }
}

/// One load cell read through a Modbus amplifier.
#[derive(Debug)]
pub struct ModbusLoadCell {
    id: LoadCellId,
    device: Device,
    map: AmplifierMap,
    calibration: Calibration,
    clock: Clock,
    /// Readings averaged for a tare.
    tare_readings: usize,
}

impl ModbusLoadCell {
    /// A cell on an amplifier.
    pub fn new(
        id: LoadCellId,
        device: Device,
        map: AmplifierMap,
        calibration: Calibration,
        clock: Clock,
    ) -> Self {
        ModbusLoadCell {
            id,
            device,
            map,
            calibration,
            clock,
            tare_readings: 16,
        }
    }

    async fn read_table(
        &self,
        table: Table,
        address: u16,
        quantity: u16,
    ) -> Result<Vec<u16>, Error> {
        match table {
            Table::Holding => self.device.read_holding(address, quantity).await,
            Table::Input => self.device.read_input(address, quantity).await,
        }
    }

    /// The raw channels now (amplifier units).
    pub async fn read_raw(&mut self) -> Result<[f64; 5], Error> {
        let ch = self.map.channels;
        let words = self
            .read_table(ch.table, ch.address, self.map.channels_len() as u16)
            .await
            .map_err(|e| self.context(e))?;
        let raw = self.map.decode_channels(&words).ok_or_else(|| {
            Error::new(
                ErrorKind::Garbled,
                format!(
                    "load cell {}: the channel words could not be decoded",
                    self.id
                ),
            )
        })?;
        if let Some(s) = self.map.status {
            let w = self
                .read_table(s.register.table, s.register.address, 1)
                .await
                .map_err(|e| self.context(e))?;
            if w.first().is_some_and(|w| w & (1 << s.overload_bit) != 0) {
                return Err(Error::new(
                    ErrorKind::Fault,
                    format!("load cell {}: the amplifier reports an overload", self.id),
                ));
            }
        }
        Ok(raw)
    }

    /// The bus's error with the cell in front (its message carries the bus error's, so that
    /// is not attached as the source as well; see `ModbusAxis::context`).
    fn context(&self, e: Error) -> Error {
        Error::new(e.kind(), format!("load cell {}: {}", self.id, e.message()))
    }
}

impl LoadCell for ModbusLoadCell {
    fn id(&self) -> LoadCellId {
        self.id
    }

    async fn read(&mut self) -> Result<LoadCellReading, Error> {
        let raw = self.read_raw().await?;
        Ok(LoadCellReading {
            cell: self.id,
            calibration_id: self.calibration.id.clone(),
            tare_count: self.calibration.tares.len() as u32,
            raw,
            wrench: self.calibration.apply(&raw),
            time_s: self.clock.now_s(),
        })
    }

    async fn tare(&mut self) -> Result<TareRecord, Error> {
        // Average a burst, so the noise of one reading does not become the new zero.
        let mut sum = [0.0; 5];
        for _ in 0..self.tare_readings {
            let raw = self.read_raw().await?;
            for k in 0..5 {
                sum[k] += raw[k] / self.tare_readings as f64;
            }
        }
        Ok(self.calibration.tare(sum, self.clock.now_s()))
    }
}
