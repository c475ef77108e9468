//! Why the control task refused a request: the rig's refusals keep the hardware error's kind,
//! so the API can tell a dead link (503) from a refused command (422) or a faulted drive (409).

use biax_rig::ErrorKind;

/// Why the control task refused a request.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlError {
    /// Not now (a run is active, the rig is stopped by the supervisor, ...): 409.
    Conflict(String),
    /// No such run: 404.
    NotFound(String),
    /// The rig refused or failed the request: what kind of failure (a limit, a lost link, a
    /// drive fault) and the rig's message.
    Rig {
        /// The hardware error's kind.
        kind: ErrorKind,
        /// The rig's message, for people.
        message: String,
    },
    /// The control task is gone: 503.
    Unavailable,
}

impl From<biax_rig::Error> for ControlError {
    fn from(e: biax_rig::Error) -> Self {
        ControlError::Rig {
            kind: e.kind(),
            message: e.message().to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rig_error_keeps_its_kind_and_message() {
        let dead = biax_rig::Error::new(ErrorKind::Disconnected, "the link to x+ is gone");
        assert_eq!(
            ControlError::from(dead),
            ControlError::Rig {
                kind: ErrorKind::Disconnected,
                message: "the link to x+ is gone".into()
            }
        );
    }
}
