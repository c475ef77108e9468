//! Five-component load-cell calibration: zero offsets and a 5×5 matrix from raw channels to a
//! [`Wrench5`], with an id, a validity range, a source note and a record of every tare.

use chrono::NaiveDate;
use nalgebra::{Matrix5, Vector5};
use serde::{Deserialize, Serialize};

use crate::provenance::Provenance;
use crate::types::Wrench5;

/// A calibration of one load cell: `wrench = matrix · (raw − offsets)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Identifies this calibration in every reading and run record.
    pub id: String,
    /// First day the calibration may be used.
    pub valid_from: NaiveDate,
    /// Last day the calibration may be used.
    pub valid_until: NaiveDate,
    /// Where the numbers came from (certificate, procedure, or "assumed").
    pub source: String,
    /// Whether the numbers are measured, from a publication, or assumed.
    pub provenance: Provenance,
    /// Raw channel values at zero load (amplifier units).
    pub offsets: [f64; 5],
    /// Rows: normal force (N), shear 1 (N), shear 2 (N), moment 1 (N·m), moment 2 (N·m);
    /// columns: raw channels 1–5.
    pub matrix: [[f64; 5]; 5],
    /// Every tare applied since the calibration was loaded, oldest first.
    #[serde(default)]
    pub tares: Vec<TareRecord>,
}

/// One tare: the offsets replaced and by what.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TareRecord {
    /// When, on the rig clock (s).
    pub time_s: f64,
    /// When, as wall-clock time (RFC 3339), for the run record.
    pub wall_time: String,
    /// Offsets before the tare.
    pub previous_offsets: [f64; 5],
    /// Offsets after the tare (the raw values read at zero load).
    pub new_offsets: [f64; 5],
}

/// Why a calibration cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// A matrix entry or offset is NaN or infinite.
    #[error("{field} contains a value that is not a finite number")]
    NotFinite {
        /// Which part of the calibration.
        field: &'static str,
    },
    /// The matrix has no usable inverse, so raw channels cannot be recovered from a wrench and
    /// different loads would read the same.
    #[error(
        "matrix is not invertible (rank {rank} of 5, condition number {condition:.3e}): some load would read as zero"
    )]
    Singular {
        /// Numerical rank found.
        rank: usize,
        /// Ratio of largest to smallest singular value.
        condition: f64,
    },
    /// The validity range is empty.
    #[error("valid_from {from} is after valid_until {until}")]
    EmptyValidity {
        /// Start.
        from: NaiveDate,
        /// End.
        until: NaiveDate,
    },
}

/// Above this condition number we call the matrix singular: beyond it, the channel noise of a
/// real amplifier (~1e-6 relative) is amplified into errors comparable to the signal.
const MAX_CONDITION: f64 = 1e10;

impl Calibration {
    /// An identity calibration (raw channels are the wrench in SI), for simulators and tests.
    pub fn identity(id: &str, source: &str) -> Self {
        let mut matrix = [[0.0; 5]; 5];
        for (i, row) in matrix.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        Calibration {
            id: id.to_string(),
            valid_from: NaiveDate::from_ymd_opt(2000, 1, 1).unwrap_or_default(),
            valid_until: NaiveDate::from_ymd_opt(2100, 12, 31).unwrap_or_default(),
            source: source.to_string(),
            provenance: Provenance::Assumed,
            offsets: [0.0; 5],
            matrix,
            tares: Vec::new(),
        }
    }

    fn matrix5(&self) -> Matrix5<f64> {
        Matrix5::from_fn(|r, c| self.matrix[r][c])
    }

