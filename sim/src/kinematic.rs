//! The kinematic simulator: drives that follow the same trapezoidal profiles the limit checker
//! plans, load cells that read an analytic powder through the inverse of their calibration
//! (so the real calibration path runs), seeded readback noise, and switches for fault injection.

use std::sync::{Arc, Mutex, MutexGuard};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::specimen::{AnalyticSpecimen, BoxState, SpecimenModel};
use biax_rig::calibration::{Calibration, TareRecord};
use biax_rig::clock::Clock;
use biax_rig::composed::ComposedRig;
use biax_rig::description::ValidRig;
use biax_rig::error::{Error, ErrorKind};
use biax_rig::geometry::BoxGeometry;
use biax_rig::limits::Limits;
use biax_rig::motion::{self, Trajectory};
use biax_rig::traits::{Axis, LoadCell, Rig};
use biax_rig::types::{
    AxisCommand, AxisState, AxisStatus, LoadCellId, LoadCellLocation, LoadCellReading, PlateId,
    SpecimenMass, Wrench5,
};

/// The kinematic simulated rig.
pub type KinematicRig = ComposedRig<SimAxis, SimLoadCell>;

/// Faults the simulator can be told to show, for tests of the supervisor.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimFaults {
    /// Per plate: accepts commands but does not move (a broken coupling, a stalled motor).
    pub stalled: [bool; 4],
    /// Per plate: a drive fault code to report. A faulted drive's power stage is off: its plate
    /// stops where it is when the fault is switched on, and only a stop is accepted.
    pub drive_fault: [Option<u32>; 4],
    /// Per plate: the encoder reads this position whatever the plate does (an uncommissioned
    /// drive reads 0).
    pub position_readback_m: [Option<f64>; 4],
    /// Per load cell: keeps returning its last raw values.
    pub frozen: [bool; 3],
    /// Per load cell: extra normal force added to the true load (N).
    pub force_spike_n: [f64; 3],
}

#[derive(Debug)]
struct World {
    clock: Clock,
    limits: Limits,
    lz_m: f64,
    /// Plate positions when the powder was filled in: strains are measured from here.
    filled_positions_m: [f64; 4],
    trajectories: [Trajectory; 4],
    enabled: [bool; 4],
    specimen: Box<dyn SpecimenModel>,
    faults: SimFaults,
    last_raw: [Option<[f64; 5]>; 3],
}

impl World {
    fn true_positions_m(&self, now_s: f64) -> [f64; 4] {
        std::array::from_fn(|i| self.trajectories[i].state_at(now_s).0)
    }

    /// The true wrench on each load cell now.
    fn true_wrenches(&mut self, now_s: f64, locations: &[LoadCellLocation; 3]) -> [Wrench5; 3] {
        let state = BoxState {
            geometry: BoxGeometry::new(self.true_positions_m(now_s), self.lz_m),
            filled_positions_m: self.filled_positions_m,
            locations,
            time_s: now_s,
        };
        self.specimen.wrenches(&state)
    }
}

/// A handle on the simulator's world, for fault injection and specimen changes.
#[derive(Debug, Clone)]
pub struct SimHandle {
    world: Arc<Mutex<World>>,
}

fn lock(world: &Mutex<World>) -> MutexGuard<'_, World> {
    // A panic while holding the lock cannot leave the world half-updated in a way that matters
    // for a simulator; keep going with what is there.
    world.lock().unwrap_or_else(|e| e.into_inner())
}

impl SimHandle {
    /// Replace the injected faults.
    pub fn set_faults(&self, faults: SimFaults) {
        self.update_faults(|f| *f = faults);
    }

    /// Change one injected fault.
    pub fn update_faults(&self, f: impl FnOnce(&mut SimFaults)) {
        let mut w = lock(&self.world);
        f(&mut w.faults);
        // A drive in fault has its power stage off: its plate comes to rest where it is now,
        // as a disabled one does in this model.
        let now = w.clock.now_s();
        for i in 0..4 {
            if w.faults.drive_fault[i].is_some() && w.trajectories[i].is_moving_at(now) {
                let (p, _) = w.trajectories[i].state_at(now);
                w.trajectories[i] = Trajectory::at_rest(now, p);
            }
        }
    }

    /// Fill a fresh analytic specimen at the current plate positions.
    pub fn refill(&self, powder: biax_rig::description::SimPowder) {
        self.install(Box::new(AnalyticSpecimen::new(powder)));
    }

    /// Fill the box with `specimen` at the current plate positions (strains count from here).
    pub fn install(&self, specimen: Box<dyn SpecimenModel>) {
        let mut w = lock(&self.world);
        let now = w.clock.now_s();
        w.filled_positions_m = w.true_positions_m(now);
        let old = std::mem::replace(&mut w.specimen, specimen);
        w.last_raw = [None; 3];
        // The old specimen goes after the lock: the cells must not wait for its teardown.
        drop(w);
        drop(old);
    }

