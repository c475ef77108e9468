//! `biax sim-devices`: the simulated rig's four plate drives (unit ids 1–4) and three load-cell
//! amplifiers (unit ids 11–13) behind real Modbus servers, TCP and/or RTU on a serial port (a
//! pty), so drivers and tools (mbpoll, pymodbus) can be tried without the rig. Fault flags make
//! the servers misbehave on purpose.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use biax_modbus::amplifier::AmplifierMap;
use biax_modbus::amplifier_stream::{StreamFormat, stream_lines};
use biax_modbus::bus::{Parity, SerialSettings, open_serial};
use biax_modbus::map::DriveMap;
use biax_modbus::sim_device::SimDevices;
use biax_modbus::sim_server::{
    FaultHandle, TcpServerOptions, WireFaults, serve_rtu, serve_tcp_with_options,
};
use biax_rig::{Clock, LoadCellId, PlateId, ValidRig};
use clap::{Args, ValueEnum};

/// The generic positioning drive's map, built in.
const GENERIC_MAP: &str = include_str!("../../hardware/drives/generic_positioning.toml");
/// The generic amplifier's map, built in.
const GENERIC_AMPLIFIER: &str = include_str!("../../hardware/amplifiers/generic_5ch.toml");
/// The generic ASCII stream format, built in.
const GENERIC_STREAM: &str = include_str!("../../hardware/amplifiers/ascii_stream.toml");

/// Parity on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ParityArg {
    /// No parity bit.
    None,
    /// Even parity.
    Even,
    /// Odd parity.
    Odd,
}

/// Options of `biax sim-devices`.
#[derive(Debug, Args)]
pub struct SimDevicesArgs {
    /// Serve Modbus TCP here (repeatable) [default: 127.0.0.1:5020 unless --rtu is given].
    #[arg(long)]
    pub tcp: Vec<SocketAddr>,
    /// Serve Modbus RTU on this serial port (e.g. one end of a socat pty pair).
    #[arg(long)]
    pub rtu: Option<PathBuf>,
    /// RTU baud rate (bit/s).
    #[arg(long, default_value_t = 115_200)]
    pub baud: u32,
    /// RTU parity.
    #[arg(long, value_enum, default_value_t = ParityArg::Even)]
    pub parity: ParityArg,
    /// RTU stop bits (1 or 2).
    #[arg(long, default_value_t = 1)]
    pub stop_bits: u8,
    /// Drive register map (TOML); the generic positioning drive if omitted.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Amplifier register map (TOML); the generic 5-channel amplifier if omitted.
    #[arg(long)]
    pub amplifier_map: Option<PathBuf>,
    /// Rig description for limits, home positions, calibrations and the simulated powder; the
    /// built-in one if omitted.
    #[arg(long)]
    pub rig_file: Option<PathBuf>,
    /// TCP: keep each connection "always awake", as a device's firmware loop is: between
    /// requests, spin on the socket for up to this long (µs) before parking, so a request that
    /// comes within it costs no thread wake-up. Burns a CPU core for up to this long after every
    /// answer. 0: off.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    pub busy_poll_us: u64,
    /// Fault: answer every request this much later (ms).
    #[arg(long, default_value_t = 0)]
    pub delay_ms: u64,
    /// Fault: never answer.
    #[arg(long)]
    pub drop_replies: bool,
    /// Fault: answer every request with this Modbus exception code (1–11).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=11))]
    pub exception: Option<u8>,
    /// Fault (RTU): send every answer with a damaged CRC.
    #[arg(long)]
    pub corrupt_crc: bool,
    /// Fault: the link is down (TCP connections closed at once, RTU requests ignored).
    #[arg(long)]
    pub link_down: bool,
    /// Faults apply to this unit only [default: every unit].
    #[arg(long)]
    pub fault_unit: Option<u8>,
    /// Fault: this plate's position readback is frozen (repeatable).
    #[arg(long)]
    pub freeze_position: Vec<PlateId>,
    /// Also stream a load cell's channels as ASCII lines on a serial port: `lc2=/tmp/pty`
    /// (repeatable; the format of `--stream-format`).
    #[arg(long, value_parser = parse_stream)]
    pub stream: Vec<(LoadCellId, PathBuf)>,
    /// Line format of the streams (TOML); the generic ASCII stream if omitted.
    #[arg(long)]
    pub stream_format: Option<PathBuf>,
    /// Lines per second on each stream.
    #[arg(long, default_value_t = 200.0)]
    pub stream_rate_hz: f64,
    /// Front the DEM twin: the amplifiers read a twin slice built from this protocol's
    /// specimen (its preparation history) with the rig description's `[twin]` settings,
    /// instead of the analytic powder.
    #[arg(long)]
    pub twin: Option<PathBuf>,
}

