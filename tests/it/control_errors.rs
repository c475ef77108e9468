//! Issue 17, item 3 on the control side: a hardware error keeps its kind on the way to the
//! HTTP status (a dead link is not a refused command), and an e-stop that does not reach the
//! drives is reported, never dropped. Against the simulated Modbus devices.

use std::time::Duration;

use biax::stream::{StreamBody, StreamMsg};
use biax_modbus::sim_server::WireFaults;
use biax_rig::ValidRig;
use tokio::sync::broadcast;

use crate::common::{self, OPERATOR, VIEWER, call, json};
use crate::real_backend::{devices, real_rig, serve, start_daemon};

/// Every device on one TCP link; a generous watchdog (a loaded machine stalls debug builds).
fn one_link_rig(addr: std::net::SocketAddr) -> ValidRig {
    let mut rig = real_rig(
        &format!("[real.links.sim]\ntcp = \"{addr}\"\n"),
        ["sim"; 4],
        "sim",
    );
    rig.description.control.supervisor.max_sample_gap_s = 2.0;
    rig
}

fn link_down() -> WireFaults {
    WireFaults {
        link_down: true,
        ..WireFaults::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dead_link_answers_503_where_a_command_beyond_the_limits_answers_422() {
    let devices = devices();
    let (addr, faults) = serve(&devices).await;
    let d = start_daemon("control-errors-link", one_link_rig(addr)).await;
    let base = format!("http://{}", d.local_addr);
    tokio::task::spawn_blocking(move || {
        common::take_control(&base);
        // x_plus at full speed outward for 10 s would leave its travel: the rig refuses it.
        let max = json(&call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None).1)["plates"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["plate"] == "x_plus")
            .unwrap()["max_speed_m_per_s"]
            .as_f64()
            .unwrap();
        let jog = format!(r#"{{"plate":"x_plus","velocity_m_per_s":{max},"duration_s":10}}"#);
        let (s, body) = call(
            "POST",
            &format!("{base}/api/v1/rig/jog"),
            Some(OPERATOR),
            Some(&jog),
        );
        assert_eq!(s, 422, "{body}");
        assert_eq!(json(&body)["error"]["code"], "rig_refused", "{body}");

        // The link dies: resetting and taring cannot reach the devices. That is not a
        // refusal of the command but an unreachable rig.
        faults.set(link_down());
        for path in ["reset", "tare"] {
            let (s, body) = call(
                "POST",
                &format!("{base}/api/v1/rig/{path}"),
                Some(OPERATOR),
                None,
            );
            assert_eq!(s, 503, "{path}: {body}");
            assert_eq!(
                json(&body)["error"]["code"],
                "rig_unreachable",
                "{path}: {body}"
            );
        }
        faults.clear();
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}

/// The next alarm on the stream within `timeout`.
async fn next_alarm(
    rx: &mut broadcast::Receiver<StreamMsg>,
    timeout: Duration,
) -> Option<serde_json::Value> {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        match tokio::time::timeout_at(deadline, rx.recv()).await {
            Err(_) | Ok(Err(broadcast::error::RecvError::Closed)) => return None,
            Ok(Err(broadcast::error::RecvError::Lagged(_))) => {}
            Ok(Ok(msg)) => {
                if let StreamBody::Event("alarm", v) = &msg.body {
                    return Some((**v).clone());
                }
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estop_that_does_not_reach_the_drives_is_reported_not_dropped() {
    common::capture_logs();
    let devices = devices();
    let (addr, faults) = serve(&devices).await;
    let d = start_daemon("control-errors-estop", one_link_rig(addr)).await;
    let base = format!("http://{}", d.local_addr);
    let mut stream = d.control.stream.subscribe();
    faults.set(link_down());
    let b = base.clone();
    let (s, body) = tokio::task::spawn_blocking(move || {
        call("POST", &format!("{b}/api/v1/rig/estop"), None, None)
    })
    .await
    .unwrap();
    // The answer says the stop did not reach the drives, not "all plates stopped".
    assert_eq!(s, 503, "{body}");
    let e = json(&body);
    assert_eq!(e["error"]["code"], "estop_failed", "{body}");
    let says_why =
        |m: &str| m.contains("did not reach the drives") && m.contains("hardware emergency stop");
    assert!(says_why(e["error"]["message"].as_str().unwrap()), "{body}");
    // An alarm on the stream says so (a lost sample raises its own alarm first).
    let mut alarm = None;
    while let Some(a) = next_alarm(&mut stream, Duration::from_secs(10)).await {
        if a["alarm"] == "emergency_stop_failed" {
            alarm = Some(a);
            break;
        }
        assert_ne!(a["alarm"], "emergency_stop", "reported as carried out: {a}");
    }
    let alarm = alarm.expect("no alarm says the e-stop failed");
    assert!(says_why(alarm["message"].as_str().unwrap()), "{alarm}");
    // So do the rig's state and the log, at error level.
    let b = base.clone();
    let rig = tokio::task::spawn_blocking(move || {
        json(&call("GET", &format!("{b}/api/v1/rig"), Some(VIEWER), None).1)
    })
    .await
    .unwrap();
    let failure = rig["estop_failure"].as_str().unwrap_or_default();
    assert!(says_why(failure), "GET /rig: {rig}");
    let logs = common::captured_logs();
    assert!(
        logs.lines()
            .any(|l| l.contains("ERROR") && l.contains("emergency stop did not reach the drives")),
        "no error-level log line for the failed e-stop in:\n{logs}"
    );

    // With the link back, a reset clears it.
    faults.clear();
    let b = base.clone();
    tokio::task::spawn_blocking(move || {
        common::take_control(&b);
        let t0 = std::time::Instant::now();
        loop {
            let (s, body) = call(
                "POST",
                &format!("{b}/api/v1/rig/reset"),
                Some(OPERATOR),
                None,
            );
            if s == 200 {
                break;
            }
            assert!(
                t0.elapsed().as_secs() < 20,
                "reset never succeeded: {s} {body}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let rig = json(&call("GET", &format!("{b}/api/v1/rig"), Some(VIEWER), None).1);
        assert!(rig["estop_failure"].is_null(), "{rig}");
    })
    .await
    .unwrap();
    d.shutdown().await.unwrap();
}
