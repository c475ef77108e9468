//! The real backend: a [`ComposedRig`] of Modbus drives and Modbus load-cell amplifiers, built
//! from a rig description's `[real]` section. One bus task per named link; the drives are
//! enabled when the rig is built, so an unreachable drive stops the daemon at start-up with
//! the reason instead of faulting the first run.

use std::collections::BTreeMap;

use crate::clock::Clock;
use crate::composed::ComposedRig;
use crate::description::ValidRig;
use crate::error::{Error, ErrorKind};
use crate::limits::Limits;
use crate::modbus::amplifier::ModbusLoadCell;
use crate::modbus::bus::Bus;
use crate::modbus::drive::ModbusAxis;
use crate::traits::Axis;
use crate::types::{LoadCellId, PlateId};

/// The real rig.
pub type RealRig = ComposedRig<ModbusAxis, ModbusLoadCell>;

/// The buses of a real rig, by link name (for their counters).
#[derive(Debug, Clone)]
pub struct RealBuses(pub BTreeMap<String, Bus>);

/// Build the real rig of a description: spawn one bus task per link (on the current tokio
/// runtime), make the drivers, enable the drives.
pub async fn real_rig(rig: ValidRig, clock: Clock) -> Result<(RealRig, RealBuses), Error> {
    let Some(real) = rig.description.real.as_ref() else {
        return Err(Error::new(
            ErrorKind::Other,
            "the real backend needs a [real] section in the rig description (links, drives, amplifiers)",
        ));
    };
    let resolved = real.resolve().map_err(|problems| {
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
    })?;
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
        let d = &resolved.load_cells[i];
        cells.push(ModbusLoadCell::new(
            id,
            bus(&d.link)?.device(d.unit),
            d.map.clone(),
            rig.load_cell(id).0.calibration.clone(),
            clock.clone(),
        ));
    }
    for a in &mut axes {
        a.enable(true).await?;
    }
    let axes: [ModbusAxis; 4] = axes
        .try_into()
        .map_err(|_| Error::new(ErrorKind::Other, "four drives expected"))?;
    let cells: [ModbusLoadCell; 3] = cells
        .try_into()
        .map_err(|_| Error::new(ErrorKind::Other, "three load cells expected"))?;
    Ok((ComposedRig::new(rig, clock, axes, cells)?, RealBuses(buses)))
}
