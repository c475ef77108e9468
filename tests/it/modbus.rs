//! mbpoll — a Modbus client nobody here wrote — against `biax sim-devices` over TCP: it reads
//! the position and status registers and writes a move; the assertions are on mbpoll's output.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::pty::PtyPair;

struct Proc(std::process::Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Run mbpoll once against unit 2 (x_plus); mbpoll numbers registers from 1.
fn mbpoll(port: u16, args: &[&str]) -> String {
    let out = Command::new("mbpoll")
        .args(["-m", "tcp", "-a", "2", "-1", "-p", &port.to_string()])
        .args(args)
        .arg("127.0.0.1")
        .output()
        .expect("mbpoll is installed by scripts/test-all (apt-get install mbpoll)");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "mbpoll {args:?} failed:\n{text}");
    text
}

fn write(port: u16, reference: &str, kind: &str, values: &[&str]) -> String {
    let out = Command::new("mbpoll")
        .args([
            "-m",
            "tcp",
            "-a",
            "2",
            "-p",
            &port.to_string(),
            "-r",
            reference,
            "-t",
            kind,
            "-B",
            "127.0.0.1",
        ])
        .args(values)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success() && text.contains("Written"),
        "mbpoll write failed:\n{text}"
    );
    text
}

/// The value mbpoll printed for a reference, e.g. `[3]: 650000` (a tab after the colon).
fn value(text: &str, reference: u32) -> i64 {
    let tag = format!("[{reference}]:");
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with(&tag))
        .unwrap_or_else(|| panic!("no {tag} in:\n{text}"));
    line[line.find(':').unwrap() + 1..].trim().parse().unwrap()
}

#[test]
fn mbpoll_reads_and_moves_a_simulated_drive() {
    let port = free_port();
    let mut child = Proc(
        Command::new(env!("CARGO_BIN_EXE_biax"))
            .args(["sim-devices", "--tcp", &format!("127.0.0.1:{port}")])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut lines = BufReader::new(child.0.stderr.take().unwrap()).lines();
    let banner = lines.next().unwrap().unwrap();
    assert!(banner.contains("modbus tcp://"), "{banner}");
    // Generic map: input 2-3 actual position (i32, 0.1 µm), input 0 status word.
    let out = mbpoll(port, &["-r", "3", "-c", "2", "-t", "3:int", "-B"]);
    assert_eq!(value(&out, 3), 650_000, "x_plus at home, 65 mm:\n{out}");
    let out = mbpoll(port, &["-r", "1", "-t", "3"]);
    assert_eq!(value(&out, 1), 0, "not enabled yet:\n{out}");
    // Target 60 mm, 2 mm/s, 10 mm/s², then enable + start (control bits 0 and 1).
    write(port, "3", "4:int", &["600000"]);
    write(port, "5", "4:int", &["20000"]);
    write(port, "7", "4:int", &["10000"]);
    write(port, "1", "4", &["3"]);
    std::thread::sleep(Duration::from_millis(400));
    let out = mbpoll(port, &["-r", "3", "-c", "2", "-t", "3:int", "-B"]);
    let p = value(&out, 3);
    assert!(
        p < 650_000 - 2_000 && p > 600_000,
        "moving towards 60 mm: {p}\n{out}"
    );
    let out = mbpoll(port, &["-r", "1", "-t", "3"]);
    let status = value(&out, 1);
    assert_eq!(status & 0b11, 0b11, "ready and moving: {status:#b}\n{out}");
    // An unmapped register: mbpoll reports the device's exception.
    let bad = Command::new("mbpoll")
        .args([
            "-m",
            "tcp",
            "-a",
            "2",
            "-1",
            "-p",
            &port.to_string(),
            "-r",
            "30000",
            "-t",
            "3",
            "127.0.0.1",
        ])
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&bad.stdout),
        String::from_utf8_lossy(&bad.stderr)
    );
    assert!(
        text.to_lowercase().contains("illegal data address"),
        "{text}"
    );
}

fn sim_devices(args: &[&str]) -> Proc {
    sim_devices_with_banner(args).0
}

