//! Modbus round trips (`cargo bench -p biax-modbus --bench modbus_bus`; needs python3 with
//! pymodbus 3.16.1 and pyserial, as scripts/test-all installs).
//!
//! One request at a time, reading the generic drive's readback block (5 input registers at 2:
//! position, velocity, fault code):
//! - TCP on 127.0.0.1: our bus against our simulated devices and against a pymodbus server,
//!   beside the pymodbus client doing the same polling against both; then again with busy
//!   polling on (our bus spinning up to `BUS_BUSY_POLL_US` for each answer, our simulated
//!   devices "always awake" like a firmware loop, spinning up to `SERVER_BUSY_POLL_US` for the
//!   next request), the pymodbus client against the same busy-polling devices so both clients
//!   are compared against the same server, and our busy-polling bus against the (parking)
//!   pymodbus server beside the pymodbus client against it; and a bare client (no Modbus
//!   stack, no runtime) against the busy devices and the pymodbus server, for what any client
//!   could reach against each. Every TCP pairing runs 1 s in turn, for 5 rounds; the figures
//!   are medians over the rounds, and each ratio comes with its lowest and highest round;
//! - RTU at 115200 baud, 8E1 on the wire (11 bits a byte), through a line emulator that holds
//!   the master sides of two ptys, one for each end (a pty has no baud rate: the emulator holds
//!   every byte for its wire time and keeps 3.5 characters of silence between frames), the
//!   same four pairings, 3 s each. (It once relayed through two socat pty pairs: the two socat
//!   hops each way added about 90 µs to every round trip on this VM, p50 3030 → 2940 µs, and
//!   cost our bus 3–4 points of the line's limit.)
//!
//! Prints round trips per second and latency p50/p99, and for each TCP mode whether it meets
//! the goal. Goals: our bus ≥ 5× the pymodbus client's rate on TCP; on RTU within 10 % of the
//! line's theoretical limit for the frame size.
//!
//! Why two TCP modes: on an idle machine (above all a virtual one, whose idle vCPUs halt) a
//! round trip on loopback is dominated by waking the parked threads at both ends, not by the
//! work of either client, so the ratio of two clients says little about the clients. Busy
//! polling removes the wake-ups a process can remove for itself, at the price of a core spinning
//! at each end while it waits; the pymodbus client (blocking sockets) keeps its own.

#[path = "../tests/modbus_common/mod.rs"]
mod modbus_common;

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use biax_modbus::bus::{Bus, BusConfig, Link, Parity, SerialSettings, open_serial};
use biax_modbus::sim_server::{
    FaultHandle, TcpServerOptions, serve_rtu, serve_tcp, serve_tcp_with_options,
};
use hdrhistogram::Histogram;
use modbus_common::*;
use nix::pty::openpty;
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};

fn full_run() -> bool {
    std::env::args().any(|a| a == "--bench")
}

/// Seconds per measurement: 3 (RTU) or 1 (each TCP round) under `cargo bench`, a short smoke
/// run under `cargo test` (which runs bench targets without `--bench`).
fn seconds() -> f64 {
    if full_run() { 3.0 } else { 0.3 }
}

/// TCP rounds: every TCP pairing is measured once a round, in turn, so that a slow patch of
/// the (shared, virtual) machine falls on all of them alike instead of on whichever ran then.
fn tcp_rounds() -> usize {
    if full_run() { 5 } else { 1 }
}

fn tcp_seconds() -> f64 {
    if full_run() { 1.0 } else { 0.3 }
}
const ADDRESS: u16 = 2;
const COUNT: u16 = 5;
const BAUD: u32 = 115_200;
const BITS_PER_BYTE: u32 = 11;
/// Busy mode: how long our bus spins for each answer (µs).
const BUS_BUSY_POLL_US: u64 = 1000;
/// Busy mode: how long our simulated devices spin for the next request after an answer (µs).
const SERVER_BUSY_POLL_US: u64 = 1000;
const GOAL: f64 = 5.0;

#[derive(Debug, Clone)]
struct Figures {
    rate_per_s: f64,
    p50_us: f64,
    p99_us: f64,
    errors: u64,
}

/// The median of each figure over rounds; errors are summed.
fn median(rounds: &[Figures]) -> Figures {
    let mid = |f: fn(&Figures) -> f64| {
        let mut v: Vec<f64> = rounds.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    };
    Figures {
        rate_per_s: mid(|f| f.rate_per_s),
        p50_us: mid(|f| f.p50_us),
        p99_us: mid(|f| f.p99_us),
        errors: rounds.iter().map(|f| f.errors).sum(),
    }
}

