//! The rig's monotonic clock: real time for the daemon, or a stepped clock that tests (and the
//! dry run) advance by hand, so simulated runs are deterministic and faster than real time.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// A monotonic clock in seconds since the rig started.
#[derive(Debug, Clone)]
pub enum Clock {
    /// Wall-clock time since `start`.
    Real {
        /// When the rig started.
        start: Instant,
    },
    /// Time advanced only by [`Clock::advance`], in nanoseconds (shared by all clones).
    Stepped {
        /// Nanoseconds since the start.
        nanos: Arc<AtomicU64>,
    },
}

impl Clock {
    /// A real-time clock starting now.
    pub fn real() -> Self {
        Clock::Real {
            start: Instant::now(),
        }
    }

    /// A stepped clock at time 0.
    pub fn stepped() -> Self {
        Clock::Stepped {
            nanos: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Seconds since the start.
    pub fn now_s(&self) -> f64 {
        match self {
            Clock::Real { start } => start.elapsed().as_secs_f64(),
            Clock::Stepped { nanos } => nanos.load(Ordering::Acquire) as f64 * 1e-9,
        }
    }

    /// Move a stepped clock forward (no effect on a real clock, which moves by itself).
    pub fn advance(&self, dt_s: f64) {
        if let Clock::Stepped { nanos } = self {
            let dn = (dt_s.max(0.0) * 1e9).round() as u64;
            nanos.fetch_add(dn, Ordering::AcqRel);
        }
    }

    /// True for a stepped clock.
    pub fn is_stepped(&self) -> bool {
        matches!(self, Clock::Stepped { .. })
    }
}
