//! The daemon on the real backend, against the simulated devices (drives and amplifiers behind
//! our Modbus servers): a compaction protocol runs to done through the API over TCP and over
//! RTU on a socat pty pair; a link lost mid-run stops the other plates, faults the run with the
//! reason and keeps every stored sample.

use biax_modbus::bus::{Parity, SerialSettings, open_serial};
use biax_modbus::sim_device::SimDevices;
use biax_modbus::sim_server::{FaultHandle, WireFaults, serve_rtu, serve_tcp_with_faults};
use biax_rig::description::Backend;
use biax_rig::{PlateId, ValidRig};

use crate::common::{self, ADMIN, OPERATOR, VIEWER, call, json, take_control, wait_for_run};
use crate::pty::PtyPair;
use crate::real_backend::{
    devices, post_run, real_rig, rig_json, serve, start_compaction, start_daemon,
};

fn csv_rows(base: &str, id: i64) -> usize {
    let (s, text) = call(
        "GET",
        &format!("{base}/api/v1/runs/{id}/samples?format=csv"),
        Some(VIEWER),
        None,
    );
    assert_eq!(s, 200, "{text}");
    csv::Reader::from_reader(text.as_bytes()).records().count()
}

/// Run the short compaction protocol to done and check what was stored.
async fn compaction_runs_to_done(tag: &str, rig: ValidRig, devices: &SimDevices) {
    let home = rig.home_positions_m();
    let d = start_daemon(tag, rig).await;
    let base = format!("http://{}", d.local_addr);
    let b = base.clone();
    let run = tokio::task::spawn_blocking(move || {
        take_control(&b);
        let id = post_run(&b, &common::short_protocol(1.0));
        let run = wait_for_run(&b, id, 120.0);
        (run.clone(), csv_rows(&b, id))
    })
    .await
    .unwrap();
    let (run, rows) = run;
    assert_eq!(run["state"], "done", "{run}");
    assert_eq!(run["start"]["backend"], "real", "{run}");
    // The link's health, for operators: up, answering, every device listed, nothing failed.
    let b = base.clone();
    let (rig, metrics) = tokio::task::spawn_blocking(move || (rig_json(&b), metrics_text(&b)))
        .await
        .unwrap();
    let links = rig["links"].as_array().expect("links");
    assert_eq!(links.len(), 1, "{rig}");
    let l = &links[0];
    assert_eq!(l["connected"], true, "{l}");
    assert!(l["answered"].as_u64().unwrap() > 20 * 7, "{l}");
    assert_eq!(l["devices"].as_array().unwrap().len(), 7, "{l}");
    assert!(l["recent_round_trip_us"].as_f64().unwrap() > 0.0, "{l}");
    for failed in [
        "exceptions",
        "timeouts",
        "garbled",
        "disconnects",
        "refused",
    ] {
        assert_eq!(l[failed], 0, "{failed}: {l}");
    }
    assert!(l["last_failure"].is_null(), "{l}");
    let name = l["name"].as_str().unwrap();
    assert!(
        metrics.contains(&format!("biax_modbus_connected{{link=\"{name}\",")),
        "{metrics}"
    );
    let n = run["sample_count"].as_u64().unwrap();
    assert!(n > 20, "{run}");
    assert_eq!(rows as u64, n);
    // The x plates compacted the simulated powder, the y plates held.
    let p = devices.positions_m();
    assert!(p[PlateId::XPlus.index()] < home[1] - 1e-4, "{p:?}");
    assert!((p[PlateId::YMinus.index()] - home[2]).abs() < 1e-6, "{p:?}");
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_compaction_protocol_runs_to_done_on_the_real_backend_over_tcp() {
    let devices = devices();
    let (addr, _) = serve(&devices).await;
    let rig = real_rig(
        &format!("[real.links.sim]\ntcp = \"{addr}\"\n"),
        ["sim"; 4],
        "sim",
    );
    compaction_runs_to_done("real-tcp", rig, &devices).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_compaction_protocol_runs_to_done_on_the_real_backend_over_rtu() {
    let pty = PtyPair::new("rtu");
    let devices = devices();
    let serial = SerialSettings {
        path: pty.b.clone(),
        baud: 115_200,
        parity: Parity::Even,
        stop_bits: 1,
    };
    tokio::spawn(serve_rtu(
        open_serial(&serial).unwrap(),
        devices.clone(),
        FaultHandle::default(),
    ));
    let rig = real_rig(
        &format!(
            "[real.links.line]\nserial = \"{}\"\nbaud = 115200\nparity = \"even\"\n",
            pty.a.display()
        ),
        ["line"; 4],
        "line",
    );
    compaction_runs_to_done("real-rtu", rig, &devices).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_lost_mid_run_stops_the_other_plates_faults_the_run_and_keeps_its_samples() {
    let devices = devices();
    // x plates and the amplifiers on one link, y plates on another.
    let (addr_a, _) = serve(&devices).await;
    let (addr_b, faults_b) = serve(&devices).await;
    let rig = real_rig(
        &format!("[real.links.a]\ntcp = \"{addr_a}\"\n[real.links.b]\ntcp = \"{addr_b}\"\n"),
        ["a", "a", "b", "b"],
        "a",
    );
    let home = rig.home_positions_m();
    let d = start_daemon("real-link-lost", rig).await;
    let base = format!("http://{}", d.local_addr);
    let id = start_compaction(&base, &devices, home).await;
    // Then cut link b.
    faults_b.set(WireFaults {
        link_down: true,
        ..WireFaults::default()
    });
    let b = base.clone();
    let (run, rows) = tokio::task::spawn_blocking(move || {
        let run = wait_for_run(&b, id, 60.0);
        (run.clone(), csv_rows(&b, id))
    })
    .await
    .unwrap();
    assert_eq!(run["state"], "faulted", "{run}");
    let text = run.to_string();
    assert!(
        text.contains(&addr_b.to_string()),
        "the reason names the lost link: {run}"
    );
    // Every sample stored before the fault is still there.
    let n = run["sample_count"].as_u64().unwrap();
    assert!(n > 0, "{run}");
    assert_eq!(rows as u64, n);
    // The plates on the live link were stopped: x_plus comes to rest, well short of where
    // 30 s of compaction would take it.
    let mut at_rest = false;
    for _ in 0..1000 {
        let p0 = devices.positions_m();
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        let p1 = devices.positions_m();
        if p0[1] == p1[1] && p0[0] == p1[0] {
            at_rest = true;
            break;
        }
    }
    assert!(at_rest, "the x plates kept moving after the fault");
    // The API says which link went: b down with its failure, a still up. The daemon keeps
    // reconnecting b (the device accepts the connection, then resets it), so wait for a
    // moment when both the rig and the metrics see it down rather than reading once.
    let b = base.clone();
    let (rig, metrics) = tokio::task::spawn_blocking(move || {
        let b_down = |rig: &serde_json::Value, metrics: &str| {
            let down = rig["links"].as_array().is_some_and(|links| {
                links
                    .iter()
                    .any(|l| l["name"] == "b" && l["connected"] == false)
            });
            down && metrics
                .lines()
                .any(|l| l.starts_with("biax_modbus_connected{link=\"b\",") && l.ends_with(" 0"))
        };
        let mut last = (rig_json(&b), metrics_text(&b));
        for _ in 0..200 {
            if b_down(&last.0, &last.1) {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
            last = (rig_json(&b), metrics_text(&b));
        }
        last
    })
    .await
    .unwrap();
    let link = |name: &str| {
        rig["links"]
            .as_array()
            .unwrap()
            .iter()
            .find(|l| l["name"] == name)
            .unwrap_or_else(|| panic!("link {name} in {rig}"))
            .clone()
    };
    let (a, lost) = (link("a"), link("b"));
    assert_eq!(a["connected"], true, "{a}");
    assert_eq!(lost["connected"], false, "{lost}");
    assert_eq!(lost["last_failure"]["kind"], "disconnected", "{lost}");
    assert!(
        lost["last_failure"]["message"]
            .as_str()
            .unwrap()
            .contains(&addr_b.to_string()),
        "{lost}"
    );
    assert!(lost["disconnects"].as_u64().unwrap() >= 1, "{lost}");
    assert!(
        metrics.contains("biax_modbus_connected{link=\"b\","),
        "{metrics}"
    );
    assert!(
        metrics
            .lines()
            .any(|l| l.starts_with("biax_modbus_connected{link=\"b\",") && l.ends_with(" 0")),
        "{metrics}"
    );
    d.shutdown().await.unwrap();
}

fn metrics_text(base: &str) -> String {
    let (s, b) = call("GET", &format!("{base}/metrics"), Some(ADMIN), None);
    assert_eq!(s, 200, "{b}");
    b
}

/// The devices may be powered after the daemon: it starts anyway, says why the rig is not
/// ready, takes the samples once the devices answer (tripped, as the first samples failed), and
/// the operator's reset enables the drives, after which a run goes to done.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_starts_before_its_devices_and_a_reset_enables_them_once_they_answer() {
    // A port nothing listens on yet; the devices come up on it later.
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let rig = real_rig(
        &format!("[real.links.sim]\ntcp = \"{addr}\"\n"),
        ["sim"; 4],
        "sim",
    );
    let mut config = common::config("real-late-devices");
    config.control_rate_hz = Some(50.0);
    let d = biax::daemon::start(config, rig, Backend::Real)
        .await
        .unwrap_or_else(|e| panic!("the daemon must start without its devices: {e:#}"));
    let base = format!("http://{}", d.local_addr);

    // Not ready, and (once the first sample has been tried) why.
    let b = base.clone();
    let a = addr.to_string();
    let why = tokio::task::spawn_blocking(move || {
        let t0 = std::time::Instant::now();
        loop {
            let (s, body) = call("GET", &format!("{b}/api/v1/rig"), Some(VIEWER), None);
            assert_eq!(s, 503, "{body}");
            let not_ready = json(&body);
            assert_eq!(not_ready["error"]["code"], "rig_not_ready", "{body}");
            let why = not_ready["error"]["message"].as_str().unwrap().to_string();
            if why.contains(&a) || t0.elapsed().as_secs() > 10 {
                return why;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    })
    .await
    .unwrap();
    assert!(
        why.contains(&addr.to_string()) && why.contains("refused"),
        "the reason names the link and the cause: {why}"
    );

    // The devices come up.
    let devices = devices();
    let listener = tokio::net::TcpListener::bind(addr).await.unwrap();
    tokio::spawn(serve_tcp_with_faults(
        listener,
        devices.clone(),
        FaultHandle::default(),
    ));
    let mut snap = d.control.snapshot.clone();
    tokio::time::timeout(
        std::time::Duration::from_secs(30),
        snap.wait_for(|s| s.sample.is_some()),
    )
    .await
    .expect("samples once the devices answer")
    .unwrap();

    let b = base.clone();
    let run = tokio::task::spawn_blocking(move || {
        let rig = rig_json(&b);
        assert_eq!(
            rig["supervisor"]["state"], "tripped",
            "{}",
            rig["supervisor"]
        );
        let states: Vec<_> = rig["sample"]["axes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a["state"]["state"].clone())
            .collect();
        assert!(states.iter().all(|s| s == "disabled"), "{states:?}");
        assert_eq!(rig["links"][0]["connected"], true, "{}", rig["links"]);
        take_control(&b);
        let (s, r) = call(
            "POST",
            &format!("{b}/api/v1/rig/reset"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200, "{r}");
        // Armed, and the drives enabled by the reset.
        let t0 = std::time::Instant::now();
        loop {
            let rig = rig_json(&b);
            let idle = rig["sample"]["axes"]
                .as_array()
                .unwrap()
                .iter()
                .all(|a| a["state"]["state"] == "idle");
            if rig["supervisor"]["state"] == "armed" && idle {
                break;
            }
            assert!(t0.elapsed().as_secs() < 10, "not armed and idle: {rig}");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        let id = post_run(&b, &common::short_protocol(1.0));
        wait_for_run(&b, id, 120.0)
    })
    .await
    .unwrap();
    assert_eq!(run["state"], "done", "{run}");
    d.shutdown().await.unwrap();
}