/// The twin slice for the specimen of the protocol in `path`, on its own thread.
fn twin_specimen(
    rig: &ValidRig,
    path: &std::path::Path,
    positions_m: [f64; 4],
) -> anyhow::Result<biax_twin::ThreadedTwin> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the protocol {}", path.display()))?;
    let plan = biax_protocols::plan::parse_and_validate(
        &text,
        &biax_protocols::plan::RigContext::from_rig(rig),
    )
    .map_err(|e| anyhow::anyhow!("{} is not a valid protocol: {e}", path.display()))?;
    let recipe = biax_dry_run::twin_recipe_for(rig, &plan, positions_m);
    let prepared = biax_twin::prepare_specimen(&biax_twin::TwinConfig::of(rig)?, &recipe)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let r = prepared.specimen.report();
    eprintln!(
        "biax sim-devices: the amplifiers read the twin: {}, {}; solid fraction {:.3}, {:.4} kg in the box, σ0 = {:.4e} Pa",
        r.specimen_text(),
        r.configuration,
        r.solid_fraction,
        r.mass_kg,
        r.units.sigma0_pa
    );
    for w in &r.warnings {
        eprintln!("biax sim-devices: twin: {w}");
    }
    biax_twin::ThreadedTwin::spawn(prepared.specimen).map_err(|e| anyhow::anyhow!("{e}"))
}

fn parse_stream(s: &str) -> Result<(LoadCellId, PathBuf), String> {
    let (cell, path) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected CELL=PATH, e.g. lc2=/tmp/pty"))?;
    let cell = LoadCellId::ALL
        .into_iter()
        .find(|c| c.key() == cell)
        .ok_or_else(|| format!("`{cell}` is not a load cell (lc1, lc2, lc3)"))?;
    Ok((cell, PathBuf::from(path)))
}

