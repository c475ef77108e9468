//! Counters and latency histograms of the daemon, rendered as Prometheus text at `/metrics`.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use hdrhistogram::Histogram;

/// A latency histogram in microseconds (1 µs to 100 s, 3 significant digits).
#[derive(Debug)]
pub struct Latency {
    h: Mutex<Histogram<u64>>,
}

impl Default for Latency {
    fn default() -> Self {
        Latency {
            h: Mutex::new(
                Histogram::new_with_bounds(1, 100_000_000, 3).unwrap_or_else(|_| {
                    Histogram::new(3).unwrap_or_else(|_| unreachable_histogram())
                }),
            ),
        }
    }
}

fn unreachable_histogram() -> Histogram<u64> {
    // Both constructors above only fail for invalid bounds, which are constants here.
    Histogram::new_with_max(1_000_000, 2)
        .unwrap_or_else(|_| panic!("hdrhistogram rejected constant bounds"))
}

impl Latency {
    /// Record one latency (s).
    pub fn record_s(&self, s: f64) {
        let us = (s * 1e6).round().clamp(1.0, 1e8) as u64;
        let mut h = self.h.lock().unwrap_or_else(|e| e.into_inner());
        let _ = h.record(us);
    }

    /// Quantile (0–1) in seconds; 0 when empty.
    pub fn quantile_s(&self, q: f64) -> f64 {
        let h = self.h.lock().unwrap_or_else(|e| e.into_inner());
        if h.is_empty() {
            0.0
        } else {
            h.value_at_quantile(q) as f64 * 1e-6
        }
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.h.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Forget everything (benchmarks reset between phases).
    pub fn reset(&self) {
        self.h.lock().unwrap_or_else(|e| e.into_inner()).reset();
    }
}

/// A latency histogram over a recent window only: two histograms of [`RecentLatency::SPAN`]
/// each, the older dropped as a new one starts, so quantiles cover the last 30 to 60 s. The
/// cumulative [`Latency`] since start hides a stall of the last minute behind hours of good
/// ticks; this does not.
#[derive(Debug)]
pub struct RecentLatency {
    inner: Mutex<RecentInner>,
}

#[derive(Debug)]
struct RecentInner {
    previous: Histogram<u64>,
    current: Histogram<u64>,
    started: std::time::Instant,
}

impl Default for RecentLatency {
    fn default() -> Self {
        let new = || {
            Latency::default()
                .h
                .into_inner()
                .unwrap_or_else(|e| e.into_inner())
        };
        RecentLatency {
            inner: Mutex::new(RecentInner {
                previous: new(),
                current: new(),
                started: std::time::Instant::now(),
            }),
        }
    }
}

impl RecentLatency {
    /// How long each of the two histograms collects.
    pub const SPAN: std::time::Duration = std::time::Duration::from_secs(30);

    fn rotate(inner: &mut RecentInner) {
        let age = inner.started.elapsed();
        if age >= Self::SPAN {
            if age >= 2 * Self::SPAN {
                inner.previous.reset();
            } else {
                std::mem::swap(&mut inner.previous, &mut inner.current);
            }
            inner.current.reset();
            inner.started = std::time::Instant::now();
        }
    }

    /// Record one latency (s).
    pub fn record_s(&self, s: f64) {
        let us = (s * 1e6).round().clamp(1.0, 1e8) as u64;
        let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        Self::rotate(&mut g);
        let _ = g.current.record(us);
    }

