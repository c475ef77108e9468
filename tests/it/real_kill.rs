//! kill -9 of the daemon during a `move` on the real backend: the daemon is a real `biax serve`
//! process talking Modbus TCP to the simulated drives of this test. After the kill nobody
//! refreshes the drives' targets, and every plate must come to rest within the documented
//! segment bound of where it was (ARCHITECTURE.md, "Motion is sent in bounded segments").

use std::time::{Duration, Instant};

use biax_rig::{PlateId, ValidRig};

use crate::common::{self, OPERATOR, VIEWER, call, json};
use crate::crash::{Proc, spawn_daemon_with};
use crate::real_backend::{devices, post_run, serve};
use crate::rig_toml::real_rig_toml;

/// `biax serve` on the real backend described by `rig_toml`, at 50 Hz (a debug build on a
/// loaded machine keeps that rate with 14 Modbus round trips a sample). Returns the process and
/// its base URL once it listens.
fn spawn_real_daemon(dir: &std::path::Path, rig_toml: &str) -> (Proc, String) {
    let rig_file = dir.join("rig.toml");
    std::fs::write(&rig_file, rig_toml).unwrap();
    spawn_daemon_with(
        dir,
        &format!(
            "rig_file = \"{}\"\ncontrol_rate_hz = 50.0\n",
            rig_file.display()
        ),
        &["--rig", "real"],
    )
}

/// The plates' true positions once they have stopped changing (polled, not a fixed wait).
async fn positions_at_rest(devices: &biax_modbus::sim_device::SimDevices) -> [f64; 4] {
    let t0 = Instant::now();
    let mut last = devices.positions_m();
    loop {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let now = devices.positions_m();
        if now == last {
            return now;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the plates are still moving a minute after the kill: {now:?}"
        );
        last = now;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_daemon_killed_during_a_move_leaves_every_plate_stopped_within_the_segment_bound() {
    let devices = devices();
    let (addr, _) = serve(&devices).await;
    let rig_toml = real_rig_toml(
        &format!("[real.links.sim]\ntcp = \"{addr}\"\n"),
        ["sim"; 4],
        "sim",
        "generic_positioning",
        2000,
    );
    let rig = ValidRig::from_toml(&rig_toml, "test").unwrap();
    let home = rig.home_positions_m();
    // All four plates 4 mm inward at their full speed: short of the powder (contact is ~5 mm
    // in), long enough to be at cruise when the daemon dies.
    let stroke_m = 4e-3;
    let speed_m_per_s = 0.002;
    let targets: [f64; 4] =
        std::array::from_fn(|i| home[i] - PlateId::ALL[i].outward_sign() * stroke_m);
    let mut protocol: serde_json::Value =
        serde_json::from_str(&common::short_protocol(1.0)).unwrap();
    protocol["steps"] = serde_json::json!([{
        "label": "move in",
        "move": {
            "positions_m": {
                "x_minus": targets[0], "x_plus": targets[1],
                "y_minus": targets[2], "y_plus": targets[3]
            },
            "speed_m_per_s": speed_m_per_s
        }
    }]);
    let dir = common::temp_dir("real-kill");
    let (mut child, base) = {
        let dir = dir.clone();
        tokio::task::spawn_blocking(move || spawn_real_daemon(&dir, &rig_toml))
            .await
            .unwrap()
    };
    let b = base.clone();
    tokio::task::spawn_blocking(move || {
        // Ready (sampling and armed) before the run is posted.
        let t0 = Instant::now();
        loop {
            let (s, body) = call("GET", &format!("{b}/api/v1/rig"), Some(VIEWER), None);
            if s == 200 && json(&body)["supervisor"]["state"] == "armed" {
                break;
            }
            assert!(
                t0.elapsed().as_secs() < 60,
                "the rig never got ready: {body}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let (s, body) = call(
            "POST",
            &format!("{b}/api/v1/rig/control"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200, "{body}");
        post_run(&b, &protocol.to_string())
    })
    .await
    .unwrap();

    // Wait (by position, not time) until every plate is 1.5 mm in, at cruise, then kill.
    let t0 = Instant::now();
    let before = loop {
        let p = devices.positions_m();
        if (0..4).all(|i| (p[i] - home[i]).abs() >= 1.5e-3) {
            break p;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the plates never got 1.5 mm in: {p:?}"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    child.0.kill().unwrap(); // SIGKILL
    // Read once the kill is sent: every segment the daemon sent left it before this instant,
    // when its plate was no further in than here, so the run-on from here is at most the bound
    // however late this thread runs (no window of time to allow for).
    let at_kill = devices.positions_m();
    let _ = child.0.wait();
    let after = positions_at_rest(&devices).await;

    // The bound of ARCHITECTURE.md: a plate at speed v with deceleration a runs on for at most
    // v·h + v²/(2a) (h = 50 ms, the segment horizon). Tolerance: the registers' resolution.
    let lim = biax_rig::limits::Limits::from_rig(&rig);
    for p in PlateId::ALL {
        let i = p.index();
        let bound_m = biax_rig::segments::run_on_bound_m(lim.plate(p));
        let tolerance_m = 1e-6;
        let travelled_m = (after[i] - at_kill[i]).abs();
        eprintln!(
            "plate {p}: {:.4} mm after the kill ({:.4} mm after the last read before it; bound {:.4} mm), {:.4} mm short of its target",
            travelled_m * 1e3,
            (after[i] - before[i]).abs() * 1e3,
            bound_m * 1e3,
            (targets[i] - after[i]).abs() * 1e3
        );
        assert!(
            travelled_m <= bound_m + tolerance_m,
            "plate {p} ran on {:.4} mm after the daemon was killed (bound {:.4} mm + {:.3} mm): at {:.5} m, at the kill {:.5} m, target {:.5} m",
            travelled_m * 1e3,
            bound_m * 1e3,
            tolerance_m * 1e3,
            after[i],
            at_kill[i],
            targets[i]
        );
        assert!(
            (targets[i] - after[i]).abs() > 0.5e-3,
            "plate {p} reached its target: the kill came too late to test anything"
        );
    }
}