fn print(what: &str, f: &Figures) {
    println!(
        "{what:<52} {:>9.0} round trips/s   p50 {:>8.1} µs   p99 {:>8.1} µs{}",
        f.rate_per_s,
        f.p50_us,
        f.p99_us,
        if f.errors > 0 {
            format!("   ({} errors)", f.errors)
        } else {
            String::new()
        }
    );
}

/// Our bus polling one device for `seconds`, busy-polling up to `busy_poll_us` (TCP).
fn ours(rt: &tokio::runtime::Runtime, link: Link, busy_poll_us: u64, seconds: f64) -> Figures {
    rt.block_on(async move {
        tokio::spawn(async move {
            let mut config = BusConfig::new(link, 2000);
            config.read_retries = 0;
            config.busy_poll_us = busy_poll_us;
            let device = Bus::spawn(config).device(2);
            // Connect and warm up.
            for _ in 0..100 {
                if device.read_input(ADDRESS, COUNT).await.is_ok() {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            let mut h = Histogram::<u64>::new(3).unwrap();
            let mut errors = 0;
            let t0 = Instant::now();
            let mut n = 0u64;
            while t0.elapsed().as_secs_f64() < seconds {
                let t = Instant::now();
                if device.read_input(ADDRESS, COUNT).await.is_err() {
                    errors += 1;
                }
                let _ = h.record(t.elapsed().as_nanos() as u64);
                n += 1;
            }
            let f = Figures {
                rate_per_s: n as f64 / t0.elapsed().as_secs_f64(),
                p50_us: h.value_at_quantile(0.5) as f64 / 1e3,
                p99_us: h.value_at_quantile(0.99) as f64 / 1e3,
                errors,
            };
            // Let the bus task see its last handle go and close the port (serial ports are
            // opened exclusively: the pymodbus client comes next).
            drop(device);
            tokio::time::sleep(Duration::from_millis(100)).await;
            f
        })
        .await
        .unwrap()
    })
}

/// A bare client, for reference: no Modbus stack and no runtime, one fixed request frame (only
/// the transaction id changes) written on a non-blocking socket, then `recv` in a spin until the
/// whole answer is in. What a real client does beyond it is that client's own cost; what is
/// left is the kernel's loopback path and the server, so `bare / pymodbus client` is about the
/// most any client can reach against that server.
fn bare(addr: std::net::SocketAddr, seconds: f64) -> Figures {
    let mut s = std::net::TcpStream::connect(addr).expect("connect");
    s.set_nodelay(true).unwrap();
    s.set_nonblocking(true).unwrap();
    // MBAP (transaction id, protocol 0, length 6, unit 2) + function 4, address, count.
    let mut request = [0, 0, 0, 0, 0, 6, 2, 4, 0, 0, 0, 0];
    request[8..10].copy_from_slice(&ADDRESS.to_be_bytes());
    request[10..12].copy_from_slice(&COUNT.to_be_bytes());
    let answer_len = 9 + 2 * usize::from(COUNT);
    let mut answer = [0u8; 260];
    let mut once = |tid: u16| -> bool {
        request[..2].copy_from_slice(&tid.to_be_bytes());
        if s.write_all(&request).is_err() {
            return false;
        }
        let (mut got, deadline) = (0, Instant::now() + Duration::from_secs(2));
        while got < answer_len {
            match s.read(&mut answer[got..]) {
                Ok(0) => return false,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if Instant::now() > deadline {
                        return false;
                    }
                    std::hint::spin_loop();
                }
                Err(_) => return false,
            }
        }
        answer[..2] == tid.to_be_bytes() && answer[7] == 4
    };
    for tid in 0..100 {
        once(tid);
    }
    let mut h = Histogram::<u64>::new(3).unwrap();
    let (mut n, mut errors) = (0u64, 0u64);
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        if !once(n as u16) {
            errors += 1;
        }
        let _ = h.record(t.elapsed().as_nanos() as u64);
        n += 1;
    }
    Figures {
        rate_per_s: n as f64 / t0.elapsed().as_secs_f64(),
        p50_us: h.value_at_quantile(0.5) as f64 / 1e3,
        p99_us: h.value_at_quantile(0.99) as f64 / 1e3,
        errors,
    }
}

