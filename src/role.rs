//! The roles a token may have. Apart from the access layer ([`crate::auth`]) because the
//! configuration names them too, and the configuration must not import the access layer.

use serde::{Deserialize, Serialize};

/// What a token may do; each role includes the ones before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Read everything, follow the stream.
    Viewer,
    /// Also run protocols, jog, tare, take control.
    Operator,
    /// Also delete runs, read the audit log.
    Admin,
}
