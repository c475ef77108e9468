//! The counters of a bus, kept by its task and read by anyone (the link's health).

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use biax_rig::error::Error;

use super::Failure;

/// Counters of one bus, readable while it runs (the daemon shows them to operators as the
/// link's health: `GET /api/v1/rig` `links`, and `/metrics`).
#[derive(Debug, Default)]
pub struct BusStats {
    /// Requests answered (normally or with an exception).
    pub answered: AtomicU64,
    /// Of those, answered with a device exception.
    pub exceptions: AtomicU64,
    /// Requests that timed out (each try counts).
    pub timeouts: AtomicU64,
    /// Answers that were damaged (bad CRC, framing, wrong length; each try counts).
    pub garbled: AtomicU64,
    /// Tries that found the link down or lost it (cannot connect, cannot open, reset).
    pub disconnects: AtomicU64,
    /// Requests failed without a try because the link was down and waiting to reconnect.
    pub refused: AtomicU64,
    /// Times the line was reopened or the link reconnected.
    pub reconnects: AtomicU64,
    /// Bytes thrown away while flushing an RTU line (late or damaged replies).
    pub flushed_bytes: AtomicU64,
    /// The sum of the answered requests' round trips (µs): with `answered`, the mean over
    /// any window (`rate` of both in Prometheus).
    pub round_trip_us_total: AtomicU64,
    /// A running mean of recent round trips (µs, exponentially weighted over about the last
    /// 32 answers), as `f64` bits; only the bus task writes it.
    recent_round_trip_us: AtomicU64,
    /// The last answered request's round trip (µs).
    pub last_round_trip_us: AtomicU64,
    /// Whether the line is open or the link connected now.
    pub connected: AtomicBool,
    /// The last failed request that was tried (refusals while the link waits to reconnect
    /// would hide the cause): what, and when.
    last_failure: Mutex<Option<LinkFailure>>,
}

/// A failed try on a link, for operators.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LinkFailure {
    /// The error kind ([`biax_rig::ErrorKind::key`]): `timeout`, `garbled`, `disconnected`,
    /// `device_exception`.
    pub kind: &'static str,
    /// The unit asked.
    pub unit: u8,
    /// What happened.
    pub message: String,
    /// When (RFC 3339, UTC).
    pub at: String,
}

/// One link's health at one moment: [`BusStats`] read out, with the link's address.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LinkHealth {
    /// The link, as `modbus tcp://host:port` or `modbus rtu://path@baud`.
    pub link: String,
    pub connected: bool,
    pub answered: u64,
    pub exceptions: u64,
    pub timeouts: u64,
    pub garbled: u64,
    pub disconnects: u64,
    pub refused: u64,
    pub reconnects: u64,
    pub flushed_bytes: u64,
    /// Sum of the answered requests' round trips (µs).
    pub round_trip_us_total: u64,
    /// Mean of the recent round trips (µs, about the last 32 answers); `None` before the
    /// first answer.
    pub recent_round_trip_us: Option<f64>,
    pub last_round_trip_us: Option<u64>,
    pub last_failure: Option<LinkFailure>,
}

impl BusStats {
    pub(super) fn record_answer(&self, round_trip: Duration, exception: bool) {
        let us = u64::try_from(round_trip.as_micros()).unwrap_or(u64::MAX);
        let answered_before = self.answered.fetch_add(1, Ordering::Relaxed);
        if exception {
            self.exceptions.fetch_add(1, Ordering::Relaxed);
        }
        self.round_trip_us_total.fetch_add(us, Ordering::Relaxed);
        self.last_round_trip_us.store(us, Ordering::Relaxed);
        let before = f64::from_bits(self.recent_round_trip_us.load(Ordering::Relaxed));
        let recent = if answered_before == 0 {
            us as f64
        } else {
            before + (us as f64 - before) / 32.0
        };
        self.recent_round_trip_us
            .store(recent.to_bits(), Ordering::Relaxed);
    }

    /// Count a failed try by its kind (an exception is counted with the answers).
    pub(super) fn count_failure(&self, failure: &Failure) {
        let counter = match failure {
            Failure::Exception(_) => return,
            Failure::Timeout => &self.timeouts,
            Failure::Garbled(_) => &self.garbled,
            Failure::Disconnected(_) => &self.disconnects,
            Failure::NotConnected(_) => &self.refused,
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// Keep a failed request's error (after its retries), as its caller got it.
    pub(super) fn record_failure(&self, unit: u8, error: &Error) {
        let at = chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true);
        *self.last_failure.lock().unwrap_or_else(|p| p.into_inner()) = Some(LinkFailure {
            kind: error.kind().key(),
            unit,
            message: error.to_string(),
            at,
        });
    }

    /// The counters now, with the link's address.
    pub fn health(&self, link: &str) -> LinkHealth {
        let answered = self.answered.load(Ordering::Relaxed);
        LinkHealth {
            link: link.to_string(),
            connected: self.connected.load(Ordering::Relaxed),
            answered,
            exceptions: self.exceptions.load(Ordering::Relaxed),
            timeouts: self.timeouts.load(Ordering::Relaxed),
            garbled: self.garbled.load(Ordering::Relaxed),
            disconnects: self.disconnects.load(Ordering::Relaxed),
            refused: self.refused.load(Ordering::Relaxed),
            reconnects: self.reconnects.load(Ordering::Relaxed),
            flushed_bytes: self.flushed_bytes.load(Ordering::Relaxed),
            round_trip_us_total: self.round_trip_us_total.load(Ordering::Relaxed),
            recent_round_trip_us: (answered > 0)
                .then(|| f64::from_bits(self.recent_round_trip_us.load(Ordering::Relaxed))),
            last_round_trip_us: (answered > 0)
                .then(|| self.last_round_trip_us.load(Ordering::Relaxed)),
            last_failure: self
                .last_failure
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .clone(),
        }
    }
}