    /// Quantiles (0–1) and the largest value (s) over the window, and the count; zeros when
    /// empty.
    pub fn snapshot(&self, quantiles: &[f64]) -> (Vec<f64>, f64, u64) {
        let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        Self::rotate(&mut g);
        let mut both = g.previous.clone();
        let _ = both.add(&g.current);
        if both.is_empty() {
            return (vec![0.0; quantiles.len()], 0.0, 0);
        }
        (
            quantiles
                .iter()
                .map(|q| both.value_at_quantile(*q) as f64 * 1e-6)
                .collect(),
            both.max() as f64 * 1e-6,
            both.len(),
        )
    }
}

/// One latency histogram as a Prometheus summary: quantiles and a count.
fn summary(name: &str, help: &str, latency: &Latency, quantiles: &[f64]) -> String {
    let mut out = format!("# HELP {name} {help}\n# TYPE {name} summary\n");
    for q in quantiles {
        out += &format!("{name}{{quantile=\"{q}\"}} {}\n", latency.quantile_s(*q));
    }
    out + &format!("{name}_count {}\n", latency.count())
}

/// What the daemon counts.
#[derive(Debug, Default)]
pub struct Metrics {
    /// Control loop ticks.
    pub ticks: AtomicU64,
    /// How late each tick started against its schedule, since start.
    pub loop_lag: Latency,
    /// The same over the last 30–60 s.
    pub loop_lag_recent: RecentLatency,
    /// Deadlines skipped because a tick was later than a whole period (a stall).
    pub ticks_skipped: AtomicU64,
    /// Ticks that started more than a tenth of a period late.
    pub ticks_late: AtomicU64,
    /// Time from an e-stop request arriving to the stop being commanded.
    pub estop_latency: Latency,
    /// Time from an e-stop request arriving to every plate reading at rest (the drives'
    /// deceleration included), as the control loop samples it.
    pub estop_rest_latency: Latency,
    /// Samples accepted for storage.
    pub samples_stored: AtomicU64,
    /// Stream clients connected now.
    pub stream_clients: AtomicU64,
    /// Stream messages dropped for lagging clients.
    pub stream_drops: AtomicU64,
    /// Control loop rate (Hz, configured).
    pub rate_hz: Mutex<f64>,
    /// Rig time per wall time over the last second or so: 1 on the wall clock; the twin's own
    /// clock runs slower where the specimen takes longer to simulate than real time.
    pub rig_time_per_wall_time: Mutex<Option<f64>>,
    /// Ticks in which sampling failed.
    pub sample_errors: AtomicU64,
    /// State-changing requests refused for want of a valid token (not audited row by row).
    pub http_unauthenticated: AtomicU64,
}

impl Metrics {
    /// Prometheus text exposition.
    pub fn render(&self) -> String {
        let rate = *self.rate_hz.lock().unwrap_or_else(|e| e.into_inner());
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed) as f64;
        let g = |n: &str, help: &str, kind: &str, v: f64| {
            format!("# HELP {n} {help}\n# TYPE {n} {kind}\n{n} {v}\n")
        };
        let mut out = g(
            "biax_loop_rate_hz",
            "Configured control loop rate.",
            "gauge",
            rate,
        );
        let pace = *self
            .rig_time_per_wall_time
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        out += &g(
            "biax_rig_time_per_wall_time",
            "Rig time per wall time over the last second (1 on the wall clock; the twin's own clock is slower where its specimen simulates slower than real time).",
            "gauge",
            pace.unwrap_or(1.0),
        );
        out += &g(
            "biax_loop_ticks_total",
            "Control loop ticks.",
            "counter",
            n(&self.ticks),
        );
        out += &summary(
            "biax_loop_lag_seconds",
            "How late control ticks start.",
            &self.loop_lag,
            &[0.5, 0.99, 0.999],
        );
        let quantiles = [0.5, 0.99, 0.999];
        let (values, max_s, count) = self.loop_lag_recent.snapshot(&quantiles);
        out += "# HELP biax_loop_lag_recent_seconds How late control ticks start, over the last 30-60 s.\n# TYPE biax_loop_lag_recent_seconds summary\n";
        for (q, v) in quantiles.iter().zip(values) {
            out += &format!("biax_loop_lag_recent_seconds{{quantile=\"{q}\"}} {v}\n");
        }
        out += &format!("biax_loop_lag_recent_seconds_count {count}\n");
        out += &summary(
            "biax_estop_latency_seconds",
            "From e-stop request to stop commanded.",
            &self.estop_latency,
            &[0.5, 0.99],
        );
        out += &summary(
            "biax_estop_rest_seconds",
            "From e-stop request to every plate read at rest (deceleration included, to the next sample).",
            &self.estop_rest_latency,
            &[0.5, 0.99],
        );
        let rows: [(&str, &str, &str, f64); 8] = [
            (
                "biax_loop_lag_recent_max_seconds",
                "The latest control tick start over the last 30-60 s.",
                "gauge",
                max_s,
            ),
            (
                "biax_loop_ticks_skipped_total",
                "Control deadlines skipped because a tick ran later than a whole period.",
                "counter",
                n(&self.ticks_skipped),
            ),
            (
                "biax_loop_ticks_late_total",
                "Control ticks that started more than a tenth of a period late.",
                "counter",
                n(&self.ticks_late),
            ),
            (
                "biax_samples_stored_total",
                "Samples accepted for storage.",
                "counter",
                n(&self.samples_stored),
            ),
            (
                "biax_stream_clients",
                "Stream clients connected.",
                "gauge",
                n(&self.stream_clients),
            ),
            (
                "biax_stream_dropped_total",
                "Stream messages dropped for lagging clients.",
                "counter",
                n(&self.stream_drops),
            ),
            (
                "biax_sample_errors_total",
                "Control ticks whose sample failed.",
                "counter",
                n(&self.sample_errors),
            ),
            (
                "biax_http_unauthenticated_total",
                "State-changing requests without a valid token (counted, not audited row by row).",
                "counter",
                n(&self.http_unauthenticated),
            ),
        ];
        for (name, help, kind, v) in rows {
            out += &g(name, help, kind, v);
        }
        out
    }

