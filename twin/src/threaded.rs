//! The twin's slice on a thread of its own, for real-time use: the control loop must never
//! wait for the DEM. Each load-cell read posts the box's current state and returns the loads of
//! the latest finished update; the worker updates the slice whenever an update is due. If the
//! DEM is slower than real time the loads lag the plates (the lag is in [`TwinStats`]); the
//! loop's timing does not change. On the stepped clock (tests, dry runs, benchmarks) the
//! inline [`TwinSpecimen`] is used instead: there the result must not depend on thread timing.

use std::any::Any;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use crate::loads::CellLoads;
use crate::model::TwinStats;
use crate::specimen::TwinSpecimen;
use biax_rig::geometry::BoxGeometry;
use biax_rig::types::{LoadCellLocation, SpecimenMass, Wrench5};
use biax_sim::specimen::{BoxState, SpecimenModel};

#[derive(Debug, Clone, Copy)]
struct Request {
    geometry: BoxGeometry,
    filled_positions_m: [f64; 4],
    locations: [LoadCellLocation; 3],
    time_s: f64,
}

#[derive(Debug)]
struct Slot {
    request: Option<Request>,
    snapshot: CellLoads,
    stats: TwinStats,
    error: Option<String>,
    stop: bool,
}

#[derive(Debug)]
struct Shared {
    slot: Mutex<Slot>,
    wake: Condvar,
}

fn lock(m: &Mutex<Slot>) -> MutexGuard<'_, Slot> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A [`TwinSpecimen`] updated on its own thread.
#[derive(Debug)]
pub struct ThreadedTwin {
    shared: Arc<Shared>,
    mass: SpecimenMass,
}

impl ThreadedTwin {
    /// Move `specimen` onto a worker thread.
    pub fn spawn(specimen: TwinSpecimen) -> Result<Self, String> {
        let mass = specimen
            .specimen_mass()
            .ok_or("the twin specimen has no mass")?;
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                request: None,
                snapshot: specimen.snapshot(),
                stats: specimen.stats(),
                error: None,
                stop: false,
            }),
            wake: Condvar::new(),
        });
        let s = shared.clone();
        // Detached: the worker ends by itself once told to stop (see `Drop`).
        std::thread::Builder::new()
            .name("biax-twin".into())
            .spawn(move || run(specimen, &s))
            .map_err(|e| format!("starting the twin's thread: {e}"))?;
        Ok(ThreadedTwin { shared, mass })
    }

    /// Counters of the worker.
    pub fn stats(&self) -> TwinStats {
        lock(&self.shared.slot).stats
    }

    /// The DEM failure that stopped the worker, if any.
    pub fn error(&self) -> Option<String> {
        lock(&self.shared.slot).error.clone()
    }
}

fn run(mut specimen: TwinSpecimen, shared: &Shared) {
    loop {
        let request = {
            let mut slot = lock(&shared.slot);
            while slot.request.is_none() && !slot.stop {
                slot = shared.wake.wait(slot).unwrap_or_else(|e| e.into_inner());
            }
            if slot.stop {
                return;
            }
            slot.request.take()
        };
        let Some(r) = request else { continue };
        if !specimen.due(r.time_s) {
            continue;
        }
        let state = BoxState {
            geometry: r.geometry,
            filled_positions_m: r.filled_positions_m,
            locations: &r.locations,
            time_s: r.time_s,
        };
        specimen.advance(&state);
        let mut slot = lock(&shared.slot);
        slot.snapshot = specimen.snapshot();
        slot.stats = specimen.stats();
        slot.error = specimen.last_error().map(str::to_owned);
    }
}

impl Drop for ThreadedTwin {
    fn drop(&mut self) {
        // Tell the worker to stop and let it finish on its own: joining here would hold
        // whoever drops the specimen (the control loop, when the next run fills the box) for
        // as long as the worker's current update takes.
        lock(&self.shared.slot).stop = true;
        self.shared.wake.notify_all();
    }
}

impl SpecimenModel for ThreadedTwin {
    fn wrenches(&mut self, state: &BoxState<'_>) -> [Wrench5; 3] {
        let snapshot = {
            let mut slot = lock(&self.shared.slot);
            slot.request = Some(Request {
                geometry: state.geometry,
                filled_positions_m: state.filled_positions_m,
                locations: *state.locations,
                time_s: state.time_s,
            });
            slot.snapshot
        };
        self.shared.wake.notify_one();
        snapshot.wrenches(state)
    }

    fn specimen_mass(&self) -> Option<SpecimenMass> {
        Some(self.mass)
    }

    fn as_any(&self) -> &dyn Any {
        self
    }

    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}