/// The ratio of our bus to the pymodbus client for each pair of rows (each pair against the
/// same server; medians, and the lowest and highest ratio of one round), whether each meets
/// the goal, and a line saying where the mode meets it.
fn verdict(mode: &str, pairs: &[(&str, &Figures, &Figures, (f64, f64))]) {
    let mut met = Vec::new();
    let mut not_met = Vec::new();
    for (what, ours, theirs, (low, high)) in pairs {
        let ratio = ours.rate_per_s / theirs.rate_per_s.max(f64::MIN_POSITIVE);
        let ok = ratio >= GOAL && ours.errors == 0;
        println!(
            "   biax bus / pymodbus client {what}: {ratio:.2}× (rounds {low:.2}–{high:.2}×; {})",
            if ok {
                "meets the goal"
            } else {
                "below the goal"
            }
        );
        if ok { &mut met } else { &mut not_met }.push(*what);
    }
    let list = |v: &[&str]| v.join("; ");
    println!(
        "   => {mode} mode, goal biax bus ≥ {GOAL}× the pymodbus client on TCP: {}",
        match (met.is_empty(), not_met.is_empty()) {
            (false, true) => "MET".to_string(),
            (true, _) => "NOT MET".to_string(),
            (false, false) => format!("met {}; NOT met {}", list(&met), list(&not_met)),
        }
    );
}

/// The pymodbus client polling the same block for `seconds`.
fn theirs(args: &[String], seconds: f64) -> Figures {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/pymodbus/client_bench.py");
    let out = Command::new("python3")
        .arg(script)
        .args(args)
        .args([
            "--address",
            &ADDRESS.to_string(),
            "--count",
            &COUNT.to_string(),
        ])
        .args(["--seconds", &seconds.to_string()])
        .output()
        .expect("python3");
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "pymodbus client said {text:?} ({e}); stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    Figures {
        rate_per_s: v["rate_per_s"].as_f64().unwrap_or(0.0),
        p50_us: v["p50_us"].as_f64().unwrap_or(0.0),
        p99_us: v["p99_us"].as_f64().unwrap_or(0.0),
        errors: v["errors"].as_u64().unwrap_or(0),
    }
}

/// A half-duplex RTU line between two ends, each a pty whose master side the emulator holds:
/// bytes pass after their wire time, and a new frame (a change of direction, or a sender
/// starting again after the line fell silent) goes on the wire only after 3.5 characters of
/// silence. The emulator owns the ptys (no relay such as socat in between), so what a round
/// trip costs beyond the wire is the ends' own latency and the kernel's pty path.
struct LineEmulator {
    /// The device paths of the two ends (`/dev/pts/N`), for the master and for the slave.
    master_end: PathBuf,
    slave_end: PathBuf,
    /// The emulator keeps each end's slave side open too, so that one end closing (the bus
    /// giving way to the pymodbus client) does not hang the line up.
    _held: [OwnedFd; 2],
}

/// A pty in raw mode (no echo, no line editing): its master and its slave's path.
fn raw_pty() -> (File, OwnedFd, PathBuf) {
    let pty = openpty(None, None).expect("openpty");
    let mut t = tcgetattr(&pty.slave).expect("tcgetattr on the pty");
    cfmakeraw(&mut t);
    tcsetattr(&pty.slave, SetArg::TCSANOW, &t).expect("tcsetattr on the pty");
    let path = std::fs::read_link(format!("/proc/self/fd/{}", pty.slave.as_raw_fd()))
        .expect("the pty's device path");
    (File::from(pty.master), pty.slave, path)
}

impl LineEmulator {
    fn start() -> LineEmulator {
        let byte = Duration::from_secs_f64(f64::from(BITS_PER_BYTE) / f64::from(BAUD));
        let gap = byte.mul_f64(3.5);
        let (a, a_slave, a_path) = raw_pty();
        let (b, b_slave, b_path) = raw_pty();
        // (when the wire is next free, which end sent last)
        let wire = Arc::new(Mutex::new((Instant::now(), 0u8)));
        let (a2, b2) = (a.try_clone().unwrap(), b.try_clone().unwrap());
        for (dir, from, to) in [(1u8, a, b), (2u8, b2, a2)] {
            let wire = wire.clone();
            std::thread::spawn(move || {
                let (mut from, mut to) = (from, to);
                let mut buf = [0u8; 512];
                loop {
                    let n = match from.read(&mut buf) {
                        Ok(0) | Err(_) => return,
                        Ok(n) => n,
                    };
                    let now = Instant::now();
                    let done = {
                        let mut w = wire.lock().unwrap();
                        let new_frame = w.1 != dir || now > w.0;
                        let start = if new_frame {
                            w.0.max(now - gap) + gap
                        } else {
                            w.0
                        };
                        let start = start.max(now);
                        let done = start + byte * n as u32;
                        *w = (done, dir);
                        done
                    };
                    // The receiver sees the bytes when the last one has crossed the wire.
                    let left = done.saturating_duration_since(Instant::now());
                    if left > Duration::from_micros(200) {
                        std::thread::sleep(left - Duration::from_micros(150));
                    }
                    while Instant::now() < done {
                        std::hint::spin_loop();
                    }
                    if to.write_all(&buf[..n]).is_err() {
                        return;
                    }
                }
            });
        }
        LineEmulator {
            master_end: a_path,
            slave_end: b_path,
            _held: [a_slave, b_slave],
        }
    }
}

