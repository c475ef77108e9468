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
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::amplifier_stream::StreamFormat;
use crate::description::{Backend, Problem};
use crate::modbus::amplifier::AmplifierMap;
use crate::modbus::bus::{BusConfig, Link, Parity, SerialSettings};
use crate::modbus::map::DriveMap;
use crate::types::{LoadCellId, PlateId};

/// Drive maps shipped with biax, by name.
pub const SHIPPED_DRIVE_MAPS: [(&str, &str); 2] = [
    (
        "generic_positioning",
        include_str!("../drives/generic_positioning.toml"),
    ),
    (
        "compact_servo",
        include_str!("../drives/compact_servo.toml"),
    ),
];

/// Amplifier maps shipped with biax, by name.
pub const SHIPPED_AMPLIFIER_MAPS: [(&str, &str); 1] = [(
    "generic_5ch",
    include_str!("../amplifiers/generic_5ch.toml"),
)];

/// Amplifier stream formats shipped with biax, by name.
pub const SHIPPED_STREAM_FORMATS: [(&str, &str); 1] = [(
    "ascii_stream",
    include_str!("../amplifiers/ascii_stream.toml"),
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

fn load_map<M>(
    spec: &str,
    shipped: &[(&str, &str)],
    parse_text: impl Fn(&str, &str) -> Result<M, String>,
    parse_file: impl Fn(&Path) -> Result<M, String>,
) -> Result<M, String> {
    match shipped.iter().find(|(n, _)| *n == spec) {
        Some((name, text)) => parse_text(text, &format!("{name} (built in)")),
        None if spec.ends_with(".toml") || spec.contains('/') => parse_file(Path::new(spec)),
        None => Err(format!(
            "`{spec}` is neither a shipped map ({}) nor a .toml file",
            shipped
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        )),
    }
}

impl RealConfig {
    /// Load every map and parse every link; all problems, with their dotted keys.
    pub fn resolve(&self) -> Result<ResolvedReal, Vec<Problem>> {
        let mut problems = Vec::new();
        let mut bad = |key: String, message: String| problems.push(Problem { key, message });
        let mut links = BTreeMap::new();
        let mut busy_poll_us = BTreeMap::new();
        for (name, l) in &self.links {
            let key = format!("real.links.{name}");
            if let Some(us) = l.busy_poll_us {
                if l.serial.is_some() {
                    bad(
                        format!("{key}.busy_poll_us"),
                        "is for tcp links only".into(),
                    );
                } else if !(0..=MAX_BUSY_POLL_US).contains(&us) {
                    bad(
                        format!("{key}.busy_poll_us"),
                        format!("= {us} must be 0–{MAX_BUSY_POLL_US} µs"),
                    );
                } else {
                    busy_poll_us.insert(name.clone(), us as u64);
                }
            }
            let link = match (&l.tcp, &l.serial) {
                (Some(addr), None) => {
                    if l.baud.is_some() || l.parity.is_some() || l.stop_bits.is_some() {
                        bad(
                            key.clone(),
                            "baud, parity and stop_bits are for serial links only".into(),
                        );
                    }
                    match addr.parse::<SocketAddr>() {
                        Ok(a) => Some(Link::Tcp(a)),
                        Err(e) => {
                            bad(
                                format!("{key}.tcp"),
                                format!("= {addr:?} is not an address ip:port ({e})"),
                            );
                            None
                        }
                    }
                }
                (None, Some(path)) => {
                    let baud = l.baud.unwrap_or(0);
                    if !(300..=4_000_000).contains(&baud) {
                        bad(
                            format!("{key}.baud"),
                            format!("= {baud} must be given, 300–4000000 bit/s"),
                        );
                    }
                    let stop_bits = l.stop_bits.unwrap_or(1);
                    if !(1..=2).contains(&stop_bits) {
                        bad(
                            format!("{key}.stop_bits"),
                            format!("= {stop_bits} must be 1 or 2"),
                        );
                    }
                    Some(Link::Rtu(SerialSettings {
                        path: path.clone(),
                        baud,
                        parity: l.parity.unwrap_or(Parity::Even),
                        stop_bits,
                    }))
                }
                _ => {
                    bad(key, "needs exactly one of tcp or serial".into());
                    None
                }
            };
            if let Some(link) = link {
                links.insert(name.clone(), link);
            }
        }
        if let Some(t) = self.timeout_ms
            && !(1..=10_000).contains(&t)
        {
            bad(
                "real.timeout_ms".into(),
                format!("= {t} must be 1–10000 ms"),
            );
        }
        // The slowest device on a link sets its timeout.
        let mut timeout_ms: BTreeMap<String, u64> = BTreeMap::new();
        let device =
            |bad: &mut dyn FnMut(String, String), k: &str, link: &str, unit: u8| -> (String, u8) {
                if !self.links.contains_key(link) {
                    bad(
                        format!("{k}.link"),
                        format!("= {link:?} is not a link in real.links"),
                    );
                }
                if !(1..=247).contains(&unit) {
                    bad(
                        format!("{k}.unit"),
                        format!("= {unit} must be a unit id 1–247"),
                    );
                }
                (link.to_string(), unit)
            };
        let mut seen: BTreeMap<(String, u8), String> = BTreeMap::new();
        let mut plates = Vec::new();
        for plate in PlateId::ALL {
            let k = format!("real.plates.{}", plate.key());
            let Some(d) = self.plates.get(plate.key()) else {
                bad(k, "is missing".into());
                continue;
            };
            let (link, unit) = device(&mut bad, &k, &d.link, d.unit);
            if let Some(other) = seen.insert((link.clone(), unit), k.clone()) {
                bad(
                    format!("{k}.unit"),
                    format!("= {unit} on link {link} is also {other}"),
                );
            }
            if d.amplifier_map.is_some() {
                bad(format!("{k}.amplifier_map"), "is for load cells".into());
            }
            let Some(spec) = d.drive_map.clone() else {
                bad(format!("{k}.drive_map"), "is missing".into());
                continue;
            };
            match load_map(
                &spec,
                &SHIPPED_DRIVE_MAPS,
                |t, n| DriveMap::from_toml(t, n).map_err(|e| e.to_string()),
                |p| DriveMap::from_file(p).map_err(|e| e.to_string()),
            ) {
                Ok(map) => {
                    let t = (map.drive.timeout_s * 1000.0).ceil() as u64;
                    let e = timeout_ms.entry(link.clone()).or_default();
                    *e = (*e).max(t);
                    plates.push(Resolved { link, unit, map });
                }
                Err(e) => bad(format!("{k}.drive_map"), e),
            }
        }
        let mut cells = Vec::new();
        for cell in LoadCellId::ALL {
            let k = format!("real.load_cells.{}", cell.key());
            let Some(d) = self.load_cells.get(cell.key()) else {
                bad(k, "is missing".into());
                continue;
            };
            let modbus = d.link.is_some() || d.unit.is_some() || d.amplifier_map.is_some();
            let stream =
                d.stream_port.is_some() || d.stream_baud.is_some() || d.stream_format.is_some();
            if modbus == stream {
                bad(
                    k,
                    "needs either link, unit and amplifier_map (Modbus) or stream_port and stream_format (a streaming amplifier)".into(),
                );
                continue;
            }
            if stream {
                let baud = d.stream_baud.unwrap_or(115_200);
                if !(300..=4_000_000).contains(&baud) {
                    bad(
                        format!("{k}.stream_baud"),
                        format!("= {baud} must be 300–4000000 bit/s"),
                    );
                }
                let (Some(path), Some(spec)) = (&d.stream_port, &d.stream_format) else {
                    bad(k, "needs stream_port and stream_format".into());
                    continue;
                };
                match load_map(
                    spec,
                    &SHIPPED_STREAM_FORMATS,
                    |t, n| StreamFormat::from_toml(t, n).map_err(|e| e.to_string()),
                    |p| StreamFormat::from_file(p).map_err(|e| e.to_string()),
                ) {
                    Ok(format) => cells.push(ResolvedCell::Stream {
                        port: SerialSettings {
                            path: path.clone(),
                            baud,
                            parity: Parity::None,
                            stop_bits: 1,
                        },
                        format,
                    }),
                    Err(e) => bad(format!("{k}.stream_format"), e),
                }
                continue;
            }
            let (Some(link), Some(unit), Some(spec)) = (&d.link, d.unit, &d.amplifier_map) else {
                bad(k, "needs link, unit and amplifier_map".into());
                continue;
            };
            let (link, unit) = device(&mut bad, &k, link, unit);
            if let Some(other) = seen.insert((link.clone(), unit), k.clone()) {
                bad(
                    format!("{k}.unit"),
                    format!("= {unit} on link {link} is also {other}"),
                );
            }
            match load_map(
                spec,
                &SHIPPED_AMPLIFIER_MAPS,
                |t, n| AmplifierMap::from_toml(t, n).map_err(|e| e.to_string()),
                |p| AmplifierMap::from_file(p).map_err(|e| e.to_string()),
            ) {
                Ok(map) => {
                    let t = (map.amplifier.timeout_s * 1000.0).ceil() as u64;
                    let e = timeout_ms.entry(link.clone()).or_default();
                    *e = (*e).max(t);
                    cells.push(ResolvedCell::Modbus(Resolved { link, unit, map }));
                }
                Err(e) => bad(format!("{k}.amplifier_map"), e),
            }
        }
        for key in self.plates.keys() {
            if key.parse::<PlateId>().is_err() {
                bad(
                    format!("real.plates.{key}"),
                    "is not a plate (x_minus, x_plus, y_minus, y_plus)".into(),
                );
            }
        }
        for key in self.load_cells.keys() {
            if !LoadCellId::ALL.iter().any(|c| c.key() == key) {
                bad(
                    format!("real.load_cells.{key}"),
                    "is not a load cell (lc1, lc2, lc3)".into(),
                );
            }
        }
        for name in self.links.keys() {
            if !timeout_ms.contains_key(name) && links.contains_key(name) {
                bad(format!("real.links.{name}"), "is used by no device".into());
            }
        }
        let (Ok(plates), Ok(load_cells)) = (<[_; 4]>::try_from(plates), <[_; 3]>::try_from(cells))
        else {
            return Err(problems);
        };
        if !problems.is_empty() {
            return Err(problems);
        }
        let links = links
            .into_iter()
            .map(|(name, link)| {
                let t = self
                    .timeout_ms
                    .unwrap_or_else(|| timeout_ms.get(&name).copied().unwrap_or(100));
                let mut config = BusConfig::new(link, t);
                config.read_retries = self.read_retries;
                config.busy_poll_us = busy_poll_us.get(&name).copied().unwrap_or(0);
                (name, config)
            })
            .collect();
        Ok(ResolvedReal {
            links,
            plates,
            load_cells,
            poll_interval_ms: self.poll_interval_ms,
        })
    }
}

/// The problems of a description's `[real]` section, for the description's own validation.
pub fn problems(real: Option<&RealConfig>, backend: Backend) -> Vec<Problem> {
    match real {
        None if backend == Backend::Real => vec![Problem {
            key: "real".into(),
            message: "is missing: rig.backend = \"real\" needs a [real] section with the links, drives and amplifiers".into(),
        }],
        None => Vec::new(),
        Some(r) => r.resolve().err().unwrap_or_default(),
    }
}

#[cfg(test)]
mod tests {
    use crate::description::{BRAUNSCHWEIG_TOML, ValidRig};

    const EXAMPLE: &str = include_str!("../examples/real-sim-devices.toml");

    fn problems(text: &str) -> String {
        ValidRig::from_toml(text, "test.toml")
            .map(|_| String::new())
            .unwrap_or_else(|e| e.to_string())
    }

    #[test]
    fn the_shipped_example_is_valid_and_resolves() {
        let rig =
            ValidRig::from_toml(EXAMPLE, "real-sim-devices.toml").unwrap_or_else(|e| panic!("{e}"));
        let real = rig.description.real.as_ref().unwrap().resolve().unwrap();
        assert_eq!(real.links.len(), 1);
        assert_eq!(real.plates[3].unit, 4);
        assert!(matches!(&real.load_cells[0], super::ResolvedCell::Modbus(c) if c.unit == 11));
        // The slowest map on the link sets its timeout: both are 50 ms.
        assert_eq!(real.links["sim"].timeout_ms, 50);
    }

    #[test]
    fn busy_poll_us_reaches_the_bus_config_and_bad_values_name_the_key() {
        let rig = |text: &str| {
            ValidRig::from_toml(text, "test.toml")
                .unwrap_or_else(|e| panic!("{e}"))
                .description
                .real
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
