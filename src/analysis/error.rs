//! The analysis's one error type: each message names the curve or run and the parameter at
//! fault, and says what to do.

use crate::store::{RunId, StoreError};

/// What can stop an analysis.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// The run's specimen lacks what the void ratio needs (mass, particle density).
    #[error(
        "run {run}: no void ratio: {detail}; record the specimen's `mass_kg` and \
         `particle_density_kg_per_m3` in the protocol"
    )]
    NoVoidRatio {
        /// The run.
        run: RunId,
        /// Which field was missing or bad.
        detail: String,
    },
    /// The curve needs the median particle radius (rescaling, fit) and has none.
    #[error(
        "curve `{curve}`: no particle radius: rescaling by r needs the specimen's \
         `median_diameter_m` (r = d/2)"
    )]
    MissingRadius {
        /// The curve's label.
        curve: String,
    },
    /// Too few usable points on the loading branch.
    #[error(
        "curve `{curve}`: {found} usable loading points ({context}); at least {needed} are needed"
    )]
    TooFewPoints {
        /// The curve's label.
        curve: String,
        /// Points found.
        found: usize,
        /// Points needed.
        needed: usize,
        /// Where they went (dropped samples, the stress range ...).
        context: String,
    },
    /// A curve given as points has stresses that do not increase.
    #[error(
        "curve `{curve}`: stress not increasing at point {index} ({previous_pa} Pa then \
         {value_pa} Pa); give the loading branch only, sorted by stress"
    )]
    NonMonotone {
        /// The curve's label.
        curve: String,
        /// Index of the offending point.
        index: usize,
        /// The stress before it (Pa).
        previous_pa: f64,
        /// Its stress (Pa).
        value_pa: f64,
    },
    /// A value in a curve is not usable (NaN, non-positive stress, E ≤ −1 ...).
    #[error("curve `{curve}`: point {index}: {message}")]
    BadPoint {
        /// The curve's label.
        curve: String,
        /// Index of the point.
        index: usize,
        /// What is wrong with it.
        message: String,
    },
    /// An option out of range.
    #[error("parameter `{name}`: {message}")]
    InvalidParameter {
        /// The parameter (as named in the API and CLI).
        name: &'static str,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The fit found no answer (no start, or parameters that cannot be told apart).
    #[error("fit: {0}")]
    FitFailed(String),
    /// Reading the run failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Drawing or writing a figure failed.
    #[error("figure {name}: {message}")]
    Figure {
        /// The figure's file name.
        name: String,
        /// What failed.
        message: String,
    },
}

impl AnalysisError {
    /// An invalid parameter.
    pub fn parameter(name: &'static str, message: impl Into<String>) -> Self {
        AnalysisError::InvalidParameter {
            name,
            message: message.into(),
        }
    }
}