/// Run `biax sim-devices` until interrupted.
pub fn run(args: SimDevicesArgs) -> anyhow::Result<()> {
    let map = match &args.map {
        Some(p) => DriveMap::from_file(p)?,
        None => DriveMap::from_toml(GENERIC_MAP, "generic_positioning.toml (built in)")?,
    };
    let amplifier = match &args.amplifier_map {
        Some(p) => AmplifierMap::from_file(p)?,
        None => AmplifierMap::from_toml(GENERIC_AMPLIFIER, "generic_5ch.toml (built in)")?,
    };
    let rig = crate::rig_file::given_or_built_in(args.rig_file.as_deref())?;
    let stream_format = match &args.stream_format {
        Some(p) => StreamFormat::from_file(p)?,
        None => StreamFormat::from_toml(GENERIC_STREAM, "ascii_stream.toml (built in)")?,
    };
    if !(args.stream_rate_hz.is_finite()
        && args.stream_rate_hz > 0.0
        && args.stream_rate_hz <= 10_000.0)
    {
        anyhow::bail!(
            "--stream-rate-hz {} must be in (0, 10000]",
            args.stream_rate_hz
        );
    }
    if !(1..=2).contains(&args.stop_bits) {
        anyhow::bail!("--stop-bits {} must be 1 or 2", args.stop_bits);
    }
    let devices = SimDevices::for_rig(&rig, &map, &amplifier, &Clock::real());
    if let Some(path) = &args.twin {
        devices.install_specimen(Box::new(twin_specimen(&rig, path, devices.positions_m())?));
    }
    for plate in &args.freeze_position {
        devices.drive(*plate).freeze_position(true);
    }
    let faults = FaultHandle::default();
    faults.set(WireFaults {
        unit: args.fault_unit,
        remaining: None,
        delay_ms: args.delay_ms,
        drop_replies: args.drop_replies,
        exception: args.exception,
        corrupt_crc: args.corrupt_crc,
        link_down: args.link_down,
    });
    let mut tcp = args.tcp.clone();
    if tcp.is_empty() && args.rtu.is_none() {
        tcp.push("127.0.0.1:5020".parse()?);
    }
    if tcp.is_empty() && args.busy_poll_us > 0 {
        anyhow::bail!("--busy-poll-us is for the TCP servers, and there are none (add --tcp)");
    }
    let options = TcpServerOptions {
        busy_poll_us: args.busy_poll_us,
    };
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async move {
        let mut servers = tokio::task::JoinSet::new();
        let what = format!(
            "4 drives ({}, unit ids 1-4: x_minus, x_plus, y_minus, y_plus) and 3 amplifiers ({}, unit ids 11-13: lc1, lc2, lc3)",
            map.drive.name, amplifier.amplifier.name
        );
        for addr in tcp {
            let listener = tokio::net::TcpListener::bind(addr)
                .await
                .with_context(|| format!("cannot listen on {addr}"))?;
            eprintln!(
                "biax sim-devices: {what} on modbus tcp://{}{}",
                listener.local_addr()?,
                if options.busy_poll_us > 0 {
                    format!(" (busy-polling up to {} µs)", options.busy_poll_us)
                } else {
                    String::new()
                }
            );
            servers.spawn(serve_tcp_with_options(
                listener,
                devices.clone(),
                faults.clone(),
                options,
            ));
        }
        if let Some(path) = &args.rtu {
            let serial = SerialSettings {
                path: path.clone(),
                baud: args.baud,
                parity: match args.parity {
                    ParityArg::None => Parity::None,
                    ParityArg::Even => Parity::Even,
                    ParityArg::Odd => Parity::Odd,
                },
                stop_bits: args.stop_bits,
            };
            let port = open_serial(&serial)
                .with_context(|| format!("cannot open the serial port {}", path.display()))?;
            eprintln!(
                "biax sim-devices: {what} on modbus rtu {} at {} baud",
                path.display(),
                args.baud
            );
            servers.spawn(serve_rtu(port, devices.clone(), faults.clone()));
        }
        for (cell, path) in &args.stream {
            let port = open_serial(&SerialSettings {
                path: path.clone(),
                baud: args.baud,
                parity: Parity::None,
                stop_bits: 1,
            })
            .with_context(|| format!("cannot open the stream port {}", path.display()))?;
            eprintln!(
                "biax sim-devices: load cell {cell} streaming {} lines/s ({}) on {}",
                args.stream_rate_hz,
                stream_format.amplifier.name,
                path.display()
            );
            let (devices, cell) = (devices.clone(), *cell);
            servers.spawn(stream_lines(
                port,
                stream_format.clone(),
                args.stream_rate_hz,
                move || devices.amplifier_raw(cell),
            ));
        }
        tokio::select! {
            r = servers.join_next() => match r {
                Some(Ok(r)) => r.context("a Modbus server failed"),
                Some(Err(e)) => Err(anyhow::anyhow!("a Modbus server stopped: {e}")),
                None => Ok(()),
            },
            _ = tokio::signal::ctrl_c() => Ok(()),
        }
    })
}