    /// Run `f` on the specimen in the box.
    pub fn with_specimen<T>(&self, f: impl FnOnce(&mut dyn SpecimenModel) -> T) -> T {
        f(lock(&self.world).specimen.as_mut())
    }

    /// The analytic powder's current preconsolidation pressure (Pa); `None` when the box holds
    /// another kind of specimen.
    pub fn preconsolidation_pa(&self) -> Option<f64> {
        self.with_specimen(|s| {
            s.as_any()
                .downcast_ref::<AnalyticSpecimen>()
                .map(|a| a.powder.preconsolidation_pa())
        })
    }

    /// Plate positions when the specimen was filled in (m).
    pub fn filled_positions_m(&self) -> [f64; 4] {
        lock(&self.world).filled_positions_m
    }

    /// The rig's clock.
    pub fn clock(&self) -> Clock {
        lock(&self.world).clock.clone()
    }

    /// True plate positions (without readback noise) now (m).
    pub fn true_positions_m(&self) -> [f64; 4] {
        let w = lock(&self.world);
        w.true_positions_m(w.clock.now_s())
    }
}

/// A simulated drive.
#[derive(Debug)]
pub struct SimAxis {
    plate: PlateId,
    world: Arc<Mutex<World>>,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
}

impl Axis for SimAxis {
    fn plate(&self) -> PlateId {
        self.plate
    }

    async fn status(&mut self) -> Result<AxisStatus, Error> {
        let i = self.plate.index();
        let w = lock(&self.world);
        let now = w.clock.now_s();
        let (p, v) = w.trajectories[i].state_at(now);
        let state = if let Some(code) = w.faults.drive_fault[i] {
            AxisState::Fault { code }
        } else if !w.enabled[i] {
            AxisState::Disabled
        } else if w.trajectories[i].is_moving_at(now) || w.faults.stalled[i] && v != 0.0 {
            AxisState::Moving
        } else {
            AxisState::Idle
        };
        let readback = w.faults.position_readback_m[i];
        drop(w);
        Ok(AxisStatus {
            plate: self.plate,
            position_m: readback.unwrap_or(p + self.noise.sample(&mut self.rng)),
            velocity_m_per_s: v,
            state,
            time_s: now,
        })
    }

    async fn command(&mut self, command: AxisCommand) -> Result<(), Error> {
        let i = self.plate.index();
        let mut w = lock(&self.world);
        if let Some(code) = w.faults.drive_fault[i] {
            if matches!(command, AxisCommand::Stop) {
                // Already at rest: the power stage is off.
                return Ok(());
            }
            return Err(Error::new(
                ErrorKind::Fault,
                format!(
                    "simulated drive of plate {}: fault {}",
                    self.plate,
                    biax_rig::types::FaultCode(code)
                ),
            )
            .with_plate(self.plate));
        }
        if !w.enabled[i] && !matches!(command, AxisCommand::Stop) {
            return Err(Error::new(
                ErrorKind::Fault,
                format!("simulated drive of plate {} is disabled", self.plate),
            )
            .with_plate(self.plate));
        }
        let now = w.clock.now_s();
        let (p, v) = w.trajectories[i].state_at(now);
        if w.faults.stalled[i] {
            // The drive takes the command, the plate does not move.
            w.trajectories[i] = Trajectory::at_rest(now, p);
            return Ok(());
        }
        let lim = *w.limits.plate(self.plate);
        w.trajectories[i] =
            motion::plan_command(now, p, v, &command, lim.max_acceleration_m_per_s2);
        Ok(())
    }

    async fn enable(&mut self, enabled: bool) -> Result<(), Error> {
        let i = self.plate.index();
        let mut w = lock(&self.world);
        if !enabled {
            let now = w.clock.now_s();
            let (p, _) = w.trajectories[i].state_at(now);
            // A disabled power stage lets the plate coast to rest at once in this model.
            w.trajectories[i] = Trajectory::at_rest(now, p);
        }
        w.enabled[i] = enabled;
        Ok(())
    }
}

/// A simulated five-component load cell with its amplifier.
#[derive(Debug)]
pub struct SimLoadCell {
    id: LoadCellId,
    locations: [LoadCellLocation; 3],
    calibration: Calibration,
    /// The amplifier's actual zero: the calibration's offsets plus a drift, so a tare matters.
    true_offsets: [f64; 5],
    world: Arc<Mutex<World>>,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
}

