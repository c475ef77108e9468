//! The daemon on the real backend against the simulated devices (drives and amplifiers behind
//! our Modbus servers, as `biax sim-devices` serves them): the set-up shared by the tests of
//! that backend.

use std::path::Path;

use biax_modbus::amplifier::AmplifierMap;
use biax_modbus::map::DriveMap;
use biax_modbus::sim_device::SimDevices;
use biax_modbus::sim_server::{FaultHandle, serve_tcp_with_faults};
use biax_rig::description::Backend;
use biax_rig::{Clock, ValidRig};

use crate::common::{self, OPERATOR, VIEWER, call, json};
use crate::rig_toml::real_rig_toml;

/// The built-in rig's simulated devices: four drives (generic positioning map) at home and
/// three amplifiers.
pub fn devices() -> SimDevices {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("hardware");
    SimDevices::for_rig(
        &ValidRig::braunschweig(),
        &DriveMap::from_file(&root.join("drives/generic_positioning.toml")).unwrap(),
        &AmplifierMap::from_file(&root.join("amplifiers/generic_5ch.toml")).unwrap(),
        &Clock::real(),
    )
}

/// Serve `devices` over Modbus TCP on a free port; the handle injects wire faults.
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

/// The built-in description with a `[real]` section: `links` are `[real.links.*]` tables,
/// plates on `plate_links` (PlateId::ALL order), the amplifiers on `cell_link`.
pub fn real_rig(links: &str, plate_links: [&str; 4], cell_link: &str) -> ValidRig {
    // Generous timeouts: the test machines are loaded, and a timeout here would fault a run.
    let s = real_rig_toml(links, plate_links, cell_link, "generic_positioning", 2000);
    ValidRig::from_toml(&s, "test").unwrap_or_else(|e| panic!("{e}"))
}

/// The daemon on the real backend, once it has its first sample.
pub async fn start_daemon(tag: &str, rig: ValidRig) -> biax::daemon::Daemon {
    let mut config = common::config(tag);
    // Each sample is 14 Modbus round trips here; 50 Hz keeps a debug build on a loaded
    // machine on time.
    config.control_rate_hz = Some(50.0);
    let d = biax::daemon::start(config, rig, Backend::Real)
        .await
        .unwrap_or_else(|e| panic!("{e:#}"));
    let mut snap = d.control.snapshot.clone();
    snap.wait_for(|s| s.sample.is_some()).await.unwrap();
    d
}

/// `POST /runs` as the operator, which must succeed: the run's id.
pub fn post_run(base: &str, protocol: &str) -> i64 {
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/runs"),
        Some(OPERATOR),
        Some(protocol),
    );
    assert_eq!(s, 201, "{b}");
    json(&b)["id"].as_i64().unwrap()
}

/// `GET /rig`, which must succeed.
pub fn rig_json(base: &str) -> serde_json::Value {
    let (s, b) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
    assert_eq!(s, 200, "{b}");
    json(&b)
}

/// Takes control, starts a 30 s compaction and waits (by position, not time) until x_plus is
/// compacting, i.e. its command was accepted. Returns the run's id.
pub async fn start_compaction(base: &str, devices: &SimDevices, home: [f64; 4]) -> i64 {
    let b = base.to_string();
    let id = tokio::task::spawn_blocking(move || {
        common::take_control(&b);
        post_run(&b, &common::short_protocol(30.0))
    })
    .await
    .unwrap();
    let x_plus = biax_rig::PlateId::XPlus.index();
    let mut moving = false;
    for _ in 0..6000 {
        if devices.positions_m()[x_plus] < home[x_plus] - 2e-4 {
            moving = true;
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    assert!(moving, "x_plus never started compacting");
    id
}
