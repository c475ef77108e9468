//! Busy polling on Modbus TCP (`BusConfig::busy_poll_us` on our bus, `TcpServerOptions::
//! busy_poll_us` on the simulated devices): with it on at either end or both, the bus behaves
//! as without it: reads and writes, a device exception, a timeout when the device does not
//! answer (the spin is bounded: the request ends in `Timeout`, it does not hang), a late reply
//! never taken for the next answer, and a reconnection after the link drops. The real rig runs
//! over a link whose description asks for busy polling. No assertion here is on timing; the
//! outer bound on each step only turns a hang into a failure.

mod modbus_common;

use std::sync::atomic::Ordering;
use std::time::Duration;

use biax_modbus::bus::{Bus, BusConfig, Link};
use biax_modbus::config::RealConfig;
use biax_modbus::real::real_rig;
use biax_modbus::sim_server::{TcpServerOptions, WireFaults};
use biax_rig::{AxisState, Clock, ErrorKind, PlateId, Rig};
use modbus_common::*;

/// Fail instead of hanging (a generous bound, far above any timeout used here).
async fn bounded<T>(what: &str, f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(30), f)
        .await
        .unwrap_or_else(|_| panic!("{what} hung"))
}

fn bus(addr: std::net::SocketAddr, busy_poll_us: u64, timeout_ms: u64, retries: u32) -> Bus {
    let mut c = BusConfig::new(Link::Tcp(addr), timeout_ms);
    c.read_retries = retries;
    c.busy_poll_us = busy_poll_us;
    Bus::spawn(c)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reads_writes_timeouts_and_reconnects_with_busy_polling_at_either_end() {
    // (bus, server) budgets in µs: each end alone and both.
    for (client_us, server_us) in [(300, 0), (0, 300), (300, 300), (5_000, 5_000)] {
        let case = format!("bus {client_us} µs, server {server_us} µs");
        let devices = devices("generic_positioning.toml");
        let (addr, faults) = serve_with(
            &devices,
            TcpServerOptions {
                busy_poll_us: server_us,
            },
        )
        .await;
        let bus = bus(addr, client_us, 300, 0);
        let x = bus.device(2);

        // Writes and reads, many in a row (most answers come within the spin).
        for i in 0..200u16 {
            bounded(&case, x.write(2, &[i, 0x1111 ^ i])).await.unwrap();
            let words = bounded(&case, x.read_holding(2, 2)).await.unwrap();
            assert_eq!(words, vec![i, 0x1111 ^ i], "{case}");
        }
        let words = bounded(&case, x.read_input(2, 5)).await.unwrap();
        assert_eq!(words.len(), 5, "{case}");
        // The registers hold the last write.
        assert_eq!(
            bounded(&case, x.read_holding(2, 2)).await.unwrap(),
            vec![199, 0x1111 ^ 199],
            "{case}"
        );

        // A device exception is still one.
        faults.set(WireFaults {
            exception: Some(4),
            remaining: Some(1),
            ..WireFaults::default()
        });
        let e = bounded(&case, x.read_holding(2, 2)).await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::DeviceException, "{case}: {e}");

        // No answer at all: a timeout, not a spin forever.
        faults.set(WireFaults {
            drop_replies: true,
            ..WireFaults::default()
        });
        let e = bounded(&case, x.read_holding(2, 2)).await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{case}: {e}");
        assert!(bus.stats().timeouts.load(Ordering::Relaxed) >= 1, "{case}");
        faults.clear();

        // A late answer: the request times out, and the late reply is never taken for the
        // next request's answer (the link was reconnected).
        bounded(&case, x.write(4, &[0x0002, 0x2222])).await.unwrap();
        faults.set(WireFaults {
            delay_ms: 600,
            remaining: Some(1),
            ..WireFaults::default()
        });
        let e = bounded(&case, x.read_holding(2, 2)).await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{case}: {e}");
        assert_eq!(
            bounded(&case, x.read_holding(4, 2)).await.unwrap(),
            vec![0x0002, 0x2222],
            "{case}"
        );

        // The link drops: Disconnected; back up: the bus reconnects after its backoff.
        let reconnects = bus.stats().reconnects.load(Ordering::Relaxed);
        faults.set(WireFaults {
            link_down: true,
            ..WireFaults::default()
        });
        let e = bounded(&case, x.read_holding(2, 2)).await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Disconnected, "{case}: {e}");
        faults.clear();
        let mut ok = false;
        for _ in 0..200 {
            if bounded(&case, x.read_holding(4, 2)).await.is_ok() {
                ok = true;
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(ok, "{case}: the bus never reconnected");
        assert!(
            bus.stats().reconnects.load(Ordering::Relaxed) > reconnects,
            "{case}"
        );
        // And it works as before.
        assert_eq!(
            bounded(&case, x.read_holding(2, 2)).await.unwrap(),
            vec![199, 0x1111 ^ 199],
            "{case}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_real_rig_runs_over_a_busy_polling_link_from_its_description() {
    let devices = devices("generic_positioning.toml");
    let (addr, _faults) = serve_with(&devices, TcpServerOptions { busy_poll_us: 200 }).await;
    let links = format!("{}busy_poll_us = 200\n", tcp_link("sim", addr));
    let rig = valid_rig(&real_rig_toml(
        &links,
        ["sim"; 4],
        "sim",
        "generic_positioning",
        1000,
    ));
    assert_eq!(
        RealConfig::of(&rig)
            .unwrap()
            .unwrap()
            .resolve()
            .unwrap()
            .links["sim"]
            .busy_poll_us,
        200
    );
    let home = rig.home_positions_m();
    let (mut rig, buses) = bounded("building the rig", real_rig(rig, Clock::real()))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let s = bounded("a sample", rig.sample()).await.unwrap();
    assert!((s.axis(PlateId::XMinus).position_m - home[0]).abs() < 1e-6);
    assert_eq!(s.axis(PlateId::XMinus).state, AxisState::Idle);
    // The plate moves and gets there.
    let target = home[0] + 0.002;
    bounded(
        "a move",
        rig.apply(&[biax_rig::PlateCommand {
            plate: PlateId::XMinus,
            command: biax_rig::AxisCommand::MoveTo {
                position_m: target,
                velocity_m_per_s: 0.002,
                acceleration_m_per_s2: 0.01,
            },
        }]),
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let mut reached = false;
    for _ in 0..2000 {
        let s = bounded("a sample", rig.sample()).await.unwrap();
        let a = s.axis(PlateId::XMinus);
        if a.state == AxisState::Idle && (a.position_m - target).abs() < 1e-6 {
            reached = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    assert!(reached, "x_minus never reached {target}");
    assert!(buses.0["sim"].stats().answered.load(Ordering::Relaxed) > 10);
}
