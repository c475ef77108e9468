//! Drive faults and impossible readbacks on the real backend, against the simulated devices
//! (`biax sim-devices`' drives and amplifiers, in the test's process so faults can be injected
//! at the right moment): a drive that enters fault while a run compacts trips the supervisor
//! at once, and the trip, the run's fault, the streamed alarm and the log all name the plate
//! and the code (hex and decimal); drives that read an impossible box keep the rig not ready
//! (runs refused with the plate pair, the distance and the limits; nothing moves) until they
//! read a plausible one, when the rig is ready again without a reset.

use std::time::{Duration, Instant};

use biax::stream::{StreamBody, StreamMsg};
use biax_rig::{PlateId, ValidRig};
use tokio::sync::broadcast;

use crate::common::{self, OPERATOR, VIEWER, call, json, take_control, wait_for_run};
use crate::real_backend::{
    devices, post_run, real_rig, rig_json, serve, start_compaction, start_daemon,
};

/// The real backend's rig with every device on one TCP link. The stalled-loop check is not
/// what these tests are about, and a loaded machine can stall a debug build's loop for a
/// quarter of a second: it allows 2 s here, so the supervisor's first event is the one tested.
fn one_link_rig(addr: std::net::SocketAddr) -> ValidRig {
    let mut rig = real_rig(
        &format!("[real.links.sim]\ntcp = \"{addr}\"\n"),
        ["sim"; 4],
        "sim",
    );
    rig.description.control.supervisor.max_sample_gap_s = 2.0;
    rig
}

/// The next stream event that `accept` takes, given each event's kind and data, within
/// `timeout` (a lagging receiver skips what it missed and keeps looking).
async fn wait_for_event(
    rx: &mut broadcast::Receiver<StreamMsg>,
    mut accept: impl FnMut(&str, &serde_json::Value) -> bool,
    timeout: Duration,
) -> Option<serde_json::Value> {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        match tokio::time::timeout_at(deadline, rx.recv()).await {
            Err(_) | Ok(Err(broadcast::error::RecvError::Closed)) => return None,
            Ok(Err(broadcast::error::RecvError::Lagged(_))) => {}
            Ok(Ok(msg)) => {
                if let StreamBody::Event(k, v) = &msg.body
                    && accept(k, v)
                {
                    return Some((**v).clone());
                }
            }
        }
    }
}

