//! Daemon under load (`cargo bench --bench daemon_load`; needs `wrk`: apt-get install wrk).
//!
//! For each control rate (100 Hz, 1 kHz): start the daemon on the kinematic simulator, connect
//! 50 SSE clients (each reading everything at 10 Hz decimation), run `wrk -c 64` against
//! `GET /api/v1/rig` for 10 s, and fire e-stops (each followed by a reset) meanwhile. Prints
//! the control loop's lag p50/p99/p99.9 and the e-stop latency (request received → stop
//! commanded) p50/p99, from the daemon's own histograms. Goals: loop lag p99 < 1 ms at 1 kHz;
//! e-stop p99 < 5 ms.

use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use biax::auth::Role;
use biax::config::{DaemonConfig, TokenConfig};
use biax_rig::ValidRig;
use biax_rig::description::Backend;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

const TOKEN: &str = "bench-admin-token-0000000001";

fn main() {
    if Command::new("wrk").arg("--version").output().is_err() {
        eprintln!("daemon_load: `wrk` is not installed (apt-get install wrk); skipping");
        return;
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    for rate in [100.0, 1000.0] {
        rt.block_on(one(rate));
    }
}

async fn one(rate_hz: f64) {
    let dir = std::env::temp_dir().join(format!(
        "biax-bench-daemon-{}-{rate_hz}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let config = DaemonConfig {
        listen: "127.0.0.1:0".parse().expect("addr"),
        data_dir: dir.clone(),
        control_rate_hz: Some(rate_hz),
        tokens: vec![TokenConfig {
            name: "bench".into(),
            token: TOKEN.into(),
            role: Role::Admin,
        }],
        ..DaemonConfig::default()
    };
    let d = biax::daemon::start(config, ValidRig::braunschweig(), Backend::Kinematic)
        .await
        .expect("daemon");
    let addr = d.local_addr;
    let mut snap = d.control.snapshot.clone();
    let _ = snap.wait_for(|s| s.sample.is_some()).await;

    // 50 SSE clients reading as fast as they can.
    let stop = Arc::new(AtomicBool::new(false));
    let bytes = Arc::new(AtomicU64::new(0));
    let mut clients = Vec::new();
    for _ in 0..50 {
        let (stop, bytes) = (stop.clone(), bytes.clone());
        clients.push(tokio::spawn(async move {
            let Ok(mut s) = tokio::net::TcpStream::connect(addr).await else { return };
            let req = format!("GET /api/v1/stream?rate_hz=10 HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\n\r\n");
            if s.write_all(req.as_bytes()).await.is_err() {
                return;
            }
            let mut buf = vec![0u8; 16384];
            while !stop.load(Ordering::Relaxed) {
                match tokio::time::timeout(Duration::from_millis(200), s.read(&mut buf)).await {
                    Ok(Ok(0)) | Ok(Err(_)) => return,
                    Ok(Ok(n)) => {
                        bytes.fetch_add(n as u64, Ordering::Relaxed);
                    }
                    Err(_) => {}
                }
            }
        }));
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    d.metrics.loop_lag.reset();
    d.metrics.estop_latency.reset();

    // wrk for 10 s, e-stops meanwhile.
    let url = format!("http://{addr}/api/v1/rig");
    let wrk = tokio::task::spawn_blocking(move || {
        Command::new("wrk")
            .args(["-t", "2", "-c", "64", "-d", "10s", "-H"])
            .arg(format!("Authorization: Bearer {TOKEN}"))
            .arg(&url)
            .output()
    });
    let control = d.control.clone();
    let state = d.state.clone();
    let mut estops = 0;
    for _ in 0..40 {
        tokio::time::sleep(Duration::from_millis(200)).await;
        control.estop.trigger(Duration::from_secs(1)).await;
        let _ = state.lease.take("bench", Duration::from_secs(60));
        let _ = control.ask(biax::control::Request::Reset).await;
        estops += 1;
    }
    let out = wrk.await.expect("wrk task").expect("wrk");
    let wrk_text = String::from_utf8_lossy(&out.stdout).to_string();
    let rps = wrk_text
        .lines()
        .find(|l| l.starts_with("Requests/sec"))
        .unwrap_or("Requests/sec: ?")
        .to_string();
    stop.store(true, Ordering::Relaxed);
    for c in clients {
        let _ = c.await;
    }
    let m = &d.metrics;
    println!(
        "{rate_hz:>6.0} Hz control loop, wrk -c 64 on GET /rig ({}) + 50 SSE clients ({:.1} MB streamed): \
         loop lag p50 {:.3} ms, p99 {:.3} ms, p99.9 {:.3} ms ({} ticks); e-stop latency p50 {:.3} ms, p99 {:.3} ms ({estops} e-stops); drops {}",
        rps.trim(),
        bytes.load(Ordering::Relaxed) as f64 / 1e6,
        m.loop_lag.quantile_s(0.5) * 1e3,
        m.loop_lag.quantile_s(0.99) * 1e3,
        m.loop_lag.quantile_s(0.999) * 1e3,
        m.loop_lag.count(),
        m.estop_latency.quantile_s(0.5) * 1e3,
        m.estop_latency.quantile_s(0.99) * 1e3,
        m.stream_drops.load(Ordering::Relaxed),
    );
    let _ = d.shutdown().await;
    let _ = std::fs::remove_dir_all(&dir);
}
