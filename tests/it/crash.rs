//! kill -9 mid-run: the daemon process is killed while a run is acquiring; after a restart
//! the run is `interrupted`, and every sample committed before the kill is still readable
//! (at most the last second is lost).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{self, OPERATOR, VIEWER, call, json};

/// The daemon process; killed and reaped when dropped, so a failing test leaves no process.
pub(crate) struct Proc(pub(crate) std::process::Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(crate) fn spawn_daemon(dir: &std::path::Path) -> (Proc, String) {
    spawn_daemon_with(dir, "", &[])
}

/// `biax serve` with the test tokens, `extra_config` (top-level TOML keys) and `args`; the
/// process and its base URL once it listens.
pub(crate) fn spawn_daemon_with(
    dir: &std::path::Path,
    extra_config: &str,
    args: &[&str],
) -> (Proc, String) {
    let cfg = dir.join("biax.toml");
    let mut text = format!(
        "listen = \"127.0.0.1:0\"\ndata_dir = \"{}\"\n{extra_config}",
        dir.join("data").display()
    );
    for t in common::tokens() {
        text += &format!(
            "\n[[tokens]]\nname = \"{}\"\ntoken = \"{}\"\nrole = \"{}\"\n",
            t.name,
            t.token,
            format!("{:?}", t.role).to_lowercase()
        );
    }
    std::fs::write(&cfg, text).unwrap();
    let mut child = Proc(
        Command::new(env!("CARGO_BIN_EXE_biax"))
            .arg("serve")
            .args(args)
            .arg("--config")
            .arg(&cfg)
            .env("RUST_LOG", "warn")
            .stderr(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let stderr = child.0.stderr.take().unwrap();
    let mut lines = BufReader::new(stderr).lines();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        assert!(Instant::now() < deadline, "the daemon did not start");
        let line = lines.next().expect("the daemon exited").unwrap();
        if let Some(i) = line.find("on http://") {
            let rest = &line[i + "on http://".len()..];
            let addr = rest.split('/').next().unwrap().to_string();
            // Keep draining stderr so the daemon never blocks on a full pipe.
            std::thread::spawn(move || for _ in lines.by_ref() {});
            return (child, format!("http://{addr}"));
        }
    }
}

#[test]
fn kill_9_mid_run_loses_at_most_the_last_second() {
    let dir = common::temp_dir("crash");
    let (mut child, base) = spawn_daemon(&dir);
    let (s, _) = call(
        "POST",
        &format!("{base}/api/v1/rig/control"),
        Some(OPERATOR),
        None,
    );
    assert_eq!(s, 200);
    let (s, b) = call(
        "POST",
        &format!("{base}/api/v1/runs"),
        Some(OPERATOR),
        Some(&common::short_protocol(60.0)),
    );
    assert_eq!(s, 201, "{b}");
    let id = json(&b)["id"].as_i64().unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    let (_, r) = call(
        "GET",
        &format!("{base}/api/v1/runs/{id}"),
        Some(VIEWER),
        None,
    );
    let r = json(&r);
    let stored_before = r["sample_count"].as_u64().unwrap();
    let recorded_before = r["live"]["samples_recorded"].as_u64().unwrap();
    assert!(stored_before > 50, "{r}");
    child.0.kill().unwrap(); // SIGKILL
    let _ = child.0.wait();

    let (child, base) = spawn_daemon(&dir);
    let (_, r) = call(
        "GET",
        &format!("{base}/api/v1/runs/{id}"),
        Some(VIEWER),
        None,
    );
    let r = json(&r);
    assert_eq!(r["state"], "interrupted", "{r}");
    let after = r["sample_count"].as_u64().unwrap();
    assert!(
        after >= stored_before,
        "lost committed samples: {after} < {stored_before}"
    );
    // At 100 Hz, one second is 100 samples: at most that many of what was recorded is lost.
    assert!(
        after + 100 >= recorded_before,
        "lost more than a second: {after} of {recorded_before}"
    );
    let (s, csv_text) = call(
        "GET",
        &format!("{base}/api/v1/runs/{id}/samples"),
        Some(VIEWER),
        None,
    );
    assert_eq!(s, 200);
    assert_eq!(csv_text.lines().count() as u64 - 1, after);
    drop(child);
}
