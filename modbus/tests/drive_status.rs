//! A drive's status word and fault code are bit patterns, not quantities: the driver reads
//! them as the raw 16-bit words whatever type the map declares, so a ready bit in bit 15 and
//! fault codes from 0x8000 up come through (declared i16, they used to read as negative
//! numbers that saturated to 0: a ready drive read as disabled, fault 0x8001 as fault 0).

mod modbus_common;

use biax_modbus::bus::{Bus, BusConfig, Link};
use biax_modbus::drive::ModbusAxis;
use biax_modbus::map::DriveMap;
use biax_modbus::sim_device::SimDevices;
use biax_rig::limits::Limits;
use biax_rig::{Axis, AxisState, Clock, PlateId, ValidRig};
use modbus_common::*;

/// The compact servo's map (ready is bit 15) with its status word and fault code declared i16.
fn signed_word_map() -> DriveMap {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../hardware/drives/compact_servo.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let edited = text
        .replace(
            r#"status_word = { table = "holding", address = 100, type = "u16" }"#,
            r#"status_word = { table = "holding", address = 100, type = "i16" }"#,
        )
        .replace(
            r#"fault_code = { table = "holding", address = 101, type = "u16" }"#,
            r#"fault_code = { table = "holding", address = 101, type = "i16" }"#,
        );
    assert_eq!(edited.matches("type = \"i16\"").count(), 2, "fixture edit");
    DriveMap::from_toml(&edited, "compact_servo.toml, words declared i16").unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_words_and_fault_codes_declared_i16_keep_their_top_bit() {
    let map = signed_word_map();
    let rig = ValidRig::braunschweig();
    let devices = SimDevices::for_rig(&rig, &map, &amplifier_map(), &Clock::real());
    let (addr, _) = serve(&devices).await;
    let bus = Bus::spawn(BusConfig::new(Link::Tcp(addr), 2000));
    let limits = Limits::from_rig(&rig);
    let plate = PlateId::XPlus;
    let mut x = ModbusAxis::new(
        plate,
        bus.device(plate.index() as u8 + 1),
        map,
        limits.plates[plate.index()],
        Clock::real(),
        0,
    );
    x.enable(true).await.unwrap();
    // Ready is bit 15 of this drive's status word.
    assert_eq!(x.status().await.unwrap().state, AxisState::Idle);
    devices.drive(plate).inject_fault(0x8001);
    assert_eq!(
        x.status().await.unwrap().state,
        AxisState::Fault { code: 0x8001 }
    );
    assert_eq!(x.fault_code().await.unwrap(), 0x8001);
}
