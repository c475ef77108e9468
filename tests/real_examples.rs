//! Every shipped protocol (protocols/examples/*.json) runs to done on the real backend with the
//! shipped rig file (hardware/examples/real-sim-devices.toml) against the devices that
//! `biax sim-devices` serves, over Modbus TCP. The runs take real time (2 to 5 minutes each),
//! so they run side by side, each with its own devices and daemon; and in a test binary of
//! their own, so that their load does not make the other integration tests' control loops late
//! (cargo runs test binaries one after another).

use std::path::{Path, PathBuf};

use biax_modbus::amplifier::AmplifierMap;
use biax_modbus::map::DriveMap;
use biax_modbus::sim_device::SimDevices;
use biax_modbus::sim_server::{FaultHandle, serve_tcp_with_faults};
use biax_rig::Clock;
use biax_rig::ValidRig;
use biax_rig::description::Backend;

#[path = "it/common.rs"]
mod common;

use common::{OPERATOR, call, json, take_control, wait_for_run};

/// The devices `biax sim-devices` serves by default, on a free loopback port.
async fn sim_devices() -> std::net::SocketAddr {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("hardware");
    let devices = SimDevices::for_rig(
        &ValidRig::braunschweig(),
        &DriveMap::from_file(&root.join("drives/generic_positioning.toml")).unwrap(),
        &AmplifierMap::from_file(&root.join("amplifiers/generic_5ch.toml")).unwrap(),
        &Clock::real(),
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(serve_tcp_with_faults(
        listener,
        devices,
        FaultHandle::default(),
    ));
    addr
}

fn post_run(base: &str, protocol: &str) -> i64 {
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/runs"),
        Some(OPERATOR),
        Some(protocol),
    );
    assert_eq!(s, 201, "{b}");
    json(&b)["id"].as_i64().unwrap()
}

fn examples() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("protocols/examples");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no examples in {}", dir.display());
    files
}

/// The shipped rig file, pointed at `addr` instead of 127.0.0.1:5020, with a generous Modbus
/// timeout and sample gap: the test machines are loaded (four daemons side by side, and other
/// tests), and a timeout or a late tick would fault a run for a reason this test is not about.
fn shipped_rig(addr: std::net::SocketAddr) -> ValidRig {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("hardware/examples/real-sim-devices.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    for shipped in [
        "tcp = \"127.0.0.1:5020\"",
        "[real]\n",
        "max_sample_gap_s = 0.25",
    ] {
        assert!(
            text.contains(shipped),
            "{} has no {shipped}",
            path.display()
        );
    }
    let text = text
        .replace("tcp = \"127.0.0.1:5020\"", &format!("tcp = \"{addr}\""))
        .replace("[real]\n", "[real]\ntimeout_ms = 2000\n")
        .replace("max_sample_gap_s = 0.25", "max_sample_gap_s = 2.0");
    ValidRig::from_toml(&text, &path.display().to_string()).unwrap_or_else(|e| panic!("{e}"))
}

/// Run one example to its end; its final state and, unless done, why.
async fn run_example(path: PathBuf) -> (String, String) {
    let name = path.file_stem().unwrap().to_string_lossy().to_string();
    let addr = sim_devices().await;
    let mut config = common::config(&format!("real-example-{name}"));
    // As in real.rs: 14 Modbus round trips a sample; 50 Hz keeps a debug build on time.
    config.control_rate_hz = Some(50.0);
    let d = biax::daemon::start(config, shipped_rig(addr), Backend::Real)
        .await
        .unwrap_or_else(|e| panic!("{name}: {e:#}"));
    let mut snap = d.control.snapshot.clone();
    snap.wait_for(|s| s.sample.is_some()).await.unwrap();
    let base = format!("http://{}", d.local_addr);
    let protocol = std::fs::read_to_string(&path).unwrap();
    let run = tokio::task::spawn_blocking(move || {
        take_control(&base);
        let id = post_run(&base, &protocol);
        wait_for_run(&base, id, 900.0)
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
    let state = run["state"].as_str().unwrap_or("").to_string();
    (state, run.to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn every_shipped_example_runs_to_done_on_the_real_backend_against_the_sim_devices() {
    let mut runs = tokio::task::JoinSet::new();
    for path in examples() {
        runs.spawn(async move {
            let name = path.display().to_string();
            (name, run_example(path).await)
        });
    }
    let mut failed = Vec::new();
    while let Some(r) = runs.join_next().await {
        let (name, (state, run)) = r.unwrap();
        eprintln!("{name}: {state}");
        if state != "done" {
            failed.push(format!("{name} ended {state}: {run}"));
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n\n"));
}
