//! Helpers of the Modbus tests: simulated devices on 127.0.0.1, socat pty pairs, and rig
//! descriptions with a `[real]` section pointing at them.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use biax_modbus::amplifier::AmplifierMap;
use biax_modbus::map::{DriveMap, Table, encode};
use biax_modbus::sim_device::SimDevices;
use biax_modbus::sim_server::{
    FaultHandle, TcpServerOptions, serve_tcp_with_faults, serve_tcp_with_options,
};
use biax_rig::{Clock, ValidRig};

#[path = "pty.rs"]
mod pty;
#[path = "rig_toml.rs"]
mod rig_toml;
#[allow(unused_imports)]
pub use pty::PtyPair;
#[allow(unused_imports)]
pub use rig_toml::real_rig_toml;

pub fn drive_map(name: &str) -> DriveMap {
    DriveMap::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../hardware/drives")
            .join(name),
    )
    .unwrap()
}

pub fn amplifier_map() -> AmplifierMap {
    AmplifierMap::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../hardware/amplifiers/generic_5ch.toml"),
    )
    .unwrap()
}

/// The whole simulated rig's devices with one drive map.
pub fn devices(map_file: &str) -> SimDevices {
    SimDevices::for_rig(
        &ValidRig::braunschweig(),
        &drive_map(map_file),
        &amplifier_map(),
        &Clock::real(),
    )
}

/// Serve devices on a fresh TCP port; the faults are this server's own.
pub async fn serve(devices: &SimDevices) -> (std::net::SocketAddr, FaultHandle) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let faults = FaultHandle::default();
    tokio::spawn(serve_tcp_with_faults(
        listener,
        devices.clone(),
        faults.clone(),
    ));
    (addr, faults)
}

/// Serve devices on a fresh TCP port with server options; the faults are this server's own.
pub async fn serve_with(
    devices: &SimDevices,
    options: TcpServerOptions,
) -> (std::net::SocketAddr, FaultHandle) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let faults = FaultHandle::default();
    tokio::spawn(serve_tcp_with_options(
        listener,
        devices.clone(),
        faults.clone(),
        options,
    ));
    (addr, faults)
}

/// The `[real.links.NAME]` table of a link.
pub fn tcp_link(name: &str, addr: std::net::SocketAddr) -> String {
    format!("[real.links.{name}]\ntcp = \"{addr}\"\n")
}

pub fn serial_link(name: &str, path: &Path) -> String {
    format!(
        "[real.links.{name}]\nserial = \"{}\"\nbaud = 115200\nparity = \"even\"\nstop_bits = 1\n",
        path.display()
    )
}

pub fn valid_rig(toml: &str) -> ValidRig {
    ValidRig::from_toml(toml, "test").unwrap_or_else(|e| panic!("{e}"))
}

pub const POSITION_M: f64 = 0.0123;
pub const VELOCITY_M_PER_S: f64 = -0.0005;

/// The map's registers as two tables, with a drive at rest at POSITION_M, ready and on
/// target, moving at VELOCITY_M_PER_S (a readback only).
pub fn layout(map: &DriveMap) -> serde_json::Value {
    let mut tables = [Vec::<u16>::new(), Vec::<u16>::new()];
    let status = (1u16 << map.status_bits["ready"]) | (1 << map.status_bits["target_reached"]);
    for (role, reg) in &map.registers {
        let t = &mut tables[(reg.table == Table::Input) as usize];
        let end = usize::from(reg.address + reg.value_type.width());
        if t.len() < end {
            t.resize(end, 0);
        }
        let value = match role.as_str() {
            "actual_position" | "target_position" => POSITION_M,
            "actual_velocity" => VELOCITY_M_PER_S,
            "status_word" => f64::from(status),
            _ => 0.0,
        };
        let words = encode(reg, map.drive.word_order, value).unwrap();
        t[usize::from(reg.address)..end].copy_from_slice(&words);
    }
    serde_json::json!({ "units": { "2": { "holding": tables[0], "input": tables[1] } } })
}

/// A pymodbus server; killed and reaped on drop.
pub struct Pymodbus(pub Child);

impl Drop for Pymodbus {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-CONT", &self.0.id().to_string()])
            .status();
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Pymodbus {
    pub fn start(map: &DriveMap, args: &[String]) -> Pymodbus {
        let dir = std::env::temp_dir().join(format!(
            "biax-pymodbus-{}-{}",
            std::process::id(),
            map.drive.name.replace(' ', "_")
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let layout_file = dir.join(format!("layout-{}.json", args.join("_").replace('/', "_")));
        std::fs::write(&layout_file, layout(map).to_string()).unwrap();
        let script: PathBuf =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/pymodbus/server.py");
        let mut child = Pymodbus(
            Command::new("python3")
                .arg(script)
                .arg("--layout")
                .arg(&layout_file)
                .args(args)
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                .spawn()
                .expect("python3 with pymodbus 3.16.1 (scripts/test-all installs it)"),
        );
        let mut line = String::new();
        use std::io::BufRead;
        std::io::BufReader::new(child.0.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(
            line.trim(),
            "ready",
            "pymodbus did not start (is pymodbus 3.16.1 installed?)"
        );
        child
    }

    pub fn pause(&self, paused: bool) {
        let sig = if paused { "-STOP" } else { "-CONT" };
        assert!(
            Command::new("kill")
                .args([sig, &self.0.id().to_string()])
                .status()
                .unwrap()
                .success()
        );
    }
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
