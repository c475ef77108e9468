//! Command-line front end: one module per subcommand group.

pub mod analyze;
pub mod dem;
pub mod export;
pub mod protocol;
pub mod rig;
pub mod serve;
pub mod sim_devices;
