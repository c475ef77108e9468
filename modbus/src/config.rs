//! The `[real]` section of a rig description: how the real backend reaches its devices.
//!
//! ```toml
//! [real]
//! poll_interval_ms = 0          # reuse a drive readback younger than this (0: always read)
//! [real.links.drives]           # a named line or link
//! tcp = "127.0.0.1:5020"        # Modbus TCP, or:
//! busy_poll_us = 0              # TCP: spin up to this long for each answer (0: park at once)
//! # serial = "/dev/ttyUSB0"; baud = 115200; parity = "even"; stop_bits = 1
//! [real.plates.x_minus]
//! link = "drives"
//! unit = 1
//! drive_map = "generic_positioning"   # a shipped map, or a path to a map file
//! [real.load_cells.lc1]
//! link = "drives"
//! unit = 11
//! amplifier_map = "generic_5ch"       # a shipped map, or a path to a map file
//! [real.load_cells.lc2]               # or an amplifier streaming ASCII lines:
//! stream_port = "/dev/ttyUSB1"
//! stream_baud = 115200
//! stream_format = "ascii_stream"      # a shipped format, or a path to a format file
//! ```
//! Every plate and load cell needs an entry; every problem is reported with its dotted key.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::amplifier::AmplifierMap;
use crate::amplifier_stream::StreamFormat;
use crate::bus::{BusConfig, Parity, SerialSettings};
use crate::map::DriveMap;
use biax_rig::description::{Backend, DescriptionError, Problem, RigDescription, ValidRig};
use biax_rig::section::BackendSection;

mod resolve;

/// Drive maps shipped with biax, by name.
pub const SHIPPED_DRIVE_MAPS: [(&str, &str); 2] = [
    (
        "generic_positioning",
        include_str!("../../hardware/drives/generic_positioning.toml"),
    ),
    (
        "compact_servo",
        include_str!("../../hardware/drives/compact_servo.toml"),
    ),
];

/// Amplifier maps shipped with biax, by name.
pub const SHIPPED_AMPLIFIER_MAPS: [(&str, &str); 1] = [(
    "generic_5ch",
    include_str!("../../hardware/amplifiers/generic_5ch.toml"),
)];

/// Amplifier stream formats shipped with biax, by name.
pub const SHIPPED_STREAM_FORMATS: [(&str, &str); 1] = [(
    "ascii_stream",
    include_str!("../../hardware/amplifiers/ascii_stream.toml"),
)];

/// The `[real]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealConfig {
    /// A drive readback younger than this is reused (ms; 0 reads on every sample).
    #[serde(default)]
    pub poll_interval_ms: u64,
    /// Reads that get no answer are sent again this many times.
    #[serde(default = "default_read_retries")]
    pub read_retries: u32,
    /// Overrides the maps' request timeouts (ms).
    #[serde(default)]
    pub timeout_ms: Option<u64>,
    /// Lines and links by name.
    pub links: BTreeMap<String, LinkConfig>,
    /// Drives by plate key.
    pub plates: BTreeMap<String, DeviceConfig>,
    /// Amplifiers by load-cell key.
    pub load_cells: BTreeMap<String, CellConfig>,
}

fn default_read_retries() -> u32 {
    2
}

/// One line or link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// Modbus TCP server address (`host:port`, numeric).
    #[serde(default)]
    pub tcp: Option<String>,
    /// Serial port for Modbus RTU.
    #[serde(default)]
    pub serial: Option<PathBuf>,
    /// Baud rate (RTU).
    #[serde(default)]
    pub baud: Option<u32>,
    /// Parity (RTU; default even, as the Modbus specification asks).
    #[serde(default)]
    pub parity: Option<Parity>,
    /// Stop bits (RTU; default 1).
    #[serde(default)]
    pub stop_bits: Option<u8>,
    /// TCP: spin on the socket for up to this long (µs, 0–10000) for each answer before
    /// parking; burns a CPU core for up to that long per request. Default 0 (off). See
    /// [`BusConfig::busy_poll_us`]. Signed here so a negative value is reported by its key.
    #[serde(default)]
    pub busy_poll_us: Option<i64>,
}

/// The longest busy-poll budget a link may have (µs).
pub const MAX_BUSY_POLL_US: i64 = 10_000;

/// One drive: where it is and how it is laid out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceConfig {
    /// The link's name in `real.links`.
    pub link: String,
    /// Modbus unit id (1–247).
    pub unit: u8,
    /// A shipped drive map name or a map file.
    #[serde(default)]
    pub drive_map: Option<String>,
    /// Not for drives (said, so a misplaced key is reported by name).
    #[serde(default)]
    pub amplifier_map: Option<String>,
}

