//! The real backend (Modbus drive and amplifier drivers over our bus tasks) against the
//! simulated devices, over TCP on 127.0.0.1 and over RTU on a socat pty pair; every fault the
//! devices can be told to show, and the error kind it must end in.

mod modbus_common;

use std::time::Duration;

use biax_modbus::bus::{Bus, BusConfig, Link, Parity, SerialSettings};
use biax_modbus::drive::ModbusAxis;
use biax_modbus::real::real_rig;
use biax_modbus::sim_server::{FaultHandle, WireFaults, serve_rtu};
use biax_rig::limits::Limits;
use biax_rig::{
    Axis, AxisCommand, AxisState, Clock, ErrorKind, LoadCellId, PlateCommand, PlateId, Rig,
    ValidRig,
};
use modbus_common::*;

/// Sample until `done` holds (bounded by a count of samples, not by time).
async fn sample_until<R: Rig>(
    rig: &mut R,
    mut done: impl FnMut(&biax_rig::Sample) -> bool,
) -> biax_rig::Sample {
    let mut last = None;
    for _ in 0..2000 {
        let s = rig.sample().await.unwrap_or_else(|e| panic!("{e}"));
        if done(&s) {
            return s;
        }
        last = Some(s.axes);
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    panic!("the condition never held; last readbacks {last:#?}");
}

fn move_to(position_m: f64) -> AxisCommand {
    AxisCommand::MoveTo {
        position_m,
        velocity_m_per_s: 0.002,
        acceleration_m_per_s2: 0.01,
    }
}

async fn move_and_check<R: Rig>(rig: &mut R, plate: PlateId, target_m: f64) {
    rig.apply(&[PlateCommand {
        plate,
        command: AxisCommand::MoveTo {
            position_m: target_m,
            velocity_m_per_s: 0.002,
            acceleration_m_per_s2: 0.01,
        },
    }])
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let s = sample_until(rig, |s| {
        let a = s.axis(plate);
        a.state == AxisState::Idle && (a.position_m - target_m).abs() < 1e-6
    })
    .await;
    assert_eq!(s.axis(plate).velocity_m_per_s, 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_real_rig_runs_against_simulated_devices_over_tcp_with_both_drive_maps() {
    for (file, name) in [
        ("generic_positioning.toml", "generic_positioning"),
        ("compact_servo.toml", "compact_servo"),
    ] {
        let devices = devices(file);
        let (addr, _) = serve(&devices).await;
        let rig = valid_rig(&real_rig_toml(
            &tcp_link("sim", addr),
            ["sim"; 4],
            "sim",
            name,
            1000,
        ));
        let home = rig.home_positions_m();
        let (mut rig, _buses) = real_rig(rig, Clock::real()).await.unwrap();
        let s = rig.sample().await.unwrap();
        for (i, a) in s.axes.iter().enumerate() {
            assert!((a.position_m - home[i]).abs() < 1e-6, "{file}: {a:?}");
            assert_eq!(a.state, AxisState::Idle, "{file}: enabled at start: {a:?}");
        }
        // Both x plates inward by 5 mm: they get there, the sim drives agree.
        let (t0, t1) = (home[0] + 0.005, home[1] - 0.005);
        rig.apply(&[
            PlateCommand {
                plate: PlateId::XMinus,
                command: move_to(t0),
            },
            PlateCommand {
                plate: PlateId::XPlus,
                command: move_to(t1),
            },
        ])
        .await
        .unwrap_or_else(|e| panic!("{e}"));
        sample_until(&mut rig, |s| {
            [(0, t0), (1, t1)].iter().all(|&(i, t)| {
                s.axes[i].state == AxisState::Idle && (s.axes[i].position_m - t).abs() < 1e-6
            })
        })
        .await;
        assert!((devices.drive(PlateId::XPlus).position_m() - t1).abs() < 1e-6);
        // The load cells read the simulated powder through their calibrations: each reading
        // carries its calibration id and is the true load, off by the simulated amplifier's
        // drift (σ 0.5 N for the bridge cells) and noise.
        let s = rig.sample().await.unwrap();
        let desc = rig.description().clone();
        let locations = desc.load_cells.clone().map(|(_, loc)| loc);
        let truth = biax_sim::loads::PowderLoads::for_rig(&desc)
            .wrenches(devices.positions_m(), &locations);
        for id in LoadCellId::ALL {
            let r = s.load_cell(id);
            assert_eq!(r.calibration_id, desc.load_cell(id).0.calibration.id);
            let t = truth[id.index()];
            assert!(
                (r.wrench.normal_force_n - t.normal_force_n).abs() < 5.0,
                "{file}: {r:?} vs the true {t:?}"
            );
        }
        assert!(
            truth[1].normal_force_n > 1.0,
            "compacting loads lc2: {truth:?}"
        );
        // A bounded velocity command is a position move that ends where the run ends.
        let before = s.axis(PlateId::XMinus).position_m;
        let command = AxisCommand::Velocity {
            velocity_m_per_s: 0.001,
            duration_s: 0.3,
            acceleration_m_per_s2: 0.01,
        };
        rig.apply(&[PlateCommand {
            plate: PlateId::XMinus,
            command,
        }])
        .await
        .unwrap_or_else(|e| panic!("{e}"));
        let expected =
            biax_rig::motion::plan_command(0.0, before, 0.0, &command, 0.01).final_position_m();
        assert!(expected > before + 0.0002, "{before} → {expected}");
        sample_until(&mut rig, |s| {
            let a = s.axis(PlateId::XMinus);
            // Within a count of the coarser map (1 µm).
            a.state == AxisState::Idle && (a.position_m - expected).abs() < 1.5e-6
        })
        .await;
        // A drive fault shows in the samples; resetting the rig clears it at the drive.
        devices.drive(PlateId::YPlus).inject_fault(7);
        let s = rig.sample().await.unwrap();
        assert_eq!(s.axis(PlateId::YPlus).state, AxisState::Fault { code: 7 });
        rig.reset().await.unwrap_or_else(|e| panic!("{e}"));
        let s = rig.sample().await.unwrap();
        assert_eq!(s.axis(PlateId::YPlus).state, AxisState::Idle, "{file}");
    }
}

fn tcp_bus(addr: std::net::SocketAddr, timeout_ms: u64, retries: u32) -> Bus {
    let mut c = BusConfig::new(Link::Tcp(addr), timeout_ms);
    c.read_retries = retries;
    Bus::spawn(c)
}

fn axis(bus: &Bus, plate: PlateId, map: &str) -> ModbusAxis {
    let limits = Limits::from_rig(&ValidRig::braunschweig());
    ModbusAxis::new(
        plate,
        bus.device(plate.index() as u8 + 1),
        drive_map(map),
        limits.plates[plate.index()],
        Clock::real(),
        0,
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_fault_over_tcp_ends_in_its_error_kind() {
    let devices = devices("generic_positioning.toml");
    let (addr, faults) = serve(&devices).await;
    let bus = tcp_bus(addr, 300, 0);
    let mut x = axis(&bus, PlateId::XPlus, "generic_positioning.toml");
    x.enable(true).await.unwrap();
    assert_eq!(x.status().await.unwrap().state, AxisState::Idle);

    let only = |f: WireFaults| WireFaults { unit: Some(2), ..f };
    faults.set(only(WireFaults {
        exception: Some(4),
        ..WireFaults::default()
    }));
    let e = x.status().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::DeviceException, "{e}");
    assert_eq!(e.plate(), Some(PlateId::XPlus));
    assert!(e.message().contains("ServerDeviceFailure"), "{e}");
    // The link's health, as operators see it, says the same.
    let h = bus.stats().health(bus.link());
    assert!(h.connected && h.answered >= 2, "{h:?}");
    assert_eq!((h.exceptions, h.timeouts), (1, 0), "{h:?}");
    let f = h
        .last_failure
        .clone()
        .expect("the exception is the last failure");
    assert_eq!((f.kind, f.unit), ("device_exception", 2));
    assert!(f.message.contains("ServerDeviceFailure"), "{f:?}");
    assert!(h.recent_round_trip_us.is_some_and(|us| us > 0.0), "{h:?}");

    faults.set(only(WireFaults {
        delay_ms: 1500,
        remaining: Some(1),
        ..WireFaults::default()
    }));
    let e = x.status().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    let h = bus.stats().health(bus.link());
    assert_eq!(h.timeouts, 1, "{h:?}");
    assert_eq!(h.last_failure.map(|f| f.kind), Some("timeout"));

    faults.set(only(WireFaults {
        drop_replies: true,
        ..WireFaults::default()
    }));
    let e = x.status().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");

    faults.set(WireFaults {
        link_down: true,
        ..WireFaults::default()
    });
    let e = x.status().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
    let h = bus.stats().health(bus.link());
    assert!(!h.connected && h.disconnects >= 1, "{h:?}");
    assert_eq!(h.last_failure.map(|f| f.kind), Some("disconnected"));

    // Cleared: the bus reconnects (after its backoff) and the drive answers again.
    faults.clear();
    let mut ok = false;
    for _ in 0..200 {
        if x.status().await.is_ok() {
            ok = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(ok, "the bus never reconnected");
    assert!(bus.stats().health(bus.link()).connected);
    assert!(
        bus.stats()
            .reconnects
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 2
    );

    // A unit nobody serves: the gateway's exception over TCP.
    let e = bus.device(30).read_input(0, 1).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::DeviceException, "{e}");

    // A frozen encoder: the drive moves, the readback does not.
    devices.drive(PlateId::XPlus).freeze_position(true);
    let p0 = x.status().await.unwrap().position_m;
    x.command(AxisCommand::MoveTo {
        position_m: p0 - 0.005,
        velocity_m_per_s: 0.002,
        acceleration_m_per_s2: 0.01,
    })
    .await
    .unwrap();
    let mut saw_moving = false;
    for _ in 0..50 {
        let s = x.status().await.unwrap();
        assert_eq!(s.position_m, p0, "the frozen readback changed");
        saw_moving |= s.state == AxisState::Moving;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(saw_moving);
    devices.drive(PlateId::XPlus).freeze_position(false);

    // A drive fault: read back with its code, the drive refuses to move, a reset clears it.
    devices.drive(PlateId::XPlus).inject_fault(42);
    assert_eq!(
        x.status().await.unwrap().state,
        AxisState::Fault { code: 42 }
    );
    assert_eq!(x.fault_code().await.unwrap(), 42);
    x.reset_fault().await.unwrap();
    assert_eq!(x.status().await.unwrap().state, AxisState::Idle);
    assert_eq!(x.fault_code().await.unwrap(), 0);

    // An amplifier overload is a fault of the cell.
    let mut cell = biax_modbus::amplifier::ModbusLoadCell::new(
        LoadCellId::Lc2,
        bus.device(12),
        amplifier_map(),
        ValidRig::braunschweig()
            .load_cell(LoadCellId::Lc2)
            .0
            .calibration
            .clone(),
        Clock::real(),
    );
    use biax_rig::LoadCell;
    cell.read().await.unwrap();
    devices.set_overload(LoadCellId::Lc2, true);
    assert_eq!(cell.read().await.unwrap_err().kind(), ErrorKind::Fault);
}

/// A link nobody answers on: the first try finds it dead, the requests that come while the
/// bus waits to reconnect are refused without a try, and both the caller's error and the
/// link's last failure keep the cause, not "not connected".
#[tokio::test]
async fn a_dead_link_keeps_its_cause_while_requests_are_refused() {
    // A port that was free a moment ago: nothing listens on it.
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let bus = tcp_bus(addr, 300, 2);
    let e = bus.device(1).read_input(0, 1).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
    assert!(e.message().contains("cannot connect"), "{e}");
    // At once again: inside the backoff, so no try.
    let e = bus.device(2).read_input(0, 1).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
    let h = bus.stats().health(bus.link());
    assert!(!h.connected, "{h:?}");
    assert_eq!(h.disconnects, 1, "one connection attempt: {h:?}");
    // The first request's two retries and all three tries of the second.
    assert_eq!(h.refused, 5, "{h:?}");
    let f = h.last_failure.clone().expect("a failure");
    assert_eq!((f.kind, f.unit), ("disconnected", 1), "{f:?}");
    assert!(f.message.contains("cannot connect"), "{f:?}");
    assert_eq!(h.answered, 0);
    assert_eq!(h.recent_round_trip_us, None);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_write_whose_reply_is_lost_is_read_back_not_sent_again() {
    let devices = devices("generic_positioning.toml");
    let (addr, faults) = serve(&devices).await;
    let bus = tcp_bus(addr, 300, 2);
    let mut x = axis(&bus, PlateId::XPlus, "generic_positioning.toml");
    x.enable(true).await.unwrap();
    let p0 = x.status().await.unwrap().position_m;
    // The next request to x_plus (the setpoint write) is acted on, its answer lost.
    faults.set(WireFaults {
        unit: Some(2),
        remaining: Some(1),
        drop_replies: true,
        ..WireFaults::default()
    });
    let target = p0 - 0.002;
    x.command(AxisCommand::MoveTo {
        position_m: target,
        velocity_m_per_s: 0.002,
        acceleration_m_per_s2: 0.01,
    })
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(faults.get(), WireFaults::default(), "the fault was used");
    for _ in 0..1000 {
        let s = x.status().await.unwrap();
        if s.state == AxisState::Idle && (s.position_m - target).abs() < 1e-6 {
            return;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    panic!("x_plus never reached {target}");
}

/// A caller that gives up while its request still waits for the bus (here behind a slow read)
/// never has it sent: a write it no longer waits for must not move a plate after it thinks it
/// did not.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_whose_caller_gave_up_before_its_turn_is_never_sent() {
    let devices = devices("generic_positioning.toml");
    let (addr, faults) = serve(&devices).await;
    let bus = tcp_bus(addr, 2000, 0);
    let control = drive_map("generic_positioning.toml")
        .register("control_word")
        .unwrap()
        .address;
    // The first request to unit 1 is answered 300 ms late.
    faults.set(WireFaults {
        unit: Some(1),
        remaining: Some(1),
        delay_ms: 300,
        ..WireFaults::default()
    });
    let slow = {
        let d = bus.device(1);
        tokio::spawn(async move { d.read_holding(control, 1).await })
    };
    tokio::time::sleep(Duration::from_millis(50)).await;
    let x = bus.device(2);
    let gave_up = tokio::time::timeout(Duration::from_millis(20), x.write(control, &[1])).await;
    assert!(
        gave_up.is_err(),
        "the write behind a slow read finished: {gave_up:?}"
    );
    slow.await.unwrap().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        x.read_holding(control, 1).await.unwrap(),
        vec![0],
        "the control word was written after its caller gave up"
    );
    // The slow read and the read back: the write never went out.
    assert_eq!(
        bus.stats()
            .answered
            .load(std::sync::atomic::Ordering::Relaxed),
        2
    );
}

fn rtu_bus(path: &std::path::Path, timeout_ms: u64, retries: u32) -> Bus {
    let mut c = BusConfig::new(
        Link::Rtu(SerialSettings {
            path: path.to_path_buf(),
            baud: 115_200,
            parity: Parity::Even,
            stop_bits: 1,
        }),
        timeout_ms,
    );
    c.read_retries = retries;
    c.flush_quiet_ms = 3 * timeout_ms;
    Bus::spawn(c)
}

fn serve_on_pty(
    path: &std::path::Path,
    devices: &biax_modbus::sim_device::SimDevices,
) -> FaultHandle {
    let port = biax_modbus::bus::open_serial(&SerialSettings {
        path: path.to_path_buf(),
        baud: 115_200,
        parity: Parity::Even,
        stop_bits: 1,
    })
    .unwrap();
    let faults = FaultHandle::default();
    tokio::spawn(serve_rtu(port, devices.clone(), faults.clone()));
    faults
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_real_rig_runs_over_rtu_on_a_pty_pair() {
    let pty = PtyPair::new("rig");
    let devices = devices("compact_servo.toml");
    let _faults = serve_on_pty(&pty.b, &devices);
    let rig = valid_rig(&real_rig_toml(
        &serial_link("line", &pty.a),
        ["line"; 4],
        "line",
        "compact_servo",
        1000,
    ));
    let home = rig.home_positions_m();
    let (mut rig, _buses) = real_rig(rig, Clock::real())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let s = rig.sample().await.unwrap();
    assert!((s.axis(PlateId::YMinus).position_m - home[2]).abs() < 1e-6);
    move_and_check(&mut rig, PlateId::YMinus, home[2] + 0.004).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rtu_faults_and_a_late_reply_that_is_discarded() {
    let pty = PtyPair::new("faults");
    let devices = devices("generic_positioning.toml");
    let faults = serve_on_pty(&pty.b, &devices);
    let bus = rtu_bus(&pty.a, 200, 0);
    let x = bus.device(2);
    // Two holding registers with different contents and the same frame shape: target
    // position (2–3) and profile velocity (4–5).
    x.write(2, &[0x0001, 0x1111]).await.unwrap();
    x.write(4, &[0x0002, 0x2222]).await.unwrap();

    // The answer to the first read comes after the timeout ...
    faults.set(WireFaults {
        unit: Some(2),
        remaining: Some(1),
        delay_ms: 350,
        ..WireFaults::default()
    });
    let e = x.read_holding(2, 2).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    // ... and is thrown away: the next read gets its own answer.
    assert_eq!(x.read_holding(4, 2).await.unwrap(), vec![0x0002, 0x2222]);
    assert!(
        bus.stats()
            .flushed_bytes
            .load(std::sync::atomic::Ordering::Relaxed)
            > 0,
        "the late reply was never seen"
    );
    assert_eq!(x.read_holding(2, 2).await.unwrap(), vec![0x0001, 0x1111]);

    faults.set(WireFaults {
        corrupt_crc: true,
        ..WireFaults::default()
    });
    let e = x.read_holding(2, 2).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Garbled, "{e}");

    faults.set(WireFaults {
        exception: Some(2),
        ..WireFaults::default()
    });
    let e = x.read_holding(2, 2).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::DeviceException, "{e}");

    // A dead line (or a unit that is not there) is silence on RTU.
    faults.set(WireFaults {
        link_down: true,
        ..WireFaults::default()
    });
    let e = x.read_holding(2, 2).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    faults.clear();
    let e = bus.device(40).read_holding(0, 1).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_rtu_read_with_retries_rides_over_one_damaged_answer() {
    let pty = PtyPair::new("retry");
    let devices = devices("generic_positioning.toml");
    let faults = serve_on_pty(&pty.b, &devices);
    let x = rtu_bus(&pty.a, 200, 2).device(2);
    x.write(2, &[0x0001, 0x1111]).await.unwrap();
    faults.set(WireFaults {
        corrupt_crc: true,
        remaining: Some(1),
        ..WireFaults::default()
    });
    assert_eq!(x.read_holding(2, 2).await.unwrap(), vec![0x0001, 0x1111]);
    // The damaged answer counts as damaged, not as silence (tokio-modbus itself only timed out).
    let h = x.bus().stats().health(x.bus().link());
    assert_eq!((h.garbled, h.timeouts), (1, 0), "{h:?}");
    assert!(h.connected, "{h:?}");
    assert!(h.flushed_bytes > 0 || h.reconnects >= 1, "{h:?}");
}

fn stream_format() -> biax_modbus::amplifier_stream::StreamFormat {
    biax_modbus::amplifier_stream::StreamFormat::from_file(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../hardware/amplifiers/ascii_stream.toml"),
    )
    .unwrap()
}

/// The simulated amplifier of `cell` streaming lines on `path`; every `bad_every`-th line with
/// a damaged checksum (0: none).
fn stream_cell(
    path: &std::path::Path,
    devices: &biax_modbus::sim_device::SimDevices,
    cell: LoadCellId,
    bad_every: u64,
) -> tokio::task::JoinHandle<()> {
    use tokio::io::AsyncWriteExt;
    let mut port = biax_modbus::bus::open_serial(&SerialSettings {
        path: path.to_path_buf(),
        baud: 115_200,
        parity: Parity::None,
        stop_bits: 1,
    })
    .unwrap();
    let (devices, format) = (devices.clone(), stream_format());
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(2));
        for n in 1u64.. {
            tick.tick().await;
            let mut line = format.format_line(&devices.amplifier_raw(cell).unwrap());
            if bad_every > 0 && n % bad_every == 0 {
                // Damage the checksum's last digit.
                let at = line.len() - 3;
                let c = if &line[at..at + 1] == "0" { "1" } else { "0" };
                line.replace_range(at..at + 1, c);
            }
            if port.write_all(line.as_bytes()).await.is_err() {
                return;
            }
        }
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_streaming_amplifier_feeds_the_real_rig_and_bad_or_missing_lines_are_caught() {
    use biax_modbus::amplifier_stream::StreamLoadCell;
    use biax_rig::LoadCell;
    let devices = devices("generic_positioning.toml");
    let (addr, _) = serve(&devices).await;
    // lc2 streams ASCII lines on a pty; the other cells and the drives are on Modbus TCP.
    let pty = PtyPair::new("stream-rig");
    let _writer = stream_cell(&pty.b, &devices, LoadCellId::Lc2, 0);
    let toml = real_rig_toml(&tcp_link("sim", addr), ["sim"; 4], "sim", "generic_positioning", 1000)
        .replace(
            "[real.load_cells.lc2]\nlink = \"sim\"\nunit = 12\namplifier_map = \"generic_5ch\"\n",
            &format!(
                "[real.load_cells.lc2]\nstream_port = \"{}\"\nstream_baud = 115200\nstream_format = \"ascii_stream\"\n",
                pty.a.display()
            ),
        );
    assert!(toml.contains("stream_port"));
    let rig = valid_rig(&toml);
    let (mut rig, _) = real_rig(rig, Clock::real())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let s = sample_until(&mut rig, |_| true).await;
    let desc = rig.description().clone();
    let locations = desc.load_cells.clone().map(|(_, loc)| loc);
    let truth =
        biax_sim::loads::PowderLoads::for_rig(&desc).wrenches(devices.positions_m(), &locations);
    let r = s.load_cell(LoadCellId::Lc2);
    assert_eq!(
        r.calibration_id,
        desc.load_cell(LoadCellId::Lc2).0.calibration.id
    );
    assert!(
        (r.wrench.normal_force_n - truth[1].normal_force_n).abs() < 5.0,
        "{r:?}"
    );

    // A cell on its own stream: damaged lines are skipped and counted; a stream that stops
    // becomes a timeout, not a frozen reading.
    let pty = PtyPair::new("stream-cell");
    let writer = stream_cell(&pty.b, &devices, LoadCellId::Lc3, 3);
    let port = biax_modbus::bus::open_serial(&SerialSettings {
        path: pty.a.clone(),
        baud: 115_200,
        parity: Parity::None,
        stop_bits: 1,
    })
    .unwrap();
    let mut cell = StreamLoadCell::spawn(
        LoadCellId::Lc3,
        port,
        "test pty",
        stream_format(),
        desc.load_cell(LoadCellId::Lc3).0.calibration.clone(),
        Clock::real(),
    );
    let mut good = 0;
    for _ in 0..2000 {
        if cell.read().await.is_ok() {
            good += 1;
        }
        if good >= 10
            && cell
                .stats()
                .rejected
                .load(std::sync::atomic::Ordering::Relaxed)
                >= 3
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    assert!(good >= 10);
    assert!(
        cell.stats()
            .rejected
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 3
    );
    writer.abort();
    let mut kind = None;
    for _ in 0..2000 {
        if let Err(e) = cell.read().await {
            kind = Some(e.kind());
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    assert_eq!(kind, Some(ErrorKind::Timeout));
}

/// The Modbus face fronts the twin: the simulated amplifiers read a DEM slice; the real
/// backend compacts it over TCP and its LC2 reads the slice's growing reaction.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_real_rig_compacts_the_twin_behind_the_simulated_devices() {
    use biax_twin::{ThreadedTwin, TwinConfig, TwinPrecompaction, prepare_specimen, recipe_at};
    let devices = devices("generic_positioning.toml");
    let desc = ValidRig::braunschweig();
    let config = TwinConfig {
        disc_count: 300,
        ..TwinConfig::default()
    };
    let recipe = recipe_at(
        &desc,
        devices.positions_m(),
        1.94e-6,
        7800.0,
        Some(1.35),
        TwinPrecompaction::None,
    );
    let prepared = prepare_specimen(&config, &recipe).unwrap();
    devices.install_specimen(Box::new(ThreadedTwin::spawn(prepared.specimen).unwrap()));
    let (addr, _) = serve(&devices).await;
    let rig = valid_rig(&real_rig_toml(
        &tcp_link("sim", addr),
        ["sim"; 4],
        "sim",
        "generic_positioning",
        1000,
    ));
    let home = rig.home_positions_m();
    let (mut rig, _buses) = real_rig(rig, Clock::real()).await.unwrap();
    let before = rig
        .sample()
        .await
        .unwrap()
        .load_cell(LoadCellId::Lc2)
        .wrench;
    // x+ inward by 15 mm at 2 mm/s: the slice is compacted by 11.5 %.
    rig.apply(&[PlateCommand {
        plate: PlateId::XPlus,
        command: move_to(home[1] - 0.015),
    }])
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let s = sample_until(&mut rig, |s| {
        let a = s.axis(PlateId::XPlus);
        a.state == AxisState::Idle && (a.position_m - (home[1] - 0.015)).abs() < 1e-6
    })
    .await;
    let after = s.load_cell(LoadCellId::Lc2).wrench;
    assert!(
        after.normal_force_n > before.normal_force_n.abs() + 0.5,
        "LC2 before {before:?}, after {after:?}"
    );
    assert!(s.derived.stress_x_pa > 100.0, "{:?}", s.derived);
}