fn main() {
    if !Command::new("python3")
        .args(["-c", "import pymodbus, serial"])
        .status()
        .is_ok_and(|s| s.success())
    {
        eprintln!(
            "modbus_bus: needs python3 with pymodbus 3.16.1 and pyserial (scripts/test-all installs them); skipping"
        );
        return;
    }
    let map = drive_map("generic_positioning.toml");
    let client_rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    // Our simulated devices get a runtime (and thread) of their own, as pymodbus gets a process.
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();

    println!(
        "== Modbus TCP on 127.0.0.1: read {COUNT} input registers, one request at a time; every pairing \
         {} s in turn, {} rounds; medians over the rounds",
        tcp_seconds(),
        tcp_rounds()
    );
    let devices = devices("generic_positioning.toml");
    let listener = server_rt
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .unwrap();
    let sim_addr = listener.local_addr().unwrap();
    server_rt.spawn(serve_tcp(listener, devices.clone()));
    let port = free_port();
    let _pymodbus = Pymodbus::start(&map, &["--tcp".into(), port.to_string()]);
    let pm_addr = format!("127.0.0.1:{port}").parse().unwrap();

    // A second server, the same devices kept "always awake".
    let busy_listener = server_rt
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .unwrap();
    let busy_addr = busy_listener.local_addr().unwrap();
    server_rt.spawn(serve_tcp_with_options(
        busy_listener,
        devices.clone(),
        FaultHandle::default(),
        TcpServerOptions {
            busy_poll_us: SERVER_BUSY_POLL_US,
        },
    ));

    // Every TCP pairing, measured in turn once a round.
    let sim_port = sim_addr.port().to_string();
    let busy_port = busy_addr.port().to_string();
    let pm_port = port.to_string();
    type Run<'a> = Box<dyn Fn(f64) -> Figures + 'a>;
    let rt = &client_rt;
    let pairings: Vec<(&str, Run)> = vec![
        (
            "biax bus      → biax sim-devices",
            Box::new(|t| ours(rt, Link::Tcp(sim_addr), 0, t)),
        ),
        (
            "pymodbus client → biax sim-devices",
            Box::new(|t| theirs(&["--tcp".into(), sim_port.clone()], t)),
        ),
        (
            "biax bus      → pymodbus server",
            Box::new(|t| ours(rt, Link::Tcp(pm_addr), 0, t)),
        ),
        (
            "pymodbus client → pymodbus server",
            Box::new(|t| theirs(&["--tcp".into(), pm_port.clone()], t)),
        ),
        (
            "biax bus (busy) → biax sim-devices (busy)",
            Box::new(|t| ours(rt, Link::Tcp(busy_addr), BUS_BUSY_POLL_US, t)),
        ),
        (
            "pymodbus client → biax sim-devices (busy)",
            Box::new(|t| theirs(&["--tcp".into(), busy_port.clone()], t)),
        ),
        (
            "biax bus (busy) → pymodbus server",
            Box::new(|t| ours(rt, Link::Tcp(pm_addr), BUS_BUSY_POLL_US, t)),
        ),
        (
            "bare client → biax sim-devices (busy)",
            Box::new(|t| bare(busy_addr, t)),
        ),
        (
            "bare client → pymodbus server",
            Box::new(|t| bare(pm_addr, t)),
        ),
    ];
    let mut rounds: Vec<Vec<Figures>> = vec![Vec::new(); pairings.len()];
    for _ in 0..tcp_rounds() {
        for (k, (_, run)) in pairings.iter().enumerate() {
            rounds[k].push(run(tcp_seconds()));
        }
    }
    let m: Vec<Figures> = rounds.iter().map(|r| median(r)).collect();
    let row = |k: usize| print(pairings[k].0, &m[k]);
    // The spread of one pairing's ratio to another over the rounds, each round with itself.
    let spread = |a: usize, b: usize| {
        let mut r: Vec<f64> = rounds[a]
            .iter()
            .zip(&rounds[b])
            .map(|(x, y)| x.rate_per_s / y.rate_per_s.max(f64::MIN_POSITIVE))
            .collect();
        r.sort_by(f64::total_cmp);
        (r[0], r[r.len() - 1])
    };

    println!("-- default: every end parks while it waits (no busy polling)");
    (0..4).for_each(row);
    verdict(
        "default",
        &[
            ("against biax sim-devices", &m[0], &m[1], spread(0, 1)),
            ("against the pymodbus server", &m[2], &m[3], spread(2, 3)),
        ],
    );
    println!(
        "-- busy polling: our bus spins up to {BUS_BUSY_POLL_US} µs for each answer; biax sim-devices \
         (--busy-poll-us {SERVER_BUSY_POLL_US}) spins up to {SERVER_BUSY_POLL_US} µs for the next request; \
         the pymodbus client and server cannot (blocking sockets / asyncio) and park as before"
    );
    (4..7).for_each(row);
    println!("   (pymodbus client → pymodbus server: the default row above, same server)");
    verdict(
        "busy polling",
        &[
            (
                "against biax sim-devices (busy), both clients",
                &m[4],
                &m[5],
                spread(4, 5),
            ),
            (
                "against the pymodbus server, both clients",
                &m[6],
                &m[3],
                spread(6, 3),
            ),
        ],
    );
    println!(
        "-- for reference, a bare client: no Modbus stack, no runtime, a fixed request on a non-blocking socket and recv in a spin"
    );
    (7..9).for_each(row);
    println!(
        "   biax bus (busy) at {:.0} % of the bare client against biax sim-devices (busy), {:.0} % against the pymodbus server",
        100.0 * m[4].rate_per_s / m[7].rate_per_s,
        100.0 * m[6].rate_per_s / m[8].rate_per_s
    );
    println!(
        "   bare client / pymodbus client: {:.1}× against biax sim-devices (busy), {:.1}× against the pymodbus server \
         (what a client without any cost of its own would reach)",
        m[7].rate_per_s / m[5].rate_per_s,
        m[8].rate_per_s / m[3].rate_per_s
    );

    // RTU: request 8 bytes, response 3 + 2·COUNT + 2, and 3.5 characters of silence after each.
    let request = 8.0;
    let response = 5.0 + 2.0 * f64::from(COUNT);
    let limit = f64::from(BAUD) / (f64::from(BITS_PER_BYTE) * (request + response + 2.0 * 3.5));
    println!(
        "== Modbus RTU at {BAUD} baud, 8E1 on the wire ({BITS_PER_BYTE} bits a byte), through a line emulator: \
         {request} + {response} bytes + 2 × 3.5 characters a round trip → theoretical limit {limit:.1} round trips/s"
    );
    let serial = |path: &Path| SerialSettings {
        path: path.to_path_buf(),
        baud: BAUD,
        parity: Parity::None,
        stop_bits: 1,
    };
    // Our devices on one line.
    let line1 = LineEmulator::start();
    let port = {
        // The port registers with the reactor of the runtime that serves it.
        let _g = server_rt.enter();
        open_serial(&serial(&line1.slave_end)).unwrap()
    };
    server_rt.spawn(serve_rtu(port, devices.clone(), FaultHandle::default()));
    let e = ours(
        &client_rt,
        Link::Rtu(serial(&line1.master_end)),
        0,
        seconds(),
    );
    print("biax bus      → biax sim-devices (RTU)", &e);
    let f = theirs(
        &["--serial".into(), line1.master_end.display().to_string()],
        seconds(),
    );
    print("pymodbus client → biax sim-devices (RTU)", &f);
    // pymodbus on another.
    let line2 = LineEmulator::start();
    let _pm_rtu = Pymodbus::start(
        &map,
        &["--serial".into(), line2.slave_end.display().to_string()],
    );
    let g = ours(
        &client_rt,
        Link::Rtu(serial(&line2.master_end)),
        0,
        seconds(),
    );
    print("biax bus      → pymodbus server (RTU)", &g);
    let h = theirs(
        &["--serial".into(), line2.master_end.display().to_string()],
        seconds(),
    );
    print("pymodbus client → pymodbus server (RTU)", &h);
    println!(
        "   biax bus at {:.1} % (biax sim-devices) and {:.1} % (pymodbus server) of the line's limit (goal ≥ 90 %)",
        100.0 * e.rate_per_s / limit,
        100.0 * g.rate_per_s / limit
    );
}
