//! Simulated devices behind a real Modbus server ([`crate::sim_server`], TCP or RTU):
//! four plate drives (unit ids 1–4 in [`PlateId::ALL`] order) laid out by a [`DriveMap`], each
//! following the same trapezoidal motion model as the kinematic simulator, and optionally the
//! three load-cell amplifiers (unit ids 11–13 for lc1–lc3) laid out by an [`AmplifierMap`],
//! reading the kinematic simulator's analytic powder at the drives' positions through the
//! inverse of each cell's calibration. Real drivers and independent Modbus tools (mbpoll,
//! pymodbus) can so talk to a rig that is not there.
//!
//! Behaviour of a drive: setpoint registers (target, profile velocity and acceleration, the
//! control word) are stored as written; a rising `start_move` bit starts a move to the target
//! (or, with `velocity_mode`, a run at the signed profile velocity to the end of the travel);
//! `stop` decelerates; `enable` must be set for motion; `fault_reset` clears a fault. Readback
//! registers (status word, actual position and velocity, fault code) are computed at read time.
//! An unmapped address is an `IllegalDataAddress` exception, a setpoint the drive cannot take
//! (zero speed, beyond its limits) is `IllegalDataValue`, writing a read-only register is
//! `IllegalFunction`.

use std::collections::BTreeMap;
use std::future;
use std::sync::{Arc, Mutex};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tokio_modbus::prelude::{ExceptionCode, Request, Response, SlaveRequest};

use crate::amplifier::AmplifierMap;
use crate::map::{DriveMap, Register, Table, decode, encode};
use biax_rig::calibration::Calibration;
use biax_rig::clock::Clock;
use biax_rig::description::ValidRig;
use biax_rig::geometry::BoxGeometry;
use biax_rig::limits::{Limits, PlateLimits};
use biax_rig::motion::{self, Trajectory};
use biax_rig::types::{LoadCellId, LoadCellLocation, PlateId};
use biax_sim::specimen::{AnalyticSpecimen, BoxState, SpecimenModel};

/// Modbus exception codes the devices send.
pub mod exception {
    /// The function is not supported (or the register is read-only).
    pub const ILLEGAL_FUNCTION: u8 = 1;
    /// An address is not mapped.
    pub const ILLEGAL_DATA_ADDRESS: u8 = 2;
    /// A value the device cannot take.
    pub const ILLEGAL_DATA_VALUE: u8 = 3;
    /// The device failed while acting on the request.
    pub const SERVER_DEVICE_FAILURE: u8 = 4;
    /// A gateway's target did not answer.
    pub const GATEWAY_TARGET_FAILED: u8 = 0x0B;
}

/// Unit id of the amplifier of load cell lc1; lc2 and lc3 follow.
pub const FIRST_AMPLIFIER_UNIT: u8 = 11;

/// One simulated drive.
#[derive(Debug)]
pub struct SimDrive {
    map: DriveMap,
    limits: PlateLimits,
    clock: Clock,
    traj: Trajectory,
    /// Holding registers as written (setpoints and the control word).
    holding: BTreeMap<u16, u16>,
    fault_code: Option<u16>,
    last_control: u16,
    /// Fault injection: the position readback is stuck at this value (a broken encoder).
    frozen_position_m: Option<f64>,
}

impl SimDrive {
    /// A drive at rest at `position_m`.
    pub fn new(map: DriveMap, limits: PlateLimits, clock: Clock, position_m: f64) -> Self {
        let now = clock.now_s();
        SimDrive {
            map,
            limits,
            clock,
            traj: Trajectory::at_rest(now, position_m),
            holding: BTreeMap::new(),
            fault_code: None,
            last_control: 0,
            frozen_position_m: None,
        }
    }

    /// Freeze the position readback where it is now (fault injection), or thaw it.
    pub fn freeze_position(&mut self, frozen: bool) {
        self.frozen_position_m = frozen.then(|| self.position_m());
    }

    /// Make the position readback read `position_m` whatever the plate does (fault injection:
    /// an uncommissioned drive reads 0), or, with `None`, the true position again.
    pub fn read_position_as(&mut self, position_m: Option<f64>) {
        self.frozen_position_m = position_m;
    }

    /// Make the drive report a fault (fault injection); it stops.
    pub fn inject_fault(&mut self, code: u16) {
        let now = self.clock.now_s();
        let (p, _) = self.traj.state_at(now);
        self.traj = Trajectory::at_rest(now, p);
        self.fault_code = Some(code);
    }

    /// True position now (m).
    pub fn position_m(&self) -> f64 {
        self.traj.state_at(self.clock.now_s()).0
    }

