//! Where a physical value came from: measured, from the paper, or assumed.

use serde::{Deserialize, Serialize};

/// Where a value came from, so an operator can tell measured facts from defaults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Provenance {
    /// Measured on this rig.
    Measured,
    /// Stated in the paper or its references.
    Paper,
    /// An assumption (a placeholder until somebody measures it).
    Assumed,
}

impl std::fmt::Display for Provenance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Provenance::Measured => "measured",
            Provenance::Paper => "from the paper",
            Provenance::Assumed => "assumed",
        })
    }
}