/// Poll `GET /rig` until `done` holds (or panic after `timeout_s`); the last answer.
fn wait_for_rig(
    base: &str,
    timeout_s: f64,
    what: &str,
    done: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let rig = rig_json(base);
        if done(&rig) {
            return rig;
        }
        assert!(
            t0.elapsed().as_secs_f64() < timeout_s,
            "{what} not within {timeout_s} s: supervisor {}",
            rig["supervisor"]
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_drive_fault_after_an_accepted_command_trips_at_once_and_every_report_names_plate_and_code()
 {
    common::capture_logs();
    let devices = devices();
    let (addr, _) = serve(&devices).await;
    let rig = one_link_rig(addr);
    let home = rig.home_positions_m();
    let d = start_daemon("drive-fault", rig).await;
    let base = format!("http://{}", d.local_addr);
    let id = start_compaction(&base, &devices, home).await;

    let mut stream = d.control.stream.subscribe();
    devices.drive(PlateId::XPlus).inject_fault(0x0A01);
    let named = |text: &str| text.contains("plate x_plus: drive fault 0x0A01 (2561)");

    // The alarm, streamed at once: the sample that shows the fault trips the supervisor, no
    // command has to be refused first.
    let mut before = Vec::new();
    let alarm = wait_for_event(
        &mut stream,
        |kind, v| {
            if kind == "supervisor" {
                before.push(v["kind"].clone());
            }
            kind == "alarm" && v["alarm"] == "drive_fault"
        },
        Duration::from_secs(30),
    )
    .await
    .expect("a drive_fault alarm on the stream");
    assert!(named(alarm["message"].as_str().unwrap()), "{alarm}");
    assert_eq!(
        before,
        ["drive_fault"],
        "the supervisor's events up to the alarm"
    );

    let b = base.clone();
    let (run, events, rig) = tokio::task::spawn_blocking(move || {
        let run = wait_for_run(&b, id, 60.0);
        let (s, events) = call(
            "GET",
            &format!("{b}/api/v1/runs/{id}/events"),
            Some(VIEWER),
            None,
        );
        assert_eq!(s, 200, "{events}");
        (run, json(&events), rig_json(&b))
    })
    .await
    .unwrap();
    // The run faulted with that reason, and its record has the supervisor's event.
    assert_eq!(run["state"], "faulted", "{run}");
    let fault = run["stop"]["fault"].as_str().unwrap();
    assert!(
        fault.starts_with("safety supervisor: ") && named(fault),
        "{fault}"
    );
    assert!(
        events["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "supervisor"
                && e["data"]["kind"] == "drive_fault"
                && named(e["message"].as_str().unwrap())),
        "{events}"
    );
    // The supervisor tripped, and says so.
    assert_eq!(
        rig["supervisor"]["state"], "tripped",
        "{}",
        rig["supervisor"]
    );
    assert!(
        named(rig["supervisor"]["reason"].as_str().unwrap()),
        "{}",
        rig["supervisor"]
    );
    // A log line for operators.
    let logs = common::captured_logs();
    assert!(
        logs.lines().any(|l| l.contains("WARN") && named(l)),
        "no log line names the fault in:\n{logs}"
    );
    // Every plate was stopped: x_minus comes to rest, well short of 30 s of compaction.
    let mut at_rest = false;
    for _ in 0..1000 {
        let p0 = devices.positions_m();
        tokio::time::sleep(Duration::from_millis(20)).await;
        if devices.positions_m() == p0 {
            at_rest = true;
            break;
        }
    }
    assert!(at_rest, "the plates kept moving after the fault");
    d.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn drives_that_read_an_impossible_box_keep_the_rig_not_ready_until_they_read_a_plausible_one()
{
    let devices = devices();
    // Uncommissioned drives: every encoder reads 0, a 0 mm box.
    for plate in PlateId::ALL {
        devices.drive(plate).read_position_as(Some(0.0));
    }
    let (addr, _) = serve(&devices).await;
    let rig = one_link_rig(addr);
    let home = rig.home_positions_m();
    let d = start_daemon("impossible-box", rig).await;
    let base = format!("http://{}", d.local_addr);
    let says_why = |text: &str| {
        text.contains("Lx = x_plus − x_minus = 0.000 mm")
            && text.contains("plates x_minus and x_plus")
            && text.contains("[70.0, 130.0] mm")
    };
    let b = base.clone();
    let ticks_before = d.control.snapshot.borrow().ticks;
    tokio::task::spawn_blocking(move || {
        // GET /rig says why the rig is not ready.
        let rig = wait_for_rig(&b, 30.0, "not ready", |r| {
            r["supervisor"]["state"] == "not_ready"
        });
        assert_eq!(rig["ready"], false, "{}", rig["supervisor"]);
        let why = rig["not_ready_reason"].as_str().unwrap_or_default();
        assert!(
            says_why(why),
            "not_ready_reason: {}",
            rig["not_ready_reason"]
        );
        // A run is refused before it starts, with the same reason; so is a jog.
        take_control(&b);
        let jog = r#"{"plate":"x_plus","velocity_m_per_s":-0.001,"duration_s":0.5}"#;
        let (s, body) = call(
            "POST",
            &format!("{b}/api/v1/rig/jog"),
            Some(OPERATOR),
            Some(jog),
        );
        assert_eq!(s, 422, "{body}");
        assert!(says_why(&body), "{body}");
        let (s, body) = call(
            "POST",
            &format!("{b}/api/v1/runs"),
            Some(OPERATOR),
            Some(&common::short_protocol(1.0)),
        );
        assert_eq!(s, 503, "{body}");
        let e = json(&body);
        assert_eq!(e["error"]["code"], "rig_not_ready", "{body}");
        assert!(says_why(e["error"]["message"].as_str().unwrap()), "{body}");
        let (s, runs) = call("GET", &format!("{b}/api/v1/runs"), Some(VIEWER), None);
        assert_eq!(s, 200, "{runs}");
        assert_eq!(json(&runs)["total"], 0, "no run was created: {runs}");
    })
    .await
    .unwrap();
    // No motion was commanded: wait some control ticks, the plates are still at home.
    let mut snap = d.control.snapshot.clone();
    tokio::time::timeout(
        Duration::from_secs(30),
        snap.wait_for(|s| s.ticks > ticks_before + 20),
    )
    .await
    .expect("control ticks")
    .unwrap();
    assert_eq!(devices.positions_m(), home);

    // Commissioned: the encoders read the true positions. Ready again, no reset needed, and
    // a run goes to done.
    for plate in PlateId::ALL {
        devices.drive(plate).read_position_as(None);
    }
    let b = base.clone();
    let run = tokio::task::spawn_blocking(move || {
        let rig = wait_for_rig(&b, 30.0, "ready", |r| r["ready"] == true);
        assert_eq!(rig["supervisor"]["state"], "armed", "{}", rig["supervisor"]);
        assert!(
            rig["not_ready_reason"].is_null(),
            "{}",
            rig["not_ready_reason"]
        );
        let id = post_run(&b, &common::short_protocol(1.0));
        wait_for_run(&b, id, 120.0)
    })
    .await
    .unwrap();
    assert_eq!(run["state"], "done", "{run}");
    d.shutdown().await.unwrap();
}