    fn bit(&self, section: &str, name: &str) -> u16 {
        let bits = if section == "control" {
            &self.map.control_bits
        } else {
            &self.map.status_bits
        };
        bits.get(name).map_or(0, |b| 1u16 << b)
    }

    fn setpoint(&self, role: &str) -> f64 {
        let Some(reg) = self.map.register(role) else {
            return 0.0;
        };
        let words: Vec<u16> = (0..reg.value_type.width())
            .map(|k| self.holding.get(&(reg.address + k)).copied().unwrap_or(0))
            .collect();
        decode(reg, self.map.drive.word_order, &words).unwrap_or(0.0)
    }

    /// The words of one register, given the drive's state at one instant: `(time, true
    /// position, velocity)`; `None` for a value the register cannot hold.
    fn register_words(
        &self,
        role: &str,
        reg: &Register,
        (now, p_true, v): (f64, f64, f64),
    ) -> Option<Vec<u16>> {
        let p = self.frozen_position_m.unwrap_or(p_true);
        let live = |value: f64| encode(reg, self.map.drive.word_order, value).ok();
        Some(match role {
            "actual_position" => live(p)?,
            "actual_velocity" => live(v)?,
            "fault_code" => vec![self.fault_code.unwrap_or(0)],
            "status_word" => {
                let mut s = 0;
                let enabled = self.last_control & self.bit("control", "enable") != 0;
                if enabled && self.fault_code.is_none() {
                    s |= self.bit("status", "ready");
                }
                if self.traj.is_moving_at(now) {
                    s |= self.bit("status", "moving");
                } else if (p_true - self.setpoint("target_position")).abs() < 1e-6 {
                    s |= self.bit("status", "target_reached");
                }
                if self.fault_code.is_some() {
                    s |= self.bit("status", "fault");
                }
                vec![s]
            }
            _ => (0..reg.value_type.width())
                .map(|k| self.holding.get(&(reg.address + k)).copied().unwrap_or(0))
                .collect(),
        })
    }

    /// Read `quantity` registers from `address`. Every register is read at the same instant
    /// (the halves of a 32-bit position agree), and computed once however many of its words
    /// are asked for.
    pub fn read(
        &self,
        table: Table,
        address: u16,
        quantity: u16,
    ) -> Result<Vec<u16>, ExceptionCode> {
        if quantity == 0 || quantity > 125 {
            return Err(ExceptionCode::IllegalDataValue);
        }
        let now = self.clock.now_s();
        let (p_true, v) = self.traj.state_at(now);
        let mut out = Vec::with_capacity(usize::from(quantity));
        while out.len() < usize::from(quantity) {
            let a = address
                .checked_add(out.len() as u16)
                .ok_or(ExceptionCode::IllegalDataAddress)?;
            let (role, reg) = self
                .map
                .registers
                .iter()
                .find(|(_, r)| {
                    r.table == table && a >= r.address && a < r.address + r.value_type.width()
                })
                .ok_or(ExceptionCode::IllegalDataAddress)?;
            // As the register's address would be, were the value out of its range.
            let words = self
                .register_words(role, reg, (now, p_true, v))
                .ok_or(ExceptionCode::IllegalDataAddress)?;
            let left = usize::from(quantity) - out.len();
            out.extend(words.iter().skip(usize::from(a - reg.address)).take(left));
        }
        Ok(out)
    }

    /// Write holding registers from `address`.
    pub fn write(&mut self, address: u16, words: &[u16]) -> Result<(), ExceptionCode> {
        const WRITABLE: [&str; 4] = [
            "control_word",
            "target_position",
            "profile_velocity",
            "profile_acceleration",
        ];
        for (k, w) in words.iter().enumerate() {
            let a = address
                .checked_add(k as u16)
                .ok_or(ExceptionCode::IllegalDataAddress)?;
            let role = self
                .map
                .registers
                .iter()
                .find(|(_, r)| {
                    r.table == Table::Holding
                        && a >= r.address
                        && a < r.address + r.value_type.width()
                })
                .map(|(n, _)| n.clone())
                .ok_or(ExceptionCode::IllegalDataAddress)?;
            if !WRITABLE.contains(&role.as_str()) {
                return Err(ExceptionCode::IllegalFunction);
            }
            self.holding.insert(a, *w);
        }
        if let Some(cw) = self.map.register("control_word").map(|r| r.address)
            && address <= cw
            && (cw as usize) < address as usize + words.len()
        {
            let control = self.holding.get(&cw).copied().unwrap_or(0);
            self.on_control(control)?;
        }
        Ok(())
    }