    /// The audit writer's counters, in Prometheus text.
    pub fn render_audit(stats: &crate::audit::AuditStats) -> String {
        let mut out = String::new();
        for (name, help, v) in [
            (
                "biax_audit_rows_total",
                "Audit rows committed.",
                &stats.rows_written,
            ),
            (
                "biax_audit_commits_total",
                "Audit transactions committed.",
                &stats.commits,
            ),
            (
                "biax_audit_write_errors_total",
                "Audit batches the database refused (retried).",
                &stats.write_errors,
            ),
            (
                "biax_audit_dropped_total",
                "Audit entries lost (queue full on the e-stop path, or the store unwritable for a minute).",
                &stats.dropped,
            ),
        ] {
            out += &format!(
                "# HELP {name} {help}\n# TYPE {name} counter\n{name} {}\n",
                v.load(Ordering::Relaxed)
            );
        }
        out
    }
}

/// The real backend's Modbus links in Prometheus text (nothing for the simulators): tries by
/// outcome, reconnects, flushed bytes, whether each link is up, and the sum of its round trips.
pub fn render_links(links: &biax_modbus::real::RealBuses) -> String {
    use biax_modbus::bus::LinkHealth;
    if links.0.is_empty() {
        return String::new();
    }
    let health: Vec<_> = links
        .0
        .iter()
        .map(|(name, bus)| (name, bus.stats().health(bus.link())))
        .collect();
    // Label values: link names are TOML keys, addresses are host:port or paths; escape
    // what the exposition format needs escaped anyway.
    let label = |v: &str| {
        v.replace('\\', "\\\\")
            .replace('"', "\\\"")
            .replace('\n', "\\n")
    };
    let mut out = String::new();
    let mut family = |name: &str, help: &str, kind: &str, rows: Vec<(String, f64)>| {
        out += &format!("# HELP {name} {help}\n# TYPE {name} {kind}\n");
        for (labels, v) in rows {
            out += &format!("{name}{{{labels}}} {v}\n");
        }
    };
    let l = |name: &str, h: &LinkHealth| {
        format!("link=\"{}\",address=\"{}\"", label(name), label(&h.link))
    };
    family(
        "biax_modbus_requests_total",
        "Modbus tries by outcome (answered includes exceptions; each retry counts; refused: not tried, the link was waiting to reconnect).",
        "counter",
        health
            .iter()
            .flat_map(|(name, h)| {
                [
                    ("answered", h.answered),
                    ("exception", h.exceptions),
                    ("timeout", h.timeouts),
                    ("garbled", h.garbled),
                    ("disconnected", h.disconnects),
                    ("refused", h.refused),
                ]
                .map(|(outcome, n)| (format!("{},outcome=\"{outcome}\"", l(name, h)), n as f64))
            })
            .collect(),
    );
    // One row per link of one figure.
    let per_link = |figure: fn(&LinkHealth) -> f64| -> Vec<(String, f64)> {
        health
            .iter()
            .map(|(name, h)| (l(name, h), figure(h)))
            .collect()
    };
    family(
        "biax_modbus_reconnects_total",
        "Times a Modbus line was reopened or a link reconnected.",
        "counter",
        per_link(|h| h.reconnects as f64),
    );
    family(
        "biax_modbus_flushed_bytes_total",
        "Bytes thrown away while flushing an RTU line (late or damaged replies).",
        "counter",
        per_link(|h| h.flushed_bytes as f64),
    );
    family(
        "biax_modbus_connected",
        "Whether the Modbus line is open or the link connected (1) or not (0).",
        "gauge",
        per_link(|h| if h.connected { 1.0 } else { 0.0 }),
    );
    family(
        "biax_modbus_round_trip_seconds_total",
        "Sum of the answered Modbus requests' round trips (with the answered count: the mean over any window).",
        "counter",
        per_link(|h| h.round_trip_us_total as f64 * 1e-6),
    );
    out
}
