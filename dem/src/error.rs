//! The one error type of the crate: every message names the parameter and the bad value.

/// Everything that can go wrong when building or running a DEM world.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DemError {
    /// A parameter is out of its allowed range (or NaN / infinite).
    #[error("invalid parameter `{name}` = {value}: {requirement}")]
    InvalidParameter {
        /// Field name, e.g. `radius` or `contact.cohesion_range`.
        name: &'static str,
        /// The offending value as given.
        value: f64,
        /// What would have been accepted.
        requirement: &'static str,
    },
    /// A geometric set-up that cannot work (empty box, disc outside the walls, ...).
    #[error("invalid configuration: {0}")]
    InvalidConfiguration(String),
    /// Reading or writing a saved world or configuration failed.
    #[error("(de)serialisation failed: {0}")]
    Serialization(#[from] serde_json::Error),
}

/// Result with [`DemError`].
pub type Result<T> = std::result::Result<T, DemError>;

/// Check that `value` is finite and `> 0`.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(DemError::InvalidParameter {
            name,
            value,
            requirement: "must be finite and > 0",
        })
    }
}

/// Check that `value` is finite and `>= 0`.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(DemError::InvalidParameter {
            name,
            value,
            requirement: "must be finite and >= 0",
        })
    }
}

/// Check that `value` is finite.
pub(crate) fn finite(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(DemError::InvalidParameter {
            name,
            value,
            requirement: "must be finite",
        })
    }
}