/// A load cell's amplifier: on a Modbus link (`link`, `unit`, `amplifier_map`), or streaming
/// ASCII lines on a serial port of its own (`stream_port`, `stream_baud`, `stream_format`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellConfig {
    /// Modbus: the link's name in `real.links`.
    #[serde(default)]
    pub link: Option<String>,
    /// Modbus: unit id (1–247).
    #[serde(default)]
    pub unit: Option<u8>,
    /// Modbus: a shipped amplifier map name or a map file.
    #[serde(default)]
    pub amplifier_map: Option<String>,
    /// Streaming: the serial port.
    #[serde(default)]
    pub stream_port: Option<PathBuf>,
    /// Streaming: baud rate (default 115200).
    #[serde(default)]
    pub stream_baud: Option<u32>,
    /// Streaming: a shipped format name or a format file.
    #[serde(default)]
    pub stream_format: Option<String>,
}

/// A load cell's amplifier, resolved.
#[derive(Debug, Clone)]
pub enum ResolvedCell {
    /// On a Modbus link.
    Modbus(Resolved<AmplifierMap>),
    /// Streaming lines on a serial port.
    Stream {
        /// The port (8N1).
        port: SerialSettings,
        /// The line format.
        format: StreamFormat,
    },
}

/// A device resolved: its link's name, unit and map.
#[derive(Debug, Clone)]
pub struct Resolved<M> {
    /// Name of the link in `real.links`.
    pub link: String,
    /// Unit id.
    pub unit: u8,
    /// The map.
    pub map: M,
}

/// The `[real]` section with every map loaded and every link parsed.
#[derive(Debug, Clone)]
pub struct ResolvedReal {
    /// Links by name.
    pub links: BTreeMap<String, BusConfig>,
    /// Drives in [`PlateId::ALL`] order.
    pub plates: [Resolved<DriveMap>; 4],
    /// Amplifiers in [`LoadCellId::ALL`] order.
    pub load_cells: [ResolvedCell; 3],
    /// See [`RealConfig::poll_interval_ms`].
    pub poll_interval_ms: u64,
}

/// `[real]` is the real backend's own section of a rig description.
impl BackendSection for RealConfig {
    const KEY: &'static str = "real";

    fn problems(&self, _rig: &RigDescription) -> Vec<Problem> {
        self.resolve().err().unwrap_or_default()
    }

    fn missing(rig: &RigDescription) -> Vec<Problem> {
        if rig.rig.backend == Backend::Real {
            vec![Problem {
                key: "real".into(),
                message: "is missing: rig.backend = \"real\" needs a [real] section with the links, drives and amplifiers".into(),
            }]
        } else {
            Vec::new()
        }
    }
}

impl RealConfig {
    /// The `[real]` section of `rig`, parsed and checked; `None` if the file has none.
    pub fn of(rig: &ValidRig) -> Result<Option<RealConfig>, DescriptionError> {
        rig.section::<RealConfig>()
    }
}

#[cfg(test)]
mod tests {
    use biax_rig::description::{BRAUNSCHWEIG_TOML, ValidRig};
    use biax_rig::section::check;

    use super::RealConfig;

    const EXAMPLE: &str = include_str!("../../hardware/examples/real-sim-devices.toml");

    fn problems(text: &str) -> String {
        ValidRig::from_toml_with(text, "test.toml", &[check::<RealConfig>])
            .map(|_| String::new())
            .unwrap_or_else(|e| e.to_string())
    }

    #[test]
    fn the_shipped_example_is_valid_and_resolves() {
        let rig =
            ValidRig::from_toml(EXAMPLE, "real-sim-devices.toml").unwrap_or_else(|e| panic!("{e}"));
        let real = RealConfig::of(&rig).unwrap().unwrap().resolve().unwrap();
        assert_eq!(real.links.len(), 1);
        assert_eq!(real.plates[3].unit, 4);
        assert!(matches!(&real.load_cells[0], super::ResolvedCell::Modbus(c) if c.unit == 11));
        // The slowest map on the link sets its timeout: both are 50 ms.
        assert_eq!(real.links["sim"].timeout_ms, 50);
    }

    #[test]
    fn busy_poll_us_reaches_the_bus_config_and_bad_values_name_the_key() {
        let rig = |text: &str| {
            RealConfig::of(
                &ValidRig::from_toml(text, "test.toml").unwrap_or_else(|e| panic!("{e}")),
            )
            .unwrap()
            .unwrap()
            .resolve()
            .unwrap()
        };
        // Off unless asked for.
        assert_eq!(rig(EXAMPLE).links["sim"].busy_poll_us, 0);
        let with = |v: &str| {
            EXAMPLE.replace(
                "tcp = \"127.0.0.1:5020\"",
                &format!("tcp = \"127.0.0.1:5020\"\nbusy_poll_us = {v}"),
            )
        };
        assert_eq!(rig(&with("200")).links["sim"].busy_poll_us, 200);
        assert_eq!(rig(&with("0")).links["sim"].busy_poll_us, 0);
        assert_eq!(rig(&with("10000")).links["sim"].busy_poll_us, 10_000);
        let e = problems(&with("10001"));
        assert!(
            e.contains("real.links.sim.busy_poll_us = 10001 must be 0–10000 µs"),
            "{e}"
        );
        let e = problems(&with("-5"));
        assert!(
            e.contains("real.links.sim.busy_poll_us = -5 must be 0–10000 µs"),
            "{e}"
        );
        // Not a number: the parser's own message, with the key's line.
        let e = problems(&with("\"fast\""));
        let line = 2 + EXAMPLE
            .lines()
            .position(|l| l.starts_with("tcp = "))
            .unwrap();
        assert!(
            e.contains(&format!("(line {line}) invalid type: string \"fast\"")),
            "{e}"
        );
        // Serial lines are not busy-polled.
        let e = problems(&EXAMPLE.replace(
            "tcp = \"127.0.0.1:5020\"",
            "serial = \"/dev/ttyUSB0\"\nbaud = 115200\nbusy_poll_us = 100",
        ));
        assert!(
            e.contains("real.links.sim.busy_poll_us is for tcp links only"),
            "{e}"
        );
        // A misspelt key is still refused.
        let e = problems(&EXAMPLE.replace(
            "tcp = \"127.0.0.1:5020\"",
            "tcp = \"127.0.0.1:5020\"\nbusy_poll = 100",
        ));
        assert!(e.contains("unknown field `busy_poll`"), "{e}");
    }

