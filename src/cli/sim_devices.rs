//! `biax sim-devices`: the four plate drives of the simulated rig behind a real Modbus TCP
//! server, so drivers and tools (mbpoll, pymodbus) can be tried without the rig.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use biax_hardware::limits::Limits;
use biax_hardware::modbus::map::DriveMap;
use biax_hardware::modbus::sim_device::{SimDevices, serve_tcp};
use biax_hardware::{Clock, ValidRig};
use clap::Args;

/// The generic positioning drive's map, built in.
const GENERIC_MAP: &str = include_str!("../../hardware/drives/generic_positioning.toml");

/// Options of `biax sim-devices`.
#[derive(Debug, Args)]
pub struct SimDevicesArgs {
    /// Serve Modbus TCP here (unit ids 1–4: x_minus, x_plus, y_minus, y_plus).
    #[arg(long, default_value = "127.0.0.1:5020")]
    pub tcp: SocketAddr,
    /// Drive register map (TOML); the generic positioning drive if omitted.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Rig description for travel and motion limits and home positions; the built-in one if omitted.
    #[arg(long)]
    pub rig_file: Option<PathBuf>,
}

/// Run `biax sim-devices` until interrupted.
pub fn run(args: SimDevicesArgs) -> anyhow::Result<()> {
    let map = match &args.map {
        Some(p) => DriveMap::from_file(p)?,
        None => DriveMap::from_toml(GENERIC_MAP, "generic_positioning.toml (built in)")?,
    };
    let rig = match &args.rig_file {
        Some(p) => ValidRig::from_file(p)?,
        None => ValidRig::braunschweig(),
    };
    let limits = Limits::from_rig(&rig);
    let devices = SimDevices::new(&map, limits.plates, &Clock::real(), rig.home_positions_m());
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(args.tcp)
            .await
            .with_context(|| format!("cannot listen on {}", args.tcp))?;
        eprintln!(
            "biax sim-devices: {} drives ({}) on modbus tcp://{} (unit ids 1-4: x_minus, x_plus, y_minus, y_plus)",
            4,
            map.drive.name,
            listener.local_addr()?
        );
        tokio::select! {
            r = serve_tcp(listener, devices) => r.context("the Modbus server failed"),
            _ = tokio::signal::ctrl_c() => Ok(()),
        }
    })
}
