//! Our drive driver against pymodbus 3.16.1 (a Modbus server nobody here wrote, installed by
//! scripts/test-all), started with a register layout generated from our map files: readbacks
//! decode, writes land where the map says, exceptions and timeouts end in their error kinds;
//! over TCP and over RTU on a socat pty pair.

mod modbus_common;

use biax_modbus::bus::{Bus, BusConfig, Link, Parity, SerialSettings};
use biax_modbus::drive::ModbusAxis;
use biax_modbus::map::{DriveMap, decode};
use biax_rig::limits::Limits;
use biax_rig::{Axis, AxisCommand, AxisState, Clock, ErrorKind, PlateId, ValidRig};
use modbus_common::*;

fn x_plus(bus: &Bus, map: &DriveMap) -> ModbusAxis {
    let limits = Limits::from_rig(&ValidRig::braunschweig());
    ModbusAxis::new(
        PlateId::XPlus,
        bus.device(2),
        map.clone(),
        limits.plates[1],
        Clock::real(),
        0,
    )
}

/// Readbacks decode, a move writes the map's registers, the control word gets a rising start.
async fn round_trips(bus: &Bus, map: &DriveMap) {
    let mut axis = x_plus(bus, map);
    // pymodbus may still be opening its socket or port after "ready": retry the first read
    // (bounded).
    let mut first = None;
    for _ in 0..100 {
        match axis.status().await {
            Ok(s) => {
                first = Some(s);
                break;
            }
            Err(e) if matches!(e.kind(), ErrorKind::Disconnected | ErrorKind::Timeout) => {
                tokio::time::sleep(std::time::Duration::from_millis(50)).await
            }
            Err(e) => panic!("{e}"),
        }
    }
    let s = first.expect("pymodbus never answered");
    let pos_scale = map.register("actual_position").unwrap().scale.unwrap();
    assert!((s.position_m - POSITION_M).abs() <= pos_scale, "{s:?}");
    assert!(
        (s.velocity_m_per_s - VELOCITY_M_PER_S).abs() <= 1e-6,
        "{s:?}"
    );
    assert_eq!(s.state, AxisState::Idle);

    axis.enable(true).await.unwrap();
    let (target, speed, accel) = (0.0234, 0.0015, 0.008);
    axis.command(AxisCommand::MoveTo {
        position_m: target,
        velocity_m_per_s: speed,
        acceleration_m_per_s2: accel,
    })
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let device = bus.device(2);
    for (role, value) in [
        ("target_position", target),
        ("profile_velocity", speed),
        ("profile_acceleration", accel),
    ] {
        let reg = map.register(role).unwrap();
        let words = device
            .read_holding(reg.address, reg.value_type.width())
            .await
            .unwrap();
        let back = decode(reg, map.drive.word_order, &words).unwrap();
        assert!(
            (back - value).abs() <= reg.scale.unwrap(),
            "{role}: {back} vs {value}"
        );
    }
    let cw = map.register("control_word").unwrap();
    let control = device.read_holding(cw.address, 1).await.unwrap()[0];
    let bit = |n: &str| 1u16 << map.control_bits[n];
    assert_eq!(control, bit("enable") | bit("start_move"), "{control:#b}");
    axis.command(AxisCommand::Stop).await.unwrap();
    let control = device.read_holding(cw.address, 1).await.unwrap()[0];
    assert_eq!(control, bit("enable") | bit("stop"), "{control:#b}");

    // Exceptions: an address pymodbus does not have; a unit it does not serve.
    let e = device.read_holding(500, 2).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::DeviceException, "{e}");
    assert!(e.message().contains("IllegalDataAddress"), "{e}");
    let e = bus.device(9).read_holding(0, 1).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::DeviceException, "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_drive_driver_against_pymodbus_over_tcp() {
    for file in ["generic_positioning.toml", "compact_servo.toml"] {
        let map = drive_map(file);
        let port = free_port();
        let server = Pymodbus::start(&map, &["--tcp".into(), port.to_string()]);
        let addr = format!("127.0.0.1:{port}").parse().unwrap();
        let mut config = BusConfig::new(Link::Tcp(addr), 1000);
        config.read_retries = 0;
        let bus = Bus::spawn(config);
        round_trips(&bus, &map).await;

        // A server that stops answering (paused): the read times out; resumed, the bus
        // reconnects and reads again.
        server.pause(true);
        let e = bus.device(2).read_holding(0, 1).await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        server.pause(false);
        let mut ok = false;
        for _ in 0..100 {
            if x_plus(&bus, &map).status().await.is_ok() {
                ok = true;
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        assert!(ok, "{file}: no answer after pymodbus resumed");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_drive_driver_against_pymodbus_over_rtu() {
    let map = drive_map("generic_positioning.toml");
    let pty = PtyPair::new("pymodbus");
    let server = Pymodbus::start(&map, &["--serial".into(), pty.b.display().to_string()]);
    let mut config = BusConfig::new(
        Link::Rtu(SerialSettings {
            path: pty.a.clone(),
            baud: 115_200,
            parity: Parity::Even,
            stop_bits: 1,
        }),
        1000,
    );
    config.read_retries = 0;
    let bus = Bus::spawn(config);
    round_trips(&bus, &map).await;
    // Paused, pymodbus answers the target-position read late (when resumed); the bus flushes
    // that answer, so the profile-velocity read of the same shape gets its own.
    let tp = map.register("target_position").unwrap();
    let pv = map.register("profile_velocity").unwrap();
    server.pause(true);
    let e = bus.device(2).read_holding(tp.address, 2).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    server.pause(false);
    let words = bus.device(2).read_holding(pv.address, 2).await.unwrap();
    let v = decode(pv, map.drive.word_order, &words).unwrap();
    assert!(
        (v - 0.0015).abs() <= pv.scale.unwrap(),
        "got {v}: the late target answer?"
    );
}
