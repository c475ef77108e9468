//! The simulated drives over a real Modbus TCP link on 127.0.0.1 (tokio-modbus client against
//! our tokio-modbus server): setpoints, a move, readbacks, and every exception class.

use std::time::Duration;

use biax_modbus::map::{DriveMap, decode, encode};
use biax_modbus::sim_device::SimDevices;
use biax_modbus::sim_server::serve_tcp;
use biax_rig::limits::Limits;
use biax_rig::{Clock, PlateId, ValidRig};
use tokio_modbus::prelude::*;

fn map(name: &str) -> DriveMap {
    DriveMap::from_file(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../hardware/drives")
            .join(name),
    )
    .unwrap()
}

async fn start(map: &DriveMap) -> (std::net::SocketAddr, SimDevices) {
    let rig = ValidRig::braunschweig();
    let limits = Limits::from_rig(&rig);
    let devices = SimDevices::new(map, limits.plates, &Clock::real(), rig.home_positions_m());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(serve_tcp(listener, devices.clone()));
    (addr, devices)
}

/// Every request with a timeout: tokio-modbus has none of its own.
async fn t<F: std::future::Future>(f: F) -> F::Output {
    tokio::time::timeout(Duration::from_secs(2), f)
        .await
        .expect("modbus request timed out")
}

#[tokio::test]
async fn a_move_over_modbus_tcp_with_readbacks_and_exceptions() {
    for name in ["generic_positioning.toml", "compact_servo.toml"] {
        let m = map(name);
        let (addr, devices) = start(&m).await;
        let mut ctx = t(tcp::connect_slave(addr, Slave(2))).await.unwrap(); // x_plus
        let order = m.drive.word_order;
        let reg = |role: &str| *m.register(role).unwrap();
        let read = async |ctx: &mut client::Context, role: &str| {
            let r = reg(role);
            let words = match r.table {
                biax_modbus::map::Table::Holding => {
                    t(ctx.read_holding_registers(r.address, r.value_type.width())).await
                }
                biax_modbus::map::Table::Input => {
                    t(ctx.read_input_registers(r.address, r.value_type.width())).await
                }
            }
            .unwrap()
            .unwrap();
            decode(&r, order, &words).unwrap()
        };
        let write = async |ctx: &mut client::Context, role: &str, v: f64| {
            let r = reg(role);
            t(ctx.write_multiple_registers(r.address, &encode(&r, order, v).unwrap()))
                .await
                .unwrap()
        };
        let bit =
            |section: &std::collections::BTreeMap<String, u8>, name: &str| 1u16 << section[name];
        let status = read(&mut ctx, "status_word").await as u16;
        assert_eq!(
            status & bit(&m.status_bits, "ready"),
            0,
            "{name}: not enabled yet"
        );
        assert!((read(&mut ctx, "actual_position").await - 0.065).abs() < 1e-6);
        write(&mut ctx, "profile_velocity", 0.002).await.unwrap();
        write(&mut ctx, "profile_acceleration", 0.01).await.unwrap();
        write(&mut ctx, "target_position", 0.060).await.unwrap();
        assert!(
            (read(&mut ctx, "target_position").await - 0.060).abs() < 1e-6,
            "{name}: setpoint reads back"
        );
        let enable = bit(&m.control_bits, "enable");
        let start = bit(&m.control_bits, "start_move");
        write(&mut ctx, "control_word", f64::from(enable | start))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let p = read(&mut ctx, "actual_position").await;
        assert!(
            p < 0.065 - 2e-4 && p > 0.060,
            "{name}: moving towards the target: {p}"
        );
        let status = read(&mut ctx, "status_word").await as u16;
        assert_ne!(
            status & bit(&m.status_bits, "moving"),
            0,
            "{name}: moving bit"
        );
        assert_ne!(
            status & bit(&m.status_bits, "ready"),
            0,
            "{name}: ready bit"
        );
        assert!((devices.drive(PlateId::XPlus).position_m() - p).abs() < 1e-3);
        // Exceptions: unmapped address, read-only register, bad setpoint, unknown unit.
        let unmapped = t(ctx.read_holding_registers(60_000, 1)).await.unwrap();
        assert_eq!(unmapped, Err(ExceptionCode::IllegalDataAddress), "{name}");
        let actual = reg("actual_position");
        if actual.table == biax_modbus::map::Table::Holding {
            let r = t(ctx.write_single_register(actual.address, 1))
                .await
                .unwrap();
            assert_eq!(r, Err(ExceptionCode::IllegalFunction), "{name}");
        }
        write(&mut ctx, "control_word", f64::from(enable))
            .await
            .unwrap();
        write(&mut ctx, "profile_velocity", 0.0).await.unwrap();
        let r = write(&mut ctx, "control_word", f64::from(enable | start)).await;
        assert_eq!(
            r,
            Err(ExceptionCode::IllegalDataValue),
            "{name}: zero speed refused"
        );
        let mut other = t(tcp::connect_slave(addr, Slave(9))).await.unwrap();
        let r = t(other.read_holding_registers(reg("control_word").address, 1))
            .await
            .unwrap();
        assert_eq!(r, Err(ExceptionCode::GatewayTargetDevice), "{name}");
    }
}