    fn on_control(&mut self, control: u16) -> Result<(), ExceptionCode> {
        let rising = control & !self.last_control;
        self.last_control = control;
        let now = self.clock.now_s();
        let (p, v) = self.traj.state_at(now);
        if rising & self.bit("control", "fault_reset") != 0 {
            self.fault_code = None;
        }
        let enabled = control & self.bit("control", "enable") != 0;
        if control & self.bit("control", "stop") != 0 || !enabled {
            self.traj = motion::plan_stop(now, p, v, self.limits.max_acceleration_m_per_s2);
            return Ok(());
        }
        if rising & self.bit("control", "start_move") == 0 || self.fault_code.is_some() {
            return Ok(());
        }
        let speed = self.setpoint("profile_velocity");
        let accel = self.setpoint("profile_acceleration");
        let ok = |x: f64, max: f64| x.is_finite() && x.abs() > 0.0 && x.abs() <= max * (1.0 + 1e-9);
        if !ok(speed, self.limits.max_speed_m_per_s)
            || !ok(accel, self.limits.max_acceleration_m_per_s2)
            || accel < 0.0
        {
            return Err(ExceptionCode::IllegalDataValue);
        }
        if control & self.bit("control", "velocity_mode") != 0 {
            // Run at the signed speed until the end of the travel (the drive's own limit).
            let end = if speed > 0.0 {
                self.limits.travel_max_m
            } else {
                self.limits.travel_min_m
            };
            self.traj = motion::plan_move(now, p, v, end, speed.abs(), accel);
        } else {
            let target = self.setpoint("target_position");
            if target < self.limits.travel_min_m || target > self.limits.travel_max_m {
                return Err(ExceptionCode::IllegalDataValue);
            }
            self.traj = motion::plan_move(now, p, v, target, speed.abs(), accel);
        }
        Ok(())
    }
}

/// One simulated five-channel amplifier.
#[derive(Debug)]
struct SimAmplifier {
    calibration: Calibration,
    /// The amplifier's actual zero: the calibration's offsets plus a drift, so a tare matters.
    true_offsets: [f64; 5],
    /// Seeded channel noise: a real amplifier never reads the same twice, and the supervisor
    /// takes unchanging channels for a frozen one.
    rng: Mutex<ChaCha8Rng>,
    noise: Option<Normal<f64>>,
}

/// What the amplifiers' cells are loaded by: a specimen in the box (the description's analytic
/// powder, or a twin slice installed with [`SimDevices::install_specimen`]).
#[derive(Debug)]
struct DeviceBox {
    lz_m: f64,
    /// Plate positions when the specimen was filled in (m).
    filled_positions_m: [f64; 4],
    specimen: Box<dyn SpecimenModel>,
    clock: Clock,
}

/// The three amplifiers and the powder they read.
#[derive(Debug)]
struct SimAmplifiers {
    map: AmplifierMap,
    locations: [LoadCellLocation; 3],
    cells: [SimAmplifier; 3],
    loads: Mutex<DeviceBox>,
    /// Per cell: report an overload (fault injection).
    overload: Mutex<[bool; 3]>,
}

/// The devices, shared with the servers.
#[derive(Debug, Clone)]
pub struct SimDevices {
    /// In [`PlateId::ALL`] order; unit id = index + 1.
    pub drives: Arc<[Mutex<SimDrive>; 4]>,
    amplifiers: Option<Arc<SimAmplifiers>>,
}

impl SimDevices {
    /// Four drives with one map, at the given positions, with per-plate limits (no amplifiers).
    pub fn new(
        map: &DriveMap,
        limits: [PlateLimits; 4],
        clock: &Clock,
        positions_m: [f64; 4],
    ) -> Self {
        SimDevices {
            drives: Arc::new(std::array::from_fn(|i| {
                Mutex::new(SimDrive::new(
                    map.clone(),
                    limits[i],
                    clock.clone(),
                    positions_m[i],
                ))
            })),
            amplifiers: None,
        }
    }