impl SimLoadCell {
    fn raw_now(&mut self) -> ([f64; 5], f64) {
        let i = self.id.index();
        let mut w = lock(&self.world);
        let now = w.clock.now_s();
        if let (true, Some(raw)) = (w.faults.frozen[i], w.last_raw[i]) {
            return (raw, now);
        }
        let mut wrench = w.true_wrenches(now, &self.locations)[i];
        wrench.normal_force_n += w.faults.force_spike_n[i];
        // A singular calibration is rejected when the description is validated; NaN here
        // would trip the force limits rather than read as a plausible load.
        let mut raw = self.calibration.invert(&wrench).unwrap_or([f64::NAN; 5]);
        for (k, r) in raw.iter_mut().enumerate() {
            *r += self.true_offsets[k] - self.calibration.offsets[k]
                + self.noise.sample(&mut self.rng);
        }
        w.last_raw[i] = Some(raw);
        (raw, now)
    }
}

impl LoadCell for SimLoadCell {
    fn id(&self) -> LoadCellId {
        self.id
    }

    async fn read(&mut self) -> Result<LoadCellReading, Error> {
        let (raw, now) = self.raw_now();
        Ok(LoadCellReading {
            cell: self.id,
            calibration_id: self.calibration.id.clone(),
            tare_count: self.calibration.tares.len() as u32,
            raw,
            wrench: self.calibration.apply(&raw),
            time_s: now,
        })
    }

    async fn tare(&mut self) -> Result<TareRecord, Error> {
        // Average a burst of readings, as an amplifier's tare does, so noise does not become
        // the new zero.
        const N: usize = 32;
        let mut sum = [0.0; 5];
        let mut now = 0.0;
        for _ in 0..N {
            let (raw, t) = self.raw_now();
            now = t;
            for k in 0..5 {
                sum[k] += raw[k] / N as f64;
            }
        }
        // The sim's raw values already contain the calibration offsets; the new zero is the mean.
        Ok(self.calibration.tare(sum, now))
    }
}

/// Build the kinematic simulated rig from a validated description, on a clock: the box holds
/// the description's analytic powder.
pub fn kinematic_rig(rig: ValidRig, clock: Clock) -> Result<(KinematicRig, SimHandle), Error> {
    let powder = rig.description.sim.powder.clone();
    let specimen = SpecimenMass {
        mass_kg: powder.mass_kg,
        particle_density_kg_per_m3: powder.particle_density_kg_per_m3,
    };
    sim_rig(
        rig,
        clock,
        Box::new(AnalyticSpecimen::new(powder)),
        Some(specimen),
    )
}

/// Build a simulated rig (drives, noisy calibrated load cells, fault switches) whose box holds
/// `specimen`; `mass` is the specimen mass the rig starts with (for void ratios).
pub fn sim_rig(
    rig: ValidRig,
    clock: Clock,
    specimen: Box<dyn SpecimenModel>,
    mass: Option<SpecimenMass>,
) -> Result<(KinematicRig, SimHandle), Error> {
    let sim = rig.description.sim.clone();
    let limits = Limits::from_rig(&rig);
    let home = rig.home_positions_m();
    let now = clock.now_s();
    let world = Arc::new(Mutex::new(World {
        clock: clock.clone(),
        limits,
        lz_m: rig.lz_m(),
        filled_positions_m: home,
        trajectories: std::array::from_fn(|i| Trajectory::at_rest(now, home[i])),
        enabled: [true; 4],
        specimen,
        faults: SimFaults::default(),
        last_raw: [None; 3],
    }));
    let normal = |sd: f64| {
        Normal::new(0.0, sd)
            .map_err(|e| Error::new(ErrorKind::Other, format!("sim noise {sd}: {e}")))
    };
    let pos_noise = normal(sim.position_noise_m)?;
    let raw_noise = normal(sim.raw_noise)?;
    let axes = PlateId::ALL.map(|plate| SimAxis {
        plate,
        world: world.clone(),
        rng: ChaCha8Rng::seed_from_u64(
            sim.seed.wrapping_mul(31).wrapping_add(plate.index() as u64),
        ),
        noise: pos_noise,
    });
    let locations = rig.load_cells.clone().map(|(_, loc)| loc);
    let mut drift_rng = ChaCha8Rng::seed_from_u64(sim.seed.wrapping_add(1000));
    let drift = normal(sim.raw_noise * 50.0)?;
    let cells = LoadCellId::ALL.map(|id| {
        let calibration = rig.load_cell(id).0.calibration.clone();
        let true_offsets =
            std::array::from_fn(|k| calibration.offsets[k] + drift.sample(&mut drift_rng));
        SimLoadCell {
            id,
            locations,
            calibration,
            true_offsets,
            world: world.clone(),
            rng: ChaCha8Rng::seed_from_u64(
                sim.seed
                    .wrapping_mul(131)
                    .wrapping_add(100 + id.index() as u64),
            ),
            noise: raw_noise,
        }
    });
    let mut composed = ComposedRig::new(rig, clock, axes, cells)?;
    composed.set_specimen(mass);
    Ok((composed, SimHandle { world }))
}
