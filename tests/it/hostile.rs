//! The daemon under hostile use (issue 15): floods of anonymous requests, tokens in URLs,
//! operators stopping each other, stalls, a store that cannot grow. Each test here failed on
//! the code before its fix.

use std::time::{Duration, Instant};

use crate::common::{self, ADMIN, OPERATOR, OPERATOR2, VIEWER, call, json};
use crate::real_backend::post_run;

/// The audit log (newest first), once everything queued is committed.
fn audit_items(rt: &tokio::runtime::Runtime, d: &biax::daemon::Daemon) -> Vec<serde_json::Value> {
    assert!(rt.block_on(d.state.audit.flush(Duration::from_secs(10))));
    let (s, b) = call(
        "GET",
        &format!("http://{}/api/v1/audit?limit=1000", d.local_addr),
        Some(ADMIN),
        None,
    );
    assert_eq!(s, 200, "{b}");
    json(&b)["items"].as_array().unwrap().clone()
}

fn metric(base: &str, name: &str) -> f64 {
    let (_, text) = call("GET", &format!("{base}/metrics"), None, None);
    text.lines()
        .find_map(|l| l.strip_prefix(name).and_then(|v| v.trim().parse().ok()))
        .unwrap_or_else(|| panic!("no {name} in /metrics:\n{text}"))
}

/// Anonymous POSTs (no token, a wrong token, a token in the query) to unknown and known
/// paths while a run acquires: none becomes an audit row, all are counted, and the run ends
/// `done` with its samples.
#[test]
fn an_anonymous_flood_is_counted_not_audited_and_the_run_completes() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let d = rt.block_on(common::start("hostile-flood"));
    let base = format!("http://{}", d.local_addr);
    common::take_control(&base);
    let id = post_run(&base, &common::short_protocol(2.0));

    const PER_THREAD: usize = 500;
    let flooders: Vec<_> = (0..4)
        .map(|t| {
            let base = base.clone();
            std::thread::spawn(move || {
                let agent = common::agent();
                for i in 0..PER_THREAD {
                    let req = match (t + i) % 3 {
                        0 => agent.post(format!("{base}/api/v1/no-such-thing")),
                        1 => agent
                            .post(format!("{base}/api/v1/rig/reset"))
                            .header("Authorization", "Bearer not-a-token-of-this-daemon"),
                        _ => agent.post(format!("{base}/api/v1/rig/jog?access_token={OPERATOR}")),
                    };
                    let resp = req.send_empty().unwrap();
                    assert!(resp.status().is_client_error(), "{}", resp.status());
                }
            })
        })
        .collect();
    for f in flooders {
        f.join().unwrap();
    }
    let run = common::wait_for_run(&base, id, 120.0);
    assert_eq!(run["state"], "done", "{run}");
    assert!(run["sample_count"].as_u64().unwrap() > 50, "{run}");

    assert!(metric(&base, "biax_http_unauthenticated_total") >= (4 * PER_THREAD) as f64);
    let audit = audit_items(&rt, &d);
    let anonymous = audit.iter().filter(|r| r["who"] != "olga").count();
    assert_eq!(anonymous, 0, "anonymous requests were audited: {audit:?}");
    rt.block_on(d.shutdown()).unwrap();
}

/// A token in the query works for the stream only (EventSource), and a bearer token's
/// caller is who the audit log names.
#[test]
fn a_token_in_the_query_is_refused_outside_the_stream() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let d = rt.block_on(common::start("hostile-query-token"));
    let base = format!("http://{}", d.local_addr);
    let (s, b) = call(
        "GET",
        &format!("{base}/api/v1/rig?access_token={VIEWER}"),
        None,
        None,
    );
    assert_eq!(s, 401, "{b}");
    assert!(b.contains("only by GET /api/v1/stream"), "{b}");
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/rig/control?access_token={OPERATOR}"),
        None,
        None,
    );
    assert_eq!(s, 401, "{b}");
    let (s, _) = call(
        "POST",
        &format!("{base}/api/v1/rig/control"),
        Some(OPERATOR),
        None,
    );
    assert_eq!(s, 200);
    let items = audit_items(&rt, &d);
    assert_eq!(items.len(), 1, "{items:?}");
    assert_eq!(items[0]["who"], "olga", "{items:?}");
    rt.block_on(d.shutdown()).unwrap();
}

