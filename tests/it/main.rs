//! Integration tests of the whole daemon and CLI: one test binary, one module per area.

mod common;
/// The socat pty pair of the hardware crate's Modbus tests.
#[path = "../../modbus/tests/modbus_common/pty.rs"]
mod pty;
/// Their rig descriptions with a `[real]` section.
#[path = "../../modbus/tests/modbus_common/rig_toml.rs"]
mod rig_toml;

mod analysis;
mod api;
mod auth;
mod cli;
mod cli_dem3;
mod control_errors;
mod crash;
mod drive_faults;
mod hostile;
mod modbus;
mod protocol_limits;
mod real;
mod real_backend;
mod real_kill;
mod real_specimen;
mod runs;
mod specimen;
mod stream;
mod twin;
