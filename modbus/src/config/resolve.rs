//! [`RealConfig::resolve`]: every link parsed and every map loaded, or every problem with its
//! dotted key, in the order of the file's tables (links, then plates, then load cells).

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::Path;

use biax_rig::description::Problem;
use biax_rig::types::{LoadCellId, PlateId};

use super::{
    CellConfig, DeviceConfig, LinkConfig, MAX_BUSY_POLL_US, RealConfig, Resolved, ResolvedCell,
    ResolvedReal, SHIPPED_AMPLIFIER_MAPS, SHIPPED_DRIVE_MAPS, SHIPPED_STREAM_FORMATS,
};
use crate::amplifier::AmplifierMap;
use crate::amplifier_stream::StreamFormat;
use crate::bus::{BusConfig, Link, Parity, SerialSettings};
use crate::map::DriveMap;

impl RealConfig {
    /// Load every map and parse every link; all problems, with their dotted keys.
    pub fn resolve(&self) -> Result<ResolvedReal, Vec<Problem>> {
        let mut r = Resolver {
            config: self,
            problems: Vec::new(),
            timeout_ms: BTreeMap::new(),
            seen: BTreeMap::new(),
        };
        let (links, busy_poll_us) = r.links();
        if let Some(t) = self.timeout_ms
            && !(1..=10_000).contains(&t)
        {
            r.bad(
                "real.timeout_ms".into(),
                format!("= {t} must be 1–10000 ms"),
            );
        }
        let plates: Vec<_> = PlateId::ALL.iter().filter_map(|&p| r.plate(p)).collect();
        let cells: Vec<_> = LoadCellId::ALL.iter().filter_map(|&c| r.cell(c)).collect();
        r.stray_keys(&links);
        let Resolver {
            problems,
            timeout_ms,
            ..
        } = r;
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

/// The state of one resolution: the problems so far, and what later checks need.
struct Resolver<'a> {
    config: &'a RealConfig,
    problems: Vec<Problem>,
    /// The slowest device on a link sets its timeout (ms).
    timeout_ms: BTreeMap<String, u64>,
    /// Devices so far by (link, unit), with the key that named them.
    seen: BTreeMap<(String, u8), String>,
}

impl Resolver<'_> {
    fn bad(&mut self, key: String, message: String) {
        self.problems.push(Problem { key, message });
    }

    /// The links that parse, and their busy-poll budgets (µs).
    #[allow(clippy::type_complexity)]
    fn links(&mut self) -> (BTreeMap<String, Link>, BTreeMap<String, u64>) {
        let mut links = BTreeMap::new();
        let mut busy_poll_us = BTreeMap::new();
        for (name, l) in &self.config.links {
            let key = format!("real.links.{name}");
            if let Some(us) = l.busy_poll_us {
                if l.serial.is_some() {
                    self.bad(
                        format!("{key}.busy_poll_us"),
                        "is for tcp links only".into(),
                    );
                } else if !(0..=MAX_BUSY_POLL_US).contains(&us) {
                    self.bad(
                        format!("{key}.busy_poll_us"),
                        format!("= {us} must be 0–{MAX_BUSY_POLL_US} µs"),
                    );
                } else {
                    busy_poll_us.insert(name.clone(), us as u64);
                }
            }
            if let Some(link) = self.link(key, l) {
                links.insert(name.clone(), link);
            }
        }
        (links, busy_poll_us)
    }

