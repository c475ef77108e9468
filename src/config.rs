//! The daemon's configuration (TOML): where to listen, where the data lives, which rig, who may
//! do what. Command-line flags override the file.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::role::Role;

/// The daemon configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Address to listen on (default loopback only).
    pub listen: SocketAddr,
    /// A second address serving only `POST /api/v1/rig/estop`, from its own real-time thread
    /// (none by default).
    pub estop_listen: Option<SocketAddr>,
    /// Data directory: the run store, saved protocols, generated tokens.
    pub data_dir: PathBuf,
    /// Rig description file; the built-in Braunschweig description if absent.
    pub rig_file: Option<PathBuf>,
    /// Control loop rate (Hz), overriding the rig description's (1–1000 for the daemon).
    pub control_rate_hz: Option<f64>,
    /// Largest request body (bytes).
    pub max_body_bytes: usize,
    /// How long an operator's hold on the rig lasts unless renewed (s).
    pub control_lease_s: f64,
    /// Access tokens. With none configured, the daemon generates an admin token in the data
    /// directory at start-up and prints where it is.
    pub tokens: Vec<TokenConfig>,
    /// Stop motion, close the run and flush the store within this time at shutdown (s).
    pub shutdown_deadline_s: f64,
    /// Messages the live stream buffers per client before a slow client starts missing them.
    pub stream_capacity: usize,
    /// SCHED_FIFO priority of the control thread (1–99; 0 keeps normal scheduling). Where the
    /// OS refuses it (no CAP_SYS_NICE, no `ulimit -r`), the daemon says so once and runs on.
    pub control_realtime_priority: u8,
    /// Test knob: let each run's database writes grow the file by only this many pages, to
    /// simulate a full disk. Not read from files.
    #[serde(skip)]
    pub test_store_page_limit: Option<u64>,
}

/// One access token.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TokenConfig {
    /// Who holds it (shown in the audit log and to other operators).
    pub name: String,
    /// The secret (sent as `Authorization: Bearer <token>`).
    pub token: String,
    /// What it may do.
    pub role: Role,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], 8080)),
            estop_listen: None,
            data_dir: PathBuf::from("biax-data"),
            rig_file: None,
            control_rate_hz: None,
            max_body_bytes: 1 << 20,
            control_lease_s: 600.0,
            tokens: Vec::new(),
            shutdown_deadline_s: 10.0,
            stream_capacity: crate::stream::STREAM_CAPACITY,
            test_store_page_limit: None,
            control_realtime_priority: crate::realtime::DEFAULT_PRIORITY,
        }
    }
}

impl DaemonConfig {
    /// Read a configuration file.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read daemon config {}: {e}", path.display()))?;
        let cfg: DaemonConfig = toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("daemon config {} is invalid: {e}", path.display()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check the values.
    pub fn validate(&self) -> anyhow::Result<()> {
        if let Some(r) = self.control_rate_hz {
            anyhow::ensure!(
                r.is_finite() && (1.0..=1000.0).contains(&r),
                "control_rate_hz = {r} Hz: the daemon runs its control loop at 1 to 1000 Hz"
            );
        }
        anyhow::ensure!(
            (16..=1 << 20).contains(&self.stream_capacity),
            "stream_capacity = {} must be in 16..=1048576",
            self.stream_capacity
        );
        anyhow::ensure!(
            self.max_body_bytes >= 1024,
            "max_body_bytes = {} is too small",
            self.max_body_bytes
        );
        anyhow::ensure!(
            self.control_lease_s.is_finite() && self.control_lease_s > 0.0,
            "control_lease_s = {} must be > 0",
            self.control_lease_s
        );
        anyhow::ensure!(
            self.control_realtime_priority <= 99,
            "control_realtime_priority = {}: SCHED_FIFO priorities are 1 to 99 (0: normal scheduling)",
            self.control_realtime_priority
        );
        for (i, t) in self.tokens.iter().enumerate() {
            anyhow::ensure!(!t.name.trim().is_empty(), "tokens[{i}].name is empty");
            anyhow::ensure!(
                t.token.len() >= 16,
                "tokens[{i}].token ({}) is shorter than 16 characters",
                t.name
            );
            if let Some(j) = self.tokens[..i].iter().position(|o| o.token == t.token) {
                anyhow::bail!("tokens[{i}] ({}) repeats the token of tokens[{j}]", t.name);
            }
            // The control lease and the audit log know a caller by name: two tokens with one
            // name would share a lease (one could jog while the other holds control).
            if let Some(j) = self.tokens[..i].iter().position(|o| o.name == t.name) {
                anyhow::bail!(
                    "tokens[{i}].name = \"{}\" repeats the name of tokens[{j}]: each token needs a name of its own",
                    t.name
                );
            }
        }
        if let Some(e) = self.estop_listen {
            anyhow::ensure!(
                e != self.listen || e.port() == 0,
                "estop_listen = {e} is the API's own address: give the e-stop a port of its own"
            );
        }
        if !self.listen.ip().is_loopback() && self.tokens.is_empty() {
            anyhow::bail!(
                "listen = {} is reachable from other machines, but no [[tokens]] are configured: \
                 configure a token for each user (name, token, role) in the daemon config, or \
                 listen on 127.0.0.1",
                self.listen
            );
        }
        Ok(())
    }
}
