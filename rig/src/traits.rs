//! The hardware-abstraction traits: one side plate ([`Axis`]), one load cell ([`LoadCell`]),
//! and the whole rig ([`Rig`]). Every method is async and its future is `Send`, so a rig can
//! live in a tokio task; backends are chosen at start-up and used generically.

use std::future::Future;

use crate::calibration::TareRecord;
use crate::description::ValidRig;
use crate::error::Error;
use crate::types::{
    AxisCommand, AxisStatus, LoadCellId, LoadCellReading, PlateCommand, PlateId, Sample,
    SpecimenMass,
};

/// One side plate's drive. Setpoint and readback are apart: `command` sets, `status` reads back.
pub trait Axis: Send {
    /// The plate this drive moves.
    fn plate(&self) -> PlateId;

    /// Read back position, velocity and state.
    fn status(&mut self) -> impl Future<Output = Result<AxisStatus, Error>> + Send;

    /// Send a command. Limits are checked by the caller ([`crate::limits`]) before this.
    fn command(&mut self, command: AxisCommand) -> impl Future<Output = Result<(), Error>> + Send;

    /// Switch the power stage on or off.
    fn enable(&mut self, enabled: bool) -> impl Future<Output = Result<(), Error>> + Send;

    /// True for a drive that is a device of its own: it goes on with its last command when the
    /// daemon or the link dies. The rig then sends it every motion in bounded segments
    /// ([`crate::segments`]). A drive in the daemon's process (a simulator) dies with it.
    fn runs_on_its_own(&self) -> bool {
        false
    }

    /// Clear a drive fault the drive lets clear; drives that cannot do nothing.
    fn reset_fault(&mut self) -> impl Future<Output = Result<(), Error>> + Send {
        async { Ok(()) }
    }
}

/// One five-component load cell and its amplifier.
pub trait LoadCell: Send {
    /// Which cell.
    fn id(&self) -> LoadCellId;

    /// One reading: raw channels, the calibrated wrench, a timestamp.
    fn read(&mut self) -> impl Future<Output = Result<LoadCellReading, Error>> + Send;

    /// Zero the cell at the current (unloaded) state; the new offsets are recorded.
    fn tare(&mut self) -> impl Future<Output = Result<TareRecord, Error>> + Send;
}

/// The whole tester: four axes, three load cells, the geometry and its limits.
pub trait Rig: Send {
    /// The validated description the rig runs with.
    fn description(&self) -> &ValidRig;

    /// One coherent sample of everything.
    fn sample(&mut self) -> impl Future<Output = Result<Sample, Error>> + Send;

    /// Check a set of plate commands against every limit over their whole motion, then send
    /// them; nothing is sent if any fails.
    fn apply(
        &mut self,
        commands: &[PlateCommand],
    ) -> impl Future<Output = Result<(), Error>> + Send;

    /// Stop all motion now, bypassing any queue; the rig refuses motion until [`Rig::reset`].
    fn emergency_stop(&mut self) -> impl Future<Output = Result<(), Error>> + Send;

    /// Clear an emergency stop (and drive faults that can be cleared).
    fn reset(&mut self) -> impl Future<Output = Result<(), Error>> + Send;

    /// Tare the load cells.
    fn tare(
        &mut self,
        cells: &[LoadCellId],
    ) -> impl Future<Output = Result<Vec<(LoadCellId, TareRecord)>, Error>> + Send;

    /// Tell the rig the powder's mass and particle density (for void ratio), or forget them.
    fn set_specimen(&mut self, specimen: Option<SpecimenMass>);

    /// The ids of the calibrations in force, in [`LoadCellId::ALL`] order.
    fn calibration_ids(&self) -> [String; 3];
}