    /// Check the calibration can be used: finite, invertible, non-empty validity.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        if self.offsets.iter().any(|v| !v.is_finite()) {
            return Err(CalibrationError::NotFinite { field: "offsets" });
        }
        if self.matrix.iter().flatten().any(|v| !v.is_finite()) {
            return Err(CalibrationError::NotFinite { field: "matrix" });
        }
        if self.valid_from > self.valid_until {
            return Err(CalibrationError::EmptyValidity {
                from: self.valid_from,
                until: self.valid_until,
            });
        }
        let sv = self.matrix5().singular_values();
        let max = sv.max();
        let min = sv.min();
        let condition = if min > 0.0 { max / min } else { f64::INFINITY };
        if condition.is_nan() || condition > MAX_CONDITION || max == 0.0 {
            let rank = sv.iter().filter(|&&s| s > max * 1e-12).count();
            return Err(CalibrationError::Singular { rank, condition });
        }
        Ok(())
    }

    /// Is the calibration valid on this day?
    pub fn is_valid_on(&self, day: NaiveDate) -> bool {
        self.valid_from <= day && day <= self.valid_until
    }

    /// Raw channels → wrench.
    pub fn apply(&self, raw: &[f64; 5]) -> Wrench5 {
        let r = Vector5::from_fn(|i, _| raw[i] - self.offsets[i]);
        let w = self.matrix5() * r;
        Wrench5::from_array([w[0], w[1], w[2], w[3], w[4]])
    }

    /// Wrench → the raw channels that would read as it (used by the simulators, so the real
    /// calibration path runs on simulated data). `None` if the matrix is singular.
    pub fn invert(&self, wrench: &Wrench5) -> Option<[f64; 5]> {
        let inv = self.matrix5().try_inverse()?;
        let w = Vector5::from(wrench.to_array());
        let r = inv * w;
        Some(std::array::from_fn(|i| r[i] + self.offsets[i]))
    }

    /// Replace the offsets by the raw values read at zero load, and record it.
    pub fn tare(&mut self, raw_at_zero: [f64; 5], time_s: f64) -> TareRecord {
        let record = TareRecord {
            time_s,
            wall_time: chrono::Utc::now().to_rfc3339(),
            previous_offsets: self.offsets,
            new_offsets: raw_at_zero,
        };
        self.offsets = raw_at_zero;
        self.tares.push(record.clone());
        record
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cross_talk() -> Calibration {
        let mut c = Calibration::identity("LC-test", "test");
        // A realistic cell: gains of hundreds of N per mV/V, a few % cross-talk.
        c.matrix = [
            [500.0, 12.0, -8.0, 0.5, 0.2],
            [6.0, 250.0, 4.0, -0.3, 0.1],
            [-5.0, 3.0, 250.0, 0.2, -0.4],
            [0.1, -0.2, 0.3, 20.0, 0.6],
            [0.2, 0.1, -0.1, 0.5, 20.0],
        ];
        c.offsets = [0.01, -0.02, 0.003, 0.0, 0.05];
        c
    }

    #[test]
    fn raw_to_wrench_to_raw_round_trip() {
        let c = cross_talk();
        c.validate().unwrap();
        let raw = [0.3, -0.01, 0.02, 0.004, -0.002];
        let w = c.apply(&raw);
        let back = c.invert(&w).unwrap();
        for i in 0..5 {
            assert!(
                (back[i] - raw[i]).abs() < 1e-12,
                "channel {i}: {} vs {}",
                back[i],
                raw[i]
            );
        }
        // And wrench → raw → wrench.
        let w0 = Wrench5::from_array([146.0, 1.5, -0.7, 0.02, -0.01]);
        let w1 = c.apply(&c.invert(&w0).unwrap());
        for (a, b) in w0.to_array().iter().zip(w1.to_array()) {
            assert!((a - b).abs() < 1e-9);
        }
    }

    #[test]
    fn singular_matrix_is_rejected() {
        let mut c = cross_talk();
        c.matrix[4] = c.matrix[3]; // two identical rows: rank 4
        let err = c.validate().unwrap_err();
        assert!(
            matches!(err, CalibrationError::Singular { rank: 4, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("not invertible"));
    }

    #[test]
    fn tare_zeroes_the_reading_and_is_recorded() {
        let mut c = cross_talk();
        let raw = [0.02, 0.01, -0.01, 0.001, 0.0];
        assert!(c.apply(&raw).normal_force_n.abs() > 1.0);
        c.tare(raw, 3.5);
        assert_eq!(c.tares.len(), 1);
        assert_eq!(c.tares[0].new_offsets, raw);
        assert!(c.apply(&raw).to_array().iter().all(|v| v.abs() < 1e-12));
    }
}
