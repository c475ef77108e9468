//! `biax serve`: the daemon.

use std::net::SocketAddr;
use std::path::PathBuf;

use biax_rig::ValidRig;
use biax_rig::description::Backend;
use clap::{Args, ValueEnum};

use crate::config::DaemonConfig;

/// Options of `biax serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Daemon configuration file (TOML: listen, data_dir, rig_file, tokens, ...).
    #[arg(long, env = "BIAX_CONFIG")]
    pub config: Option<PathBuf>,
    /// Address to listen on [default: 127.0.0.1:8080]. Loopback only unless opened deliberately.
    #[arg(long, env = "BIAX_LISTEN")]
    pub listen: Option<SocketAddr>,
    /// Also serve `POST /api/v1/rig/estop` (and nothing else) on this address, from a thread of
    /// its own at real-time priority: for an e-stop panel, or scripts, that must never queue
    /// behind the API's other requests.
    #[arg(long)]
    pub estop_listen: Option<SocketAddr>,
    /// Data directory for the run store [default: ./biax-data].
    #[arg(long, env = "BIAX_DATA_DIR")]
    pub data_dir: Option<PathBuf>,
    /// Rig description file (TOML); the built-in Braunschweig description if omitted.
    #[arg(long, env = "BIAX_RIG_FILE")]
    pub rig_file: Option<PathBuf>,
    /// Backend, overriding the description's `rig.backend`.
    #[arg(long, value_enum)]
    pub rig: Option<BackendArg>,
    /// Control loop rate (Hz, 1–1000), overriding the rig description.
    #[arg(long)]
    pub rate_hz: Option<f64>,
}

/// Backend names on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// The kinematic simulator with an analytic powder.
    Kinematic,
    /// The DEM-backed digital twin.
    Twin,
    /// Real drives and load-cell amplifiers.
    Real,
}

impl From<BackendArg> for Backend {
    fn from(b: BackendArg) -> Self {
        match b {
            BackendArg::Kinematic => Backend::Kinematic,
            BackendArg::Twin => Backend::Twin,
            BackendArg::Real => Backend::Real,
        }
    }
}

impl ServeArgs {
    /// The configuration, rig and backend these options describe.
    pub fn resolve(&self) -> anyhow::Result<(DaemonConfig, ValidRig, Backend)> {
        let mut config = match &self.config {
            Some(p) => DaemonConfig::from_file(p)?,
            None => DaemonConfig::default(),
        };
        if let Some(l) = self.listen {
            config.listen = l;
        }
        if let Some(l) = self.estop_listen {
            config.estop_listen = Some(l);
        }
        if let Some(d) = &self.data_dir {
            config.data_dir.clone_from(d);
        }
        if let Some(r) = &self.rig_file {
            config.rig_file = Some(r.clone());
        }
        if let Some(r) = self.rate_hz {
            config.control_rate_hz = Some(r);
        }
        config.validate()?;
        let rig = crate::rig_file::given_or_built_in(config.rig_file.as_deref())?;
        let backend = self.rig.map_or(rig.description.rig.backend, Into::into);
        Ok((config, rig, backend))
    }
}
