//! The real backend: a [`ComposedRig`] of Modbus drives and load-cell amplifiers (on Modbus, or
//! streaming ASCII lines on a serial port), built
//! from a rig description's `[real]` section. One bus task per named link; the drives are
//! enabled when the rig is built. [`real_rig`] fails if one cannot be; the daemon uses
//! [`real_rig_allowing_offline`], which starts with drives that do not answer yet (powered
//! off, cable out) and reports them, so the devices can be powered after the daemon: sampling
//! fails and the supervisor trips until they answer, and the operator's reset enables them.

use std::collections::BTreeMap;

use crate::amplifier::ModbusLoadCell;
use crate::amplifier_stream::StreamLoadCell;
use crate::bus::{Bus, open_serial};
use crate::config::RealConfig;
use crate::config::ResolvedCell;
use crate::drive::ModbusAxis;
use biax_rig::calibration::TareRecord;
use biax_rig::clock::Clock;
use biax_rig::composed::ComposedRig;
use biax_rig::description::ValidRig;
use biax_rig::error::{Error, ErrorKind};
use biax_rig::limits::Limits;
use biax_rig::traits::{Axis, LoadCell};
use biax_rig::types::{LoadCellId, LoadCellReading, PlateId};

/// The real rig.
pub type RealRig = ComposedRig<ModbusAxis, RealLoadCell>;

/// A load cell of the real rig: on a Modbus amplifier or a streaming one.
#[derive(Debug)]
pub enum RealLoadCell {
    /// Channels in Modbus registers.
    Modbus(ModbusLoadCell),
    /// Channels in ASCII lines on a serial port.
    Stream(StreamLoadCell),
}

impl LoadCell for RealLoadCell {
    fn id(&self) -> LoadCellId {
        match self {
            RealLoadCell::Modbus(c) => c.id(),
            RealLoadCell::Stream(c) => c.id(),
        }
    }

    async fn read(&mut self) -> Result<LoadCellReading, Error> {
        match self {
            RealLoadCell::Modbus(c) => c.read().await,
            RealLoadCell::Stream(c) => c.read().await,
        }
    }

    async fn tare(&mut self) -> Result<TareRecord, Error> {
        match self {
            RealLoadCell::Modbus(c) => c.tare().await,
            RealLoadCell::Stream(c) => c.tare().await,
        }
    }
}

/// The buses of a real rig, by link name (for their counters). Empty for a simulated rig.
#[derive(Debug, Clone, Default)]
pub struct RealBuses(pub BTreeMap<String, Bus>);

/// Build the real rig of a description: spawn one bus task per link (on the current tokio
/// runtime), make the drivers, enable the drives.
pub async fn real_rig(rig: ValidRig, clock: Clock) -> Result<(RealRig, RealBuses), Error> {
    let (rig, buses, offline) = real_rig_allowing_offline(rig, clock).await?;
    match offline.into_iter().next() {
        Some(e) => Err(e),
        None => Ok((rig, buses)),
    }
}

/// As [`real_rig`], but a drive that does not answer (a timeout or a lost link: powered off,
/// unplugged) does not stop the build: its error is returned beside the rig, and the drive is
/// enabled by the rig's reset once it answers. Any other failure (a device exception: wrong
/// unit or map; a bad description) still fails.
pub async fn real_rig_allowing_offline(
    rig: ValidRig,
    clock: Clock,
) -> Result<(RealRig, RealBuses, Vec<Error>), Error> {
    let invalid = |problems: Vec<biax_rig::description::Problem>| {
        Error::new(
            ErrorKind::Other,
            format!(
                "the [real] section is invalid:{}",
                problems
                    .iter()
                    .map(|p| format!("\n  - {p}"))
                    .collect::<String>()
            ),
        )
    };
    let parsed = biax_rig::section::parse::<RealConfig>(&rig.description, rig.source_text());
    let Some(real) = parsed.map_err(invalid)? else {
        return Err(Error::new(
            ErrorKind::Other,
            "the real backend needs a [real] section in the rig description (links, drives, amplifiers)",
        ));
    };
    let resolved = real.resolve().map_err(invalid)?;
    let buses: BTreeMap<String, Bus> = resolved
        .links
        .into_iter()
        .map(|(name, config)| (name, Bus::spawn(config)))
        .collect();
    let bus = |name: &str| {
        buses.get(name).cloned().ok_or_else(|| {
            Error::new(
                ErrorKind::Other,
                format!("real.links.{name} is not defined"),
            )
        })
    };
    let limits = Limits::from_rig(&rig);
    let mut axes = Vec::with_capacity(4);
    for (i, plate) in PlateId::ALL.into_iter().enumerate() {
        let d = &resolved.plates[i];
        axes.push(ModbusAxis::new(
            plate,
            bus(&d.link)?.device(d.unit),
            d.map.clone(),
            limits.plates[i],
            clock.clone(),
            resolved.poll_interval_ms,
        ));
    }
    let mut cells = Vec::with_capacity(3);
    for (i, id) in LoadCellId::ALL.into_iter().enumerate() {
        let calibration = rig.load_cell(id).0.calibration.clone();
        cells.push(match &resolved.load_cells[i] {
            ResolvedCell::Modbus(d) => RealLoadCell::Modbus(ModbusLoadCell::new(
                id,
                bus(&d.link)?.device(d.unit),
                d.map.clone(),
                calibration,
                clock.clone(),
            )),
            ResolvedCell::Stream { port, format } => {
                let serial = open_serial(port).map_err(|e| {
                    Error::new(
                        ErrorKind::Disconnected,
                        format!(
                            "load cell {id}: cannot open the stream port {}: {e}",
                            port.path.display()
                        ),
                    )
                })?;
                RealLoadCell::Stream(StreamLoadCell::spawn(
                    id,
                    serial,
                    &port.path.display().to_string(),
                    format.clone(),
                    calibration,
                    clock.clone(),
                ))
            }
        });
    }
    let mut offline = Vec::new();
    for a in &mut axes {
        match a.enable(true).await {
            Ok(()) => {}
            Err(e) if matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Disconnected) => {
                offline.push(e);
            }
            Err(e) => return Err(e),
        }
    }
    let axes: [ModbusAxis; 4] = axes
        .try_into()
        .map_err(|_| Error::new(ErrorKind::Other, "four drives expected"))?;
    let cells: [RealLoadCell; 3] = cells
        .try_into()
        .map_err(|_| Error::new(ErrorKind::Other, "three load cells expected"))?;
    Ok((
        ComposedRig::new(rig, clock, axes, cells)?,
        RealBuses(buses),
        offline,
    ))
}
