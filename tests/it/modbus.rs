//! mbpoll — a Modbus client nobody here wrote — against `biax sim-devices` over TCP: it reads
//! the position and status registers and writes a move; the assertions are on mbpoll's output.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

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