    /// The whole simulated rig of a description: four drives at home and three amplifiers
    /// reading the description's simulated powder (filled in at home) through each cell's
    /// calibration.
    pub fn for_rig(
        rig: &ValidRig,
        drive_map: &DriveMap,
        amplifier_map: &AmplifierMap,
        clock: &Clock,
    ) -> Self {
        let limits = Limits::from_rig(rig);
        let mut devices = Self::new(drive_map, limits.plates, clock, rig.home_positions_m());
        let sim = &rig.description.sim;
        // Validated descriptions have a finite, non-negative noise; anything else means none.
        let normal = |sd: f64| Normal::new(0.0, sd).ok();
        let noise = normal(sim.raw_noise);
        let drift = normal(sim.raw_noise * 50.0);
        let mut drift_rng = ChaCha8Rng::seed_from_u64(sim.seed.wrapping_add(1000));
        devices.amplifiers = Some(Arc::new(SimAmplifiers {
            map: amplifier_map.clone(),
            locations: rig.load_cells.clone().map(|(_, loc)| loc),
            cells: LoadCellId::ALL.map(|id| {
                let calibration = rig.load_cell(id).0.calibration.clone();
                let true_offsets = std::array::from_fn(|k| {
                    calibration.offsets[k] + drift.map_or(0.0, |d| d.sample(&mut drift_rng))
                });
                SimAmplifier {
                    calibration,
                    true_offsets,
                    rng: Mutex::new(ChaCha8Rng::seed_from_u64(
                        sim.seed
                            .wrapping_mul(131)
                            .wrapping_add(100 + id.index() as u64),
                    )),
                    noise,
                }
            }),
            loads: Mutex::new(DeviceBox {
                lz_m: rig.lz_m(),
                filled_positions_m: rig.home_positions_m(),
                specimen: Box::new(AnalyticSpecimen::new(sim.powder.clone())),
                clock: clock.clone(),
            }),
            overload: Mutex::new([false; 3]),
        }));
        devices
    }

    /// The drive of a plate.
    pub fn drive(&self, plate: PlateId) -> std::sync::MutexGuard<'_, SimDrive> {
        self.drives[plate.index()]
            .lock()
            .unwrap_or_else(|e| e.into_inner())
    }

    /// Fill the box the amplifiers read with `specimen` at the drives' current positions (the
    /// twin's slice, for instance); strains count from here. Without amplifiers, nothing.
    pub fn install_specimen(&self, specimen: Box<dyn SpecimenModel>) {
        let positions = self.positions_m();
        if let Some(a) = &self.amplifiers {
            let mut b = a.loads.lock().unwrap_or_else(|e| e.into_inner());
            b.filled_positions_m = positions;
            b.specimen = specimen;
        }
    }

    /// Make a cell's amplifier report an overload (fault injection), or stop.
    pub fn set_overload(&self, cell: LoadCellId, overloaded: bool) {
        if let Some(a) = &self.amplifiers {
            a.overload.lock().unwrap_or_else(|e| e.into_inner())[cell.index()] = overloaded;
        }
    }

    /// A cell's raw amplifier channels now (amplifier units), for a streaming amplifier;
    /// `None` without amplifiers.
    pub fn amplifier_raw(&self, cell: LoadCellId) -> Option<[f64; 5]> {
        let positions = self.positions_m();
        self.amplifiers.as_ref()?.raw(positions, cell.index()).ok()
    }

    /// True plate positions now (m).
    pub fn positions_m(&self) -> [f64; 4] {
        PlateId::ALL.map(|p| self.drive(p).position_m())
    }

    /// Whether a unit id answers.
    pub fn has_unit(&self, unit: u8) -> bool {
        (1..=4).contains(&unit)
            || (self.amplifiers.is_some()
                && (FIRST_AMPLIFIER_UNIT..FIRST_AMPLIFIER_UNIT + 3).contains(&unit))
    }

    /// Read `quantity` registers of a unit.
    pub fn read(
        &self,
        unit: u8,
        table: Table,
        address: u16,
        quantity: u16,
    ) -> Result<Vec<u16>, u8> {
        use crate::sim_device::exception;
        match unit {
            1..=4 => self.drives[usize::from(unit) - 1]
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .read(table, address, quantity)
                .map_err(exception_byte),
            _ => {
                let cell = usize::from(unit.wrapping_sub(FIRST_AMPLIFIER_UNIT));
                match &self.amplifiers {
                    Some(a) if cell < 3 => {
                        a.read(self.positions_m(), cell, table, address, quantity)
                    }
                    _ => Err(exception::GATEWAY_TARGET_FAILED),
                }
            }
        }
    }

    /// Write holding registers of a unit.
    pub fn write(&self, unit: u8, address: u16, words: &[u16]) -> Result<(), u8> {
        use crate::sim_device::exception;
        match unit {
            1..=4 => self.drives[usize::from(unit) - 1]
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .write(address, words)
                .map_err(exception_byte),
            // Amplifiers here have nothing to write.
            _ if self.has_unit(unit) => Err(exception::ILLEGAL_FUNCTION),
            _ => Err(exception::GATEWAY_TARGET_FAILED),
        }
    }

    fn handle(&self, req: SlaveRequest<'static>) -> Result<Response, ExceptionCode> {
        let unit = req.slave;
        let code = |c: u8| match c {
            1 => ExceptionCode::IllegalFunction,
            2 => ExceptionCode::IllegalDataAddress,
            3 => ExceptionCode::IllegalDataValue,
            4 => ExceptionCode::ServerDeviceFailure,
            _ => ExceptionCode::GatewayTargetDevice,
        };
        match req.request {
            Request::ReadHoldingRegisters(a, q) => self
                .read(unit, Table::Holding, a, q)
                .map(Response::ReadHoldingRegisters)
                .map_err(code),
            Request::ReadInputRegisters(a, q) => self
                .read(unit, Table::Input, a, q)
                .map(Response::ReadInputRegisters)
                .map_err(code),
            Request::WriteSingleRegister(a, w) => self
                .write(unit, a, &[w])
                .map(|()| Response::WriteSingleRegister(a, w))
                .map_err(code),
            Request::WriteMultipleRegisters(a, ws) => self
                .write(unit, a, &ws)
                .map(|()| Response::WriteMultipleRegisters(a, ws.len() as u16))
                .map_err(code),
            _ => Err(ExceptionCode::IllegalFunction),
        }
    }
}