    #[test]
    fn bad_values_are_reported_with_their_dotted_keys() {
        let e = problems(&EXAMPLE.replace("tcp = \"127.0.0.1:5020\"", "tcp = \"localhost\""));
        assert!(
            e.contains("real.links.sim.tcp = \"localhost\" is not an address"),
            "{e}"
        );
        let e = problems(&EXAMPLE.replacen("unit = 2\n", "unit = 0\n", 1));
        assert!(
            e.contains("real.plates.x_plus.unit = 0 must be a unit id 1–247"),
            "{e}"
        );
        let e = problems(&EXAMPLE.replacen("unit = 2\n", "unit = 1\n", 1));
        assert!(
            e.contains("real.plates.x_plus.unit = 1 on link sim is also real.plates.x_minus"),
            "{e}"
        );
        let e =
            problems(&EXAMPLE.replacen("link = \"sim\"\nunit = 3", "link = \"bus9\"\nunit = 3", 1));
        assert!(
            e.contains("real.plates.y_minus.link = \"bus9\" is not a link in real.links"),
            "{e}"
        );
        let e = problems(&EXAMPLE.replacen(
            "drive_map = \"generic_positioning\"",
            "drive_map = \"turbo\"",
            1,
        ));
        assert!(
            e.contains("real.plates.x_minus.drive_map `turbo` is neither a shipped map"),
            "{e}"
        );
        let e = problems(&EXAMPLE.replacen(
            "drive_map = \"generic_positioning\"",
            "drive_map = \"/nonexistent/map.toml\"",
            1,
        ));
        assert!(
            e.contains("real.plates.x_minus.drive_map") && e.contains("/nonexistent/map.toml"),
            "{e}"
        );
        let e = problems(&EXAMPLE.replace(
            "tcp = \"127.0.0.1:5020\"",
            "serial = \"/dev/ttyUSB0\"\nbaud = 12\nstop_bits = 3",
        ));
        assert!(
            e.contains("real.links.sim.baud = 12 must be given, 300–4000000 bit/s"),
            "{e}"
        );
        assert!(
            e.contains("real.links.sim.stop_bits = 3 must be 1 or 2"),
            "{e}"
        );
        let e = problems(&EXAMPLE.replace(
            "tcp = \"127.0.0.1:5020\"",
            "tcp = \"127.0.0.1:5020\"\nserial = \"/dev/ttyS0\"",
        ));
        assert!(
            e.contains("real.links.sim needs exactly one of tcp or serial"),
            "{e}"
        );
        let cut = EXAMPLE.find("[real.load_cells.lc3]").unwrap();
        let e = problems(&EXAMPLE[..cut]);
        assert!(e.contains("real.load_cells.lc3 is missing"), "{e}");
        let e = problems(&EXAMPLE.replace("[real.plates.y_plus]", "[real.plates.z_top]"));
        assert!(e.contains("real.plates.z_top is not a plate"), "{e}");
        assert!(e.contains("real.plates.y_plus is missing"), "{e}");
        let e = problems(&EXAMPLE.replacen(
            "amplifier_map = \"generic_5ch\"",
            "amplifier_map = \"generic_5ch\"\nstream_port = \"/dev/ttyUSB1\"",
            1,
        ));
        assert!(
            e.contains("real.load_cells.lc1 needs either link, unit and amplifier_map"),
            "{e}"
        );
        let e = problems(&EXAMPLE.replacen(
            "link = \"sim\"\nunit = 11\namplifier_map = \"generic_5ch\"",
            "stream_port = \"/dev/ttyUSB1\"\nstream_format = \"morse\"",
            1,
        ));
        assert!(
            e.contains("real.load_cells.lc1.stream_format `morse` is neither a shipped map"),
            "{e}"
        );
        // The real backend without the section.
        let e =
            problems(&BRAUNSCHWEIG_TOML.replace("backend = \"kinematic\"", "backend = \"real\""));
        assert!(
            e.contains("real is missing: rig.backend = \"real\" needs a [real] section"),
            "{e}"
        );
    }
}