/// Two tokens with one name would share a lease; a daemon reachable from the network needs
/// configured tokens.
#[test]
fn a_config_with_shared_token_names_or_an_open_listen_without_tokens_is_refused() {
    let mut cfg = common::config("hostile-names");
    cfg.tokens[2].name = cfg.tokens[1].name.clone();
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("tokens[2].name") && e.contains("olga"), "{e}");

    let mut cfg = common::config("hostile-open");
    cfg.tokens.clear();
    cfg.listen = "0.0.0.0:0".parse().unwrap();
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("0.0.0.0:0") && e.contains("[[tokens]]"), "{e}");
}

/// The data directory and the database are private to the daemon's user.
#[cfg(unix)]
#[test]
fn the_store_is_created_private() {
    use std::os::unix::fs::PermissionsExt;
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut cfg = common::config("hostile-private");
    cfg.data_dir = cfg.data_dir.join("fresh");
    let data = cfg.data_dir.clone();
    let d = rt.block_on(common::start_with(cfg));
    let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&data), 0o700, "{}", data.display());
    for f in ["biax.sqlite", "biax.sqlite-wal", "pending-stops.json"] {
        let p = data.join(f);
        if p.exists() {
            assert_eq!(mode(&p), 0o600, "{}", p.display());
        }
    }
    assert!(data.join("biax.sqlite").exists());
    rt.block_on(d.shutdown()).unwrap();
}

/// Any operator may stop the rig (a safety action), lease or not; the run's reason and the
/// audit log name who did.
#[test]
fn a_stop_by_another_operator_is_allowed_and_named() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let d = rt.block_on(common::start("hostile-stop"));
    let base = format!("http://{}", d.local_addr);
    common::take_control(&base);
    let id = post_run(&base, &common::short_protocol(60.0));
    let mut snap = d.control.snapshot.clone();
    rt.block_on(snap.wait_for(|s| s.run.is_some())).unwrap();
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/rig/stop"),
        Some(OPERATOR2),
        None,
    );
    assert_eq!(s, 200, "{b}");
    assert_eq!(json(&b)["control_holder"], "olga", "{b}");
    let run = common::wait_for_run(&base, id, 60.0);
    assert_eq!(run["state"], "aborted", "{run}");
    assert!(
        run["stop_reason"].as_str().unwrap_or("").contains("otto")
            || run.to_string().contains("stop pressed by otto"),
        "{run}"
    );
    let items = audit_items(&rt, &d);
    assert!(
        items
            .iter()
            .any(|r| r["who"] == "otto" && r["action"] == "POST /api/v1/rig/stop"),
        "{items:?}"
    );
    rt.block_on(d.shutdown()).unwrap();
}

/// Once the e-stop has answered 200, the rig reads `estopped` at once, every time.
#[test]
fn the_rig_reads_estopped_as_soon_as_the_estop_answers() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let d = rt.block_on(common::start("hostile-estop-snapshot"));
    let base = format!("http://{}", d.local_addr);
    common::take_control(&base);
    for i in 0..20 {
        let (s, b) = call("POST", &format!("{base}/api/v1/rig/estop"), None, None);
        assert_eq!(s, 200, "{b}");
        assert_eq!(json(&b)["estopped"], true, "{b}");
        let (_, r) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
        assert_eq!(json(&r)["estopped"], true, "try {i}: {r}");
        let (s, b) = call(
            "POST",
            &format!("{base}/api/v1/rig/reset"),
            Some(OPERATOR),
            None,
        );
        assert_eq!(s, 200, "{b}");
        let (_, r) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
        assert_eq!(json(&r)["estopped"], false, "try {i}: {r}");
    }
    rt.block_on(d.shutdown()).unwrap();
}