    fn link(&mut self, key: String, l: &LinkConfig) -> Option<Link> {
        match (&l.tcp, &l.serial) {
            (Some(addr), None) => {
                if l.baud.is_some() || l.parity.is_some() || l.stop_bits.is_some() {
                    self.bad(
                        key.clone(),
                        "baud, parity and stop_bits are for serial links only".into(),
                    );
                }
                match addr.parse::<SocketAddr>() {
                    Ok(a) => Some(Link::Tcp(a)),
                    Err(e) => {
                        self.bad(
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
                    self.bad(
                        format!("{key}.baud"),
                        format!("= {baud} must be given, 300–4000000 bit/s"),
                    );
                }
                let stop_bits = l.stop_bits.unwrap_or(1);
                if !(1..=2).contains(&stop_bits) {
                    self.bad(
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
                self.bad(key, "needs exactly one of tcp or serial".into());
                None
            }
        }
    }

    /// A device on a link (`k` its key): the link must exist, the unit be a unit id and no
    /// other device have both.
    fn device(&mut self, k: &str, link: &str, unit: u8) -> (String, u8) {
        if !self.config.links.contains_key(link) {
            self.bad(
                format!("{k}.link"),
                format!("= {link:?} is not a link in real.links"),
            );
        }
        if !(1..=247).contains(&unit) {
            self.bad(
                format!("{k}.unit"),
                format!("= {unit} must be a unit id 1–247"),
            );
        }
        if let Some(other) = self.seen.insert((link.to_string(), unit), k.to_string()) {
            self.bad(
                format!("{k}.unit"),
                format!("= {unit} on link {link} is also {other}"),
            );
        }
        (link.to_string(), unit)
    }

    /// A device's map answers within `timeout_s`: its link waits at least that long.
    fn needs_timeout(&mut self, link: &str, timeout_s: f64) {
        let t = (timeout_s * 1000.0).ceil() as u64;
        let e = self.timeout_ms.entry(link.to_string()).or_default();
        *e = (*e).max(t);
    }

    fn plate(&mut self, plate: PlateId) -> Option<Resolved<DriveMap>> {
        let k = format!("real.plates.{}", plate.key());
        let config = self.config;
        let Some(d): Option<&DeviceConfig> = config.plates.get(plate.key()) else {
            self.bad(k, "is missing".into());
            return None;
        };
        let (link, unit) = self.device(&k, &d.link, d.unit);
        if d.amplifier_map.is_some() {
            self.bad(format!("{k}.amplifier_map"), "is for load cells".into());
        }
        let Some(spec) = d.drive_map.clone() else {
            self.bad(format!("{k}.drive_map"), "is missing".into());
            return None;
        };
        match load_map(
            &spec,
            &SHIPPED_DRIVE_MAPS,
            |t, n| DriveMap::from_toml(t, n).map_err(|e| e.to_string()),
            |p| DriveMap::from_file(p).map_err(|e| e.to_string()),
        ) {
            Ok(map) => {
                self.needs_timeout(&link, map.drive.timeout_s);
                Some(Resolved { link, unit, map })
            }
            Err(e) => {
                self.bad(format!("{k}.drive_map"), e);
                None
            }
        }
    }

    fn cell(&mut self, cell: LoadCellId) -> Option<ResolvedCell> {
        let k = format!("real.load_cells.{}", cell.key());
        let config = self.config;
        let Some(d): Option<&CellConfig> = config.load_cells.get(cell.key()) else {
            self.bad(k, "is missing".into());
            return None;
        };
        let modbus = d.link.is_some() || d.unit.is_some() || d.amplifier_map.is_some();
        let stream =
            d.stream_port.is_some() || d.stream_baud.is_some() || d.stream_format.is_some();
        if modbus == stream {
            self.bad(
                k,
                "needs either link, unit and amplifier_map (Modbus) or stream_port and stream_format (a streaming amplifier)".into(),
            );
            return None;
        }
        if stream {
            return self.stream_cell(&k, d);
        }
        let (Some(link), Some(unit), Some(spec)) = (&d.link, d.unit, &d.amplifier_map) else {
            self.bad(k, "needs link, unit and amplifier_map".into());
            return None;
        };
        let (link, unit) = self.device(&k, link, unit);
        match load_map(
            spec,
            &SHIPPED_AMPLIFIER_MAPS,
            |t, n| AmplifierMap::from_toml(t, n).map_err(|e| e.to_string()),
            |p| AmplifierMap::from_file(p).map_err(|e| e.to_string()),
        ) {
            Ok(map) => {
                self.needs_timeout(&link, map.amplifier.timeout_s);
                Some(ResolvedCell::Modbus(Resolved { link, unit, map }))
            }
            Err(e) => {
                self.bad(format!("{k}.amplifier_map"), e);
                None
            }
        }
    }

    fn stream_cell(&mut self, k: &str, d: &CellConfig) -> Option<ResolvedCell> {
        let baud = d.stream_baud.unwrap_or(115_200);
        if !(300..=4_000_000).contains(&baud) {
            self.bad(
                format!("{k}.stream_baud"),
                format!("= {baud} must be 300–4000000 bit/s"),
            );
        }
        let (Some(path), Some(spec)) = (&d.stream_port, &d.stream_format) else {
            self.bad(k.to_string(), "needs stream_port and stream_format".into());
            return None;
        };
        match load_map(
            spec,
            &SHIPPED_STREAM_FORMATS,
            |t, n| StreamFormat::from_toml(t, n).map_err(|e| e.to_string()),
            |p| StreamFormat::from_file(p).map_err(|e| e.to_string()),
        ) {
            Ok(format) => Some(ResolvedCell::Stream {
                port: SerialSettings {
                    path: path.clone(),
                    baud,
                    parity: Parity::None,
                    stop_bits: 1,
                },
                format,
            }),
            Err(e) => {
                self.bad(format!("{k}.stream_format"), e);
                None
            }
        }
    }

    /// Keys that name no plate, no load cell, and links no device uses.
    fn stray_keys(&mut self, links: &BTreeMap<String, Link>) {
        let config = self.config;
        for key in config.plates.keys() {
            if key.parse::<PlateId>().is_err() {
                self.bad(
                    format!("real.plates.{key}"),
                    "is not a plate (x_minus, x_plus, y_minus, y_plus)".into(),
                );
            }
        }
        for key in config.load_cells.keys() {
            if !LoadCellId::ALL.iter().any(|c| c.key() == key) {
                self.bad(
                    format!("real.load_cells.{key}"),
                    "is not a load cell (lc1, lc2, lc3)".into(),
                );
            }
        }
        for name in config.links.keys() {
            if !self.timeout_ms.contains_key(name) && links.contains_key(name) {
                self.bad(format!("real.links.{name}"), "is used by no device".into());
            }
        }
    }
}

/// A map by the name of a shipped one, or from a `.toml` file.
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