fn exception_byte(code: ExceptionCode) -> u8 {
    use crate::sim_device::exception;
    match code {
        ExceptionCode::IllegalFunction => exception::ILLEGAL_FUNCTION,
        ExceptionCode::IllegalDataAddress => exception::ILLEGAL_DATA_ADDRESS,
        ExceptionCode::IllegalDataValue => exception::ILLEGAL_DATA_VALUE,
        _ => exception::SERVER_DEVICE_FAILURE,
    }
}

impl SimAmplifiers {
    fn read(
        &self,
        positions_m: [f64; 4],
        cell: usize,
        table: Table,
        address: u16,
        quantity: u16,
    ) -> Result<Vec<u16>, u8> {
        use crate::sim_device::exception;
        if quantity == 0 || quantity > 125 {
            return Err(exception::ILLEGAL_DATA_VALUE);
        }
        let raw = self.raw(positions_m, cell)?;
        let overload = self.overload.lock().unwrap_or_else(|e| e.into_inner())[cell];
        let ch = self.map.channels;
        let n = self.map.channels_len() as u16;
        let width = ch.value_type.width();
        (0..quantity)
            .map(|k| {
                let a = address
                    .checked_add(k)
                    .ok_or(exception::ILLEGAL_DATA_ADDRESS)?;
                if table == ch.table && a >= ch.address && a < ch.address + n {
                    let off = a - ch.address;
                    let (channel, word) = (usize::from(off / width), usize::from(off % width));
                    let words = encode(&ch, self.map.amplifier.word_order, raw[channel])
                        .map_err(|_| exception::SERVER_DEVICE_FAILURE)?;
                    return Ok(words[word]);
                }
                if let Some(s) = self.map.status
                    && table == s.register.table
                    && a == s.register.address
                {
                    return Ok(u16::from(overload) << s.overload_bit);
                }
                Err(exception::ILLEGAL_DATA_ADDRESS)
            })
            .collect()
    }

    /// A cell's raw channels with the plates at `positions_m` (amplifier units).
    fn raw(&self, positions_m: [f64; 4], cell: usize) -> Result<[f64; 5], u8> {
        use crate::sim_device::exception;
        let wrench = {
            let mut b = self.loads.lock().unwrap_or_else(|e| e.into_inner());
            let state = BoxState {
                geometry: BoxGeometry::new(positions_m, b.lz_m),
                filled_positions_m: b.filled_positions_m,
                locations: &self.locations,
                time_s: b.clock.now_s(),
            };
            b.specimen.wrenches(&state)[cell]
        };
        let amp = &self.cells[cell];
        // The amplifier reports what the calibration, applied, turns back into the true load,
        // off by its drift and noise.
        let mut raw = amp
            .calibration
            .invert(&wrench)
            .ok_or(exception::SERVER_DEVICE_FAILURE)?;
        {
            let mut rng = amp.rng.lock().unwrap_or_else(|e| e.into_inner());
            for (k, r) in raw.iter_mut().enumerate() {
                *r += amp.true_offsets[k] - amp.calibration.offsets[k]
                    + amp.noise.map_or(0.0, |n| n.sample(&mut *rng));
            }
        }
        Ok(raw)
    }
}

impl tokio_modbus::server::Service for SimDevices {
    type Request = SlaveRequest<'static>;
    type Response = Response;
    type Exception = ExceptionCode;
    type Future = future::Ready<Result<Response, ExceptionCode>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        future::ready(self.handle(req))
    }
}