/// A stalled process (SIGSTOP for a moment) shows in the metrics: skipped ticks counted, and
/// the recent lag window's maximum covers the stall while the cumulative p99 would not.
#[cfg(unix)]
#[test]
fn a_stall_is_counted_as_skipped_ticks_and_shows_in_the_recent_lag() {
    let dir = common::temp_dir("hostile-stall");
    let (child, base) = crate::crash::spawn_daemon(&dir);
    let pid = child.0.id().to_string();
    // Let the loop run a while, so a stall is a small fraction of all ticks.
    let t0 = Instant::now();
    while metric(&base, "biax_loop_ticks_total") < 300.0 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the loop does not tick"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // A loaded machine may have skipped ticks already: the stall is counted on top of them.
    let skipped_before = metric(&base, "biax_loop_ticks_skipped_total");
    let stop = std::process::Command::new("kill")
        .args(["-STOP", &pid])
        .status()
        .unwrap();
    assert!(stop.success());
    std::thread::sleep(Duration::from_millis(400));
    let cont = std::process::Command::new("kill")
        .args(["-CONT", &pid])
        .status()
        .unwrap();
    assert!(cont.success());
    let t0 = Instant::now();
    while metric(&base, "biax_loop_ticks_skipped_total") < skipped_before + 20.0 {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the stall was not counted"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(metric(&base, "biax_loop_ticks_late_total") >= 1.0);
    assert!(metric(&base, "biax_loop_lag_recent_max_seconds") >= 0.3);
    drop(child);
}

fn prlimit_fsize(pid: &str, limit: &str) {
    let s = std::process::Command::new("prlimit")
        // The soft limit only: raising a hard limit again needs CAP_SYS_RESOURCE.
        .args(["--pid", pid, &format!("--fsize={limit}:unlimited")])
        .status()
        .expect("prlimit (util-linux) runs");
    assert!(s.success(), "prlimit --fsize={limit} failed");
}

fn healthz(base: &str) -> (u16, serde_json::Value) {
    let (s, b) = call("GET", &format!("{base}/healthz"), None, None);
    (s, json(&b))
}

fn wait_until(what: &str, timeout_s: u64, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(
            t0.elapsed() < Duration::from_secs(timeout_s),
            "never: {what}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Starts a long run and waits until it has stored samples; returns its id.
fn start_long_run(base: &str) -> i64 {
    common::take_control(base);
    let id = post_run(base, &common::short_protocol(600.0));
    wait_until("samples are stored", 60, || {
        let (_, r) = call(
            "GET",
            &format!("{base}/api/v1/runs/{id}"),
            Some(VIEWER),
            None,
        );
        json(&r)["sample_count"].as_u64().unwrap_or(0) > 50
    });
    id
}

/// Lets the store's files grow by only a little from now on (RLIMIT_FSIZE, as `ulimit -f`).
fn limit_file_size(pid: &str, data: &std::path::Path) {
    let size = |f: &str| std::fs::metadata(data.join(f)).map_or(0, |m| m.len());
    let largest = size("biax.sqlite").max(size("biax.sqlite-wal"));
    prlimit_fsize(pid, &(largest + 16 * 1024).to_string());
}

/// A file-size limit reached mid-run (SIGXFSZ, EFBIG: what a full disk does too) faults the
/// run and stops the plates without killing the daemon; `/healthz` says the store is failing;
/// the stop record is retried until written once there is room, and one that never got
/// written is applied with its reason after a `kill -9` and restart.
#[cfg(target_os = "linux")]
#[test]
fn a_store_that_cannot_grow_faults_the_run_and_its_stop_is_never_lost() {
    let dir = common::temp_dir("hostile-fsize");
    let data = dir.join("data");
    let (mut child, base) = crate::crash::spawn_daemon(&dir);
    let pid = child.0.id().to_string();

    // Room again after a while: the stop record is written late, with every sample kept.
    let first = start_long_run(&base);
    limit_file_size(&pid, &data);
    wait_until("the store reports the failure", 120, || {
        let (s, h) = healthz(&base);
        s == 503 && h["store"]["pending_stops"] == serde_json::json!([first])
    });
    assert!(child.0.try_wait().unwrap().is_none(), "the daemon died");
    let (_, rig) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
    let rig = json(&rig);
    assert!(rig["run"].is_null(), "the run is over: {rig}");
    for (i, sp) in rig["sample"]["setpoints"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        assert_eq!(
            sp["velocity_m_per_s"], 0.0,
            "plate {i} still commanded: {rig}"
        );
    }
    prlimit_fsize(&pid, "unlimited");
    wait_until("the stop is written once there is room", 60, || {
        let (_, r) = call(
            "GET",
            &format!("{base}/api/v1/runs/{first}"),
            Some(VIEWER),
            None,
        );
        json(&r)["state"] == "faulted"
    });
    let (_, r) = call(
        "GET",
        &format!("{base}/api/v1/runs/{first}"),
        Some(VIEWER),
        None,
    );
    let r = json(&r);
    assert!(
        r["stop"]["reason"].as_str().unwrap().contains("store"),
        "{r}"
    );
    wait_until("healthy again", 30, || healthz(&base).0 == 200);

    // No room until the daemon is killed: the next start applies the journal's reason.
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/rig/reset"),
        Some(OPERATOR),
        None,
    );
    assert!(s == 200 || s == 409, "{b}");
    let second = start_long_run(&base);
    limit_file_size(&pid, &data);
    wait_until("the second stop is pending", 120, || {
        healthz(&base).1["store"]["pending_stops"] == serde_json::json!([second])
    });
    child.0.kill().unwrap();
    let _ = child.0.wait();
    let (child, base) = crate::crash::spawn_daemon(&dir);
    let (_, r) = call(
        "GET",
        &format!("{base}/api/v1/runs/{second}"),
        Some(VIEWER),
        None,
    );
    let r = json(&r);
    assert_eq!(r["state"], "faulted", "not `interrupted`: {r}");
    assert!(
        r["stop"]["reason"].as_str().unwrap().contains("store"),
        "{r}"
    );
    // Healthy once the restarted loop has its first sample: nothing is pending any more.
    wait_until("healthy after the restart", 30, || healthz(&base).0 == 200);
    assert_eq!(
        healthz(&base).1["store"]["pending_stops"],
        serde_json::json!([])
    );
    drop(child);
}

/// Protocol checks run off the async workers: on a runtime with one worker thread, an e-stop
/// posted right after a heavy validation answers before the validation does (before the fix
/// the validation held the only worker until it finished).
#[tokio::test(flavor = "current_thread")]
async fn a_heavy_validation_does_not_hold_up_the_estop() {
    let d = common::start("hostile-heavy").await;
    let mut p: serde_json::Value = serde_json::from_str(&common::short_protocol(1.0)).unwrap();
    let steps = p["steps"].take();
    p["steps"] =
        serde_json::json!([{ "label": "many", "repeat": { "times": 3000, "steps": steps } }]);
    let heavy = p.to_string();
    let state = d.state.clone();
    let validation = tokio::spawn(async move {
        let r = common::oneshot(
            &state,
            "POST",
            "/api/v1/protocols/validate",
            Some(VIEWER),
            &heavy,
        )
        .await;
        (r, Instant::now())
    });
    let state = d.state.clone();
    let estop = tokio::spawn(async move {
        let r = common::oneshot(&state, "POST", "/api/v1/rig/estop", None, "").await;
        (r, Instant::now())
    });
    let ((estop_answer, estop_at), (validation_answer, validation_at)) =
        (estop.await.unwrap(), validation.await.unwrap());
    assert_eq!(estop_answer.0, 200, "{}", estop_answer.1);
    assert!(validation_answer.0.is_success() || validation_answer.0.is_client_error());
    assert!(
        estop_at < validation_at,
        "the e-stop answered after the validation: {:?} later",
        estop_at - validation_at
    );
    d.shutdown().await.unwrap();
}

/// The e-stop's own listener (its own real-time thread) stops the rig and serves nothing else.
#[test]
fn the_estop_listener_stops_the_rig_and_serves_nothing_else() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut cfg = common::config("hostile-estop-listener");
    cfg.estop_listen = Some("127.0.0.1:0".parse().unwrap());
    let d = rt.block_on(common::start_with(cfg));
    let base = format!("http://{}", d.local_addr);
    let estop = format!("http://{}", d.estop_addr.expect("an e-stop listener"));
    let (s, b) = call("GET", &format!("{estop}/api/v1/rig"), Some(VIEWER), None);
    assert_eq!(s, 404, "{b}");
    let (s, b) = call(
        "POST",
        &format!("{estop}/api/v1/rig/reset"),
        Some(OPERATOR),
        None,
    );
    assert_eq!(s, 404, "{b}");
    let (s, b) = call("POST", &format!("{estop}/api/v1/rig/estop"), None, None);
    assert_eq!(s, 200, "{b}");
    let (_, r) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
    assert_eq!(json(&r)["estopped"], true, "{r}");
    let items = audit_items(&rt, &d);
    assert!(
        items
            .iter()
            .any(|r| r["action"] == "POST /api/v1/rig/estop"),
        "{items:?}"
    );
    rt.block_on(d.shutdown()).unwrap();
}

/// A run never starts on a stopped rig: with nothing running it is refused naming the stop;
/// queued behind a run that ends in an e-stop, it waits (visibly) for the reset, then runs.
#[test]
fn a_queued_run_waits_for_the_reset_and_none_starts_on_a_stopped_rig() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let d = rt.block_on(common::start("hostile-queue-trip"));
    let base = format!("http://{}", d.local_addr);
    common::take_control(&base);
    let (s, _) = call("POST", &format!("{base}/api/v1/rig/estop"), None, None);
    assert_eq!(s, 200);
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/runs"),
        Some(OPERATOR),
        Some(&common::short_protocol(1.0)),
    );
    assert_eq!(s, 409, "{b}");
    assert!(
        b.contains("emergency-stopped") && b.contains("reset"),
        "{b}"
    );
    let (s, _) = call(
        "POST",
        &format!("{base}/api/v1/rig/reset"),
        Some(OPERATOR),
        None,
    );
    assert_eq!(s, 200);

    let first = post_run(&base, &common::short_protocol(60.0));
    let second = post_run(&base, &common::short_protocol(1.0));
    let mut snap = d.control.snapshot.clone();
    rt.block_on(snap.wait_for(|s| s.run.as_ref().is_some_and(|r| r.id == first)))
        .unwrap();
    let (s, _) = call("POST", &format!("{base}/api/v1/rig/estop"), None, None);
    assert_eq!(s, 200);
    assert_eq!(common::wait_for_run(&base, first, 60.0)["state"], "faulted");
    // The second waits, and says why, for as long as nobody resets.
    rt.block_on(snap.wait_for(|s| s.queue_waiting.is_some()))
        .unwrap();
    let (_, r) = call("GET", &format!("{base}/api/v1/rig"), Some(VIEWER), None);
    let r = json(&r);
    assert_eq!(r["queue"], serde_json::json!([second]), "{r}");
    assert!(r["run"].is_null(), "{r}");
    let why = r["queue_waiting"].as_str().unwrap();
    assert!(
        why.contains(&format!("run {second} waits")) && why.contains("emergency-stopped"),
        "{why}"
    );
    let (_, r) = call(
        "GET",
        &format!("{base}/api/v1/runs/{second}"),
        Some(VIEWER),
        None,
    );
    assert_eq!(json(&r)["state"], "queued", "{r}");
    let (s, _) = call(
        "POST",
        &format!("{base}/api/v1/rig/reset"),
        Some(OPERATOR),
        None,
    );
    assert_eq!(s, 200);
    assert_eq!(common::wait_for_run(&base, second, 120.0)["state"], "done");
    rt.block_on(d.shutdown()).unwrap();
}
