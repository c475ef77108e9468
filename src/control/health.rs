//! The loop's stalls: gaps between ticks longer than the supervisor's watchdog, counted and
//! explained to operators while recent.

use std::time::{Duration, Instant};

use serde::Serialize;

/// How long the control loop went without a tick, against the supervisor's watchdog.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LoopHealth {
    /// The supervisor's largest allowed gap between samples (s).
    pub watchdog_s: f64,
    /// Gaps longer than that since the daemon started.
    pub stalls: u64,
    /// The last such gap (s).
    pub last_stall_s: Option<f64>,
    /// How long ago it was (s).
    pub last_stall_ago_s: Option<f64>,
    /// For operators, while the last stall is recent (10 min): how long, and why it matters.
    pub message: Option<String>,
    #[serde(skip)]
    last_stall_at: Option<Instant>,
}

/// A stall is shown to operators for this long after it happened.
const STALL_SHOWN_FOR: Duration = Duration::from_secs(600);

impl LoopHealth {
    /// Against the supervisor's watchdog, `watchdog_s`; no stall yet.
    pub(super) fn with_watchdog(watchdog_s: f64) -> Self {
        LoopHealth {
            watchdog_s,
            ..LoopHealth::default()
        }
    }

    pub(super) fn record_gap(&mut self, gap_s: f64, at: Instant) {
        if self.watchdog_s > 0.0 && gap_s > self.watchdog_s {
            self.stalls += 1;
            self.last_stall_s = Some(gap_s);
            self.last_stall_at = Some(at);
        }
    }

    pub(super) fn refresh(&mut self) {
        let ago = self.last_stall_at.map(|t| t.elapsed());
        self.last_stall_ago_s = ago.map(|d| d.as_secs_f64());
        self.message = match (self.last_stall_s, ago) {
            (Some(gap), Some(ago)) if ago < STALL_SHOWN_FOR => Some(format!(
                "The control loop stalled for {gap:.2} s {:.0} s ago (the watchdog allows {:.2} s; {} stall(s) since start). For that long nothing watched the loads or corrected the plates: during a run the supervisor stops the rig. The machine is too busy for the control loop: run the release build (cargo run --release), stop other heavy work, or give the daemon real-time priority (CAP_SYS_NICE).",
                ago.as_secs_f64(),
                self.watchdog_s,
                self.stalls
            )),
            _ => None,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_over_the_watchdog_is_counted_and_explained_while_recent() {
        let mut h = LoopHealth {
            watchdog_s: 0.25,
            ..LoopHealth::default()
        };
        h.record_gap(0.01, Instant::now());
        h.refresh();
        assert_eq!((h.stalls, h.message.as_deref()), (0, None));
        h.record_gap(0.517, Instant::now());
        h.refresh();
        assert_eq!(h.stalls, 1);
        assert_eq!(h.last_stall_s, Some(0.517));
        let m = h.message.clone().unwrap();
        assert!(
            m.contains("stalled for 0.52 s") && m.contains("watchdog allows 0.25 s"),
            "{m}"
        );
        assert!(m.contains("release build"), "says what to do: {m}");
        // An old stall is counted but no longer shown.
        h.last_stall_at = Instant::now().checked_sub(STALL_SHOWN_FOR + Duration::from_secs(1));
        h.refresh();
        assert_eq!((h.stalls, h.message.as_deref()), (1, None));
    }
}
