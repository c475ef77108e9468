//! The one error type of the hardware layer, with a small kind that generic code branches on.
//!
//! Drivers keep their detail in the message and the source; generic code (the supervisor,
//! the daemon) only looks at [`Error::kind`]: "the device said no" is not "the line is dead".

use crate::types::PlateId;

/// What kind of failure happened, for code that must react to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// A device did not answer in time.
    Timeout,
    /// The link to a device is gone.
    Disconnected,
    /// The device answered, and the answer was "no" (a Modbus exception, a NAK).
    DeviceException,
    /// An answer came, damaged or malformed (a bad CRC, a frame of the wrong length).
    Garbled,
    /// The device reports a fault (drive fault, amplifier overload).
    Fault,
    /// The command would leave the rig's limits; nothing was sent.
    LimitViolated,
    /// The command is malformed (NaN, negative speed, ...); nothing was sent.
    InvalidCommand,
    /// The rig is emergency-stopped and needs an explicit reset.
    EmergencyStopped,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// The kind as a snake_case key, for JSON and metrics labels.
    pub fn key(self) -> &'static str {
        match self {
            ErrorKind::Timeout => "timeout",
            ErrorKind::Disconnected => "disconnected",
            ErrorKind::DeviceException => "device_exception",
            ErrorKind::Garbled => "garbled",
            ErrorKind::Fault => "fault",
            ErrorKind::LimitViolated => "limit_violated",
            ErrorKind::InvalidCommand => "invalid_command",
            ErrorKind::EmergencyStopped => "emergency_stopped",
            ErrorKind::Other => "other",
        }
    }
}

/// A hardware error: a kind, a message for people, optionally the plate concerned.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct Error {
    kind: ErrorKind,
    message: String,
    plate: Option<PlateId>,
    #[source]
    source: Option<Box<dyn std::error::Error + Send + Sync>>,
}

impl Error {
    /// A new error of a kind with a message that says what was wrong and where.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Error {
            kind,
            message: message.into(),
            plate: None,
            source: None,
        }
    }

    /// Attach the plate the error concerns.
    pub fn with_plate(mut self, plate: PlateId) -> Self {
        self.plate = Some(plate);
        self
    }

    /// Attach the underlying cause.
    pub fn with_source(mut self, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        self.source = Some(Box::new(source));
        self
    }

    /// What kind of failure this is.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    /// The plate concerned, if any.
    pub fn plate(&self) -> Option<PlateId> {
        self.plate
    }

    /// The message alone.
    pub fn message(&self) -> &str {
        &self.message
    }
}