/// `biax sim-devices ARGS` started, and the first line it wrote (its banner).
fn sim_devices_with_banner(args: &[&str]) -> (Proc, String) {
    let mut child = Proc(
        Command::new(env!("CARGO_BIN_EXE_biax"))
            .arg("sim-devices")
            .args(args)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let banner = BufReader::new(child.0.stderr.take().unwrap())
        .lines()
        .next()
        .unwrap()
        .unwrap();
    assert!(banner.contains("biax sim-devices:"), "{banner}");
    (child, banner)
}

fn mbpoll_rtu(port: &std::path::Path, args: &[&str]) -> String {
    let out = Command::new("mbpoll")
        .args([
            "-m", "rtu", "-a", "2", "-1", "-b", "115200", "-P", "even", "-o", "2",
        ])
        .args(args)
        .arg(port)
        .output()
        .expect("mbpoll");
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn mbpoll_reads_the_simulated_drives_over_rtu_and_sees_an_injected_exception() {
    let pty = PtyPair::new("rtu");
    let (a, b) = (&pty.a, &pty.b);
    let _sim = sim_devices(&["--rtu", b.to_str().unwrap(), "--baud", "115200"]);
    let out = mbpoll_rtu(a, &["-r", "3", "-c", "2", "-t", "3:int", "-B"]);
    assert_eq!(value(&out, 3), 650_000, "x_plus at home, 65 mm:\n{out}");
    // The amplifier of lc2 (unit 12) answers too: 5 channels of 2 registers.
    let out = mbpoll_rtu(a, &["-a", "12", "-r", "1", "-c", "10", "-t", "3"]);
    assert!(out.contains("[10]:"), "{out}");

    let pty2 = PtyPair::new("rtu-exception");
    let (a2, b2) = (&pty2.a, &pty2.b);
    let _sim2 = sim_devices(&[
        "--rtu",
        b2.to_str().unwrap(),
        "--exception",
        "4",
        "--fault-unit",
        "2",
    ]);
    let out = mbpoll_rtu(a2, &["-r", "1", "-t", "3"]);
    assert!(
        out.to_lowercase()
            .contains("slave device or server failure"),
        "{out}"
    );
}

#[test]
fn biax_serve_runs_the_real_backend_against_biax_sim_devices() {
    let port = free_port();
    let _sim = sim_devices(&["--tcp", &format!("127.0.0.1:{port}")]);
    let dir = crate::common::temp_dir("serve-real");
    let rig_file = dir.join("rig.toml");
    let example = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("hardware/examples/real-sim-devices.toml"),
    )
    .unwrap();
    std::fs::write(
        &rig_file,
        example.replace("127.0.0.1:5020", &format!("127.0.0.1:{port}")),
    )
    .unwrap();
    let http = free_port();
    let _serve = Proc(
        Command::new(env!("CARGO_BIN_EXE_biax"))
            .args([
                "serve",
                "--rig",
                "real",
                "--listen",
                &format!("127.0.0.1:{http}"),
            ])
            .arg("--rig-file")
            .arg(&rig_file)
            .arg("--data-dir")
            .arg(dir.join("data"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let token_file = dir.join("data/admin.token");
    let mut body = None;
    for _ in 0..600 {
        if let Ok(token) = std::fs::read_to_string(&token_file) {
            let url = format!("http://127.0.0.1:{http}/api/v1/rig");
            let agent = crate::common::agent();
            if let Ok(mut r) = agent
                .get(&url)
                .header("Authorization", format!("Bearer {}", token.trim()))
                .call()
                && r.status() == 200
            {
                body = Some(r.body_mut().read_to_string().unwrap());
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let body = body.expect("biax serve --rig real never answered");
    assert!(body.contains("\"backend\":\"real\""), "{body}");
}

#[test]
fn mbpoll_reads_a_busy_polling_sim_devices_and_the_flag_is_checked() {
    let port = free_port();
    let address = format!("127.0.0.1:{port}");
    let (_devices, banner) = sim_devices_with_banner(&["--tcp", &address, "--busy-poll-us", "500"]);
    assert!(banner.contains("busy-polling up to 500 µs"), "{banner}");
    // Each mbpoll run is one request on a new connection; after answering, the connection
    // spins its 500 µs, then parks until mbpoll closes it.
    let out = mbpoll(port, &["-r", "3", "-c", "2", "-t", "3:int", "-B"]);
    assert_eq!(value(&out, 3), 650_000, "x_plus at home, 65 mm:\n{out}");
    write(port, "3", "4:int", &["600000"]);
    let out = mbpoll(port, &["-r", "3", "-c", "2", "-t", "4:int", "-B"]);
    assert_eq!(value(&out, 3), 600_000, "the target written:\n{out}");

    let refused = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_biax"))
            .arg("sim-devices")
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let e = refused(&["--tcp", "127.0.0.1:0", "--busy-poll-us", "20000"]);
    assert!(e.contains("--busy-poll-us"), "{e}");
    let e = refused(&["--rtu", "/nonexistent-pty", "--busy-poll-us", "100"]);
    assert!(
        e.contains("--busy-poll-us is for the TCP servers, and there are none"),
        "{e}"
    );
}
