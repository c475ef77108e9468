//! `biax serve`: the daemon.

use std::net::SocketAddr;
use std::path::PathBuf;

use biax_hardware::description::Backend;
use clap::{Args, ValueEnum};

/// Options of `biax serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on. The default binds loopback only; open it deliberately.
    #[arg(long, default_value = "127.0.0.1:8080", env = "BIAX_LISTEN")]
    pub listen: SocketAddr,
    /// Rig description file (TOML); the built-in Braunschweig description if omitted.
    #[arg(long, env = "BIAX_RIG_FILE")]
    pub rig_file: Option<PathBuf>,
    /// Backend, overriding the description's `rig.backend`.
    #[arg(long, value_enum)]
    pub rig: Option<BackendArg>,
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
