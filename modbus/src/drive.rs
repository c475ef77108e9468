//! A plate drive on Modbus, laid out by a [`DriveMap`]: enable and disable, moves (target,
//! profile velocity and acceleration, then a rising `start_move`), velocity mode, stop, fault
//! read and reset, and position polling at a configurable rate.
//!
//! Writes that move a plate are never sent twice: when one gets no answer, the registers are
//! read back, and only if they hold what was written does the command count as sent. A
//! velocity command of the rig (bounded in time, so the limit checker can prove it safe) is sent
//! as the position move that ends where the bounded run ends: the drive then stops by itself
//! even if the link dies mid-run, which a drive left in velocity mode would not do.
//!
//! The drive runs on its own ([`Axis::runs_on_its_own`]), so a [`biax_rig::composed::ComposedRig`]
//! sends it every motion as bounded segments (moves to a point at most
//! [`biax_rig::segments::run_on_bound_m`] ahead). A speed that is zero, or below the profile
//! velocity's resolution, is sent as a stop: drives refuse a profile velocity of 0
//! (`IllegalDataValue`), and such a request asks for no motion anyway.

use crate::bus::Device;
use crate::map::{DriveMap, Register, Table, decode, encode};
use biax_rig::clock::Clock;
use biax_rig::error::{Error, ErrorKind};
use biax_rig::limits::PlateLimits;
use biax_rig::motion;
use biax_rig::traits::Axis;
use biax_rig::types::{AxisCommand, AxisState, AxisStatus, PlateId};

/// Readback roles, read in as few requests as the layout allows.
const READBACK: [&str; 4] = [
    "status_word",
    "actual_position",
    "actual_velocity",
    "fault_code",
];

/// A contiguous run of registers read in one request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Block {
    table: Table,
    address: u16,
    quantity: u16,
}

/// A plate drive on a Modbus device.
#[derive(Debug)]
pub struct ModbusAxis {
    plate: PlateId,
    device: Device,
    map: DriveMap,
    limits: PlateLimits,
    clock: Clock,
    poll_interval_s: f64,
    blocks: Vec<Block>,
    last: Option<AxisStatus>,
    /// The control word as last written: `start_move` needs a rising edge.
    control: u16,
}

impl ModbusAxis {
    /// A drive of `plate` on `device`. `poll_interval_ms`: a readback younger than this is
    /// reused rather than read again (0: read on every call).
    pub fn new(
        plate: PlateId,
        device: Device,
        map: DriveMap,
        limits: PlateLimits,
        clock: Clock,
        poll_interval_ms: u64,
    ) -> Self {
        let blocks = readback_blocks(&map);
        ModbusAxis {
            plate,
            device,
            map,
            limits,
            clock,
            poll_interval_s: poll_interval_ms as f64 / 1000.0,
            blocks,
            last: None,
            control: 0,
        }
    }

    /// The device the drive is on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    fn bit(&self, name: &str) -> u16 {
        self.map.control_bits.get(name).map_or(0, |b| 1 << b)
    }

    fn reg(&self, role: &str) -> Result<Register, Error> {
        self.map.register(role).copied().ok_or_else(|| {
            self.err(
                ErrorKind::Other,
                format!("the drive map has no register {role}"),
            )
        })
    }

    fn err(&self, kind: ErrorKind, message: String) -> Error {
        Error::new(kind, format!("plate {}: {message}", self.plate)).with_plate(self.plate)
    }

    /// The bus's error with the plate in front. Its message already says everything the bus
    /// error said, so that error is not attached as the source too (a `{:#}` chain would print
    /// it twice).
    fn context(&self, e: Error) -> Error {
        Error::new(e.kind(), format!("plate {}: {}", self.plate, e.message()))
            .with_plate(self.plate)
    }

    async fn read(&self, table: Table, address: u16, quantity: u16) -> Result<Vec<u16>, Error> {
        let r = match table {
            Table::Holding => self.device.read_holding(address, quantity).await,
            Table::Input => self.device.read_input(address, quantity).await,
        };
        r.map_err(|e| self.context(e))
    }

    /// Write holding registers; if the write gets no (or a damaged) answer, read them back and
    /// accept it only if they hold the words: never send a moving command twice.
    async fn write_checked(&self, address: u16, words: &[u16]) -> Result<(), Error> {
        match self.device.write(address, words).await {
            Ok(()) => Ok(()),
            Err(e) if matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Garbled) => {
                match self.device.read_holding(address, words.len() as u16).await {
                    Ok(back) if back == words => Ok(()),
                    _ => Err(self.context(e)),
                }
            }
            Err(e) => Err(self.context(e)),
        }
    }

    async fn write_control(&mut self, control: u16) -> Result<(), Error> {
        let cw = self.reg("control_word")?;
        self.write_checked(cw.address, &[control]).await?;
        self.control = control;
        Ok(())
    }

    fn encode(&self, role: &str, value: f64) -> Result<(u16, Vec<u16>), Error> {
        let reg = self.reg(role)?;
        let words = encode(&reg, self.map.drive.word_order, value)
            .map_err(|e| self.err(ErrorKind::InvalidCommand, format!("{role} = {value}: {e}")))?;
        Ok((reg.address, words))
    }

    /// True when `speed_m_per_s` is no speed to the drive: zero once written to the profile
    /// velocity register (a speed below its resolution).
    fn is_no_speed(&self, speed_m_per_s: f64) -> Result<bool, Error> {
        let (_, words) = self.encode("profile_velocity", speed_m_per_s.abs())?;
        Ok(words.iter().all(|w| *w == 0))
    }

    /// Decelerate to rest. The enable bit stays as it was last written: a stop never switches
    /// a power stage on (a drive the daemon could not enable yet stays disabled until a reset,
    /// even when a supervisor's stop is the first request to reach it).
    async fn stop(&mut self) -> Result<(), Error> {
        let stop = (self.control & self.bit("enable")) | self.bit("stop");
        self.write_control(stop).await
    }

    /// Write target, profile velocity and acceleration (contiguous ones in one request), then
    /// a rising `start_move`, with `velocity_mode` as asked.
    async fn start(
        &mut self,
        target_m: f64,
        velocity_m_per_s: f64,
        acceleration_m_per_s2: f64,
        velocity_mode: bool,
    ) -> Result<(), Error> {
        let base = self.bit("enable")
            | if velocity_mode {
                self.bit("velocity_mode")
            } else {
                0
            };
        if self.control != base {
            // Clear start_move and stop first, so the start below is a rising edge.
            self.write_control(base).await?;
        }
        let mut writes = vec![
            self.encode("target_position", target_m)?,
            self.encode("profile_velocity", velocity_m_per_s)?,
            self.encode("profile_acceleration", acceleration_m_per_s2)?,
        ];
        writes.sort_by_key(|(a, _)| *a);
        let mut merged: Vec<(u16, Vec<u16>)> = Vec::new();
        for (address, words) in writes {
            match merged.last_mut() {
                Some((a, w)) if usize::from(*a) + w.len() == usize::from(address) => {
                    w.extend(words)
                }
                _ => merged.push((address, words)),
            }
        }
        for (address, words) in merged {
            self.write_checked(address, &words).await?;
        }
        self.write_control(base | self.bit("start_move")).await
    }

    /// Run at a signed velocity until stopped or the drive's end of travel (velocity mode).
    pub async fn run_velocity(
        &mut self,
        velocity_m_per_s: f64,
        acceleration_m_per_s2: f64,
    ) -> Result<(), Error> {
        let target = self.status().await?.position_m;
        self.start(target, velocity_m_per_s, acceleration_m_per_s2, true)
            .await
    }

    /// The drive's fault code (0: none).
    pub async fn fault_code(&mut self) -> Result<u16, Error> {
        let r = self.reg("fault_code")?;
        Ok(self.read(r.table, r.address, 1).await?[0])
    }

    /// Clear a drive fault (a rising `fault_reset`), leaving the drive enabled.
    async fn clear_fault(&mut self) -> Result<(), Error> {
        let enable = self.bit("enable");
        self.write_control(enable).await?;
        self.write_control(enable | self.bit("fault_reset")).await?;
        self.write_control(enable).await?;
        self.last = None;
        Ok(())
    }

    async fn read_status(&mut self) -> Result<AxisStatus, Error> {
        let mut words: Vec<(Table, u16, u16)> = Vec::new();
        for b in self.blocks.clone() {
            let w = self.read(b.table, b.address, b.quantity).await?;
            words.extend(
                w.into_iter()
                    .enumerate()
                    .map(|(k, w)| (b.table, b.address + k as u16, w)),
            );
        }
        let time_s = self.clock.now_s();
        let raw = |role: &str| -> Result<Vec<u16>, Error> {
            let r = self.reg(role)?;
            Ok((0..r.value_type.width())
                .filter_map(|k| {
                    words
                        .iter()
                        .find(|(t, a, _)| *t == r.table && *a == r.address + k)
                        .map(|(_, _, w)| *w)
                })
                .collect())
        };
        let garbled =
            |role: &str| self.err(ErrorKind::Garbled, format!("{role} could not be decoded"));
        let value = |role: &str| -> Result<f64, Error> {
            decode(&self.reg(role)?, self.map.drive.word_order, &raw(role)?)
                .ok_or_else(|| garbled(role))
        };
        // The status word and the fault code are bit patterns, not quantities: the raw word,
        // whatever type the map declares (the map checks they are 16-bit), so that bit 15 of
        // an "i16" word does not make a negative number that saturates to 0.
        let word = |role: &str| -> Result<u16, Error> {
            match raw(role)?[..] {
                [w] => Ok(w),
                _ => Err(garbled(role)),
            }
        };
        let status = word("status_word")?;
        let position_m = value("actual_position")?;
        let velocity_m_per_s = value("actual_velocity")?;
        let fault_code = u32::from(word("fault_code")?);
        let state = axis_state(&self.map, status, fault_code);
        let s = AxisStatus {
            plate: self.plate,
            position_m,
            velocity_m_per_s,
            state,
            time_s,
        };
        self.last = Some(s);
        Ok(s)
    }
}

/// What a status word says the drive is doing; a set fault bit outranks the rest, and carries
/// the fault code read with it.
fn axis_state(map: &DriveMap, status_word: u16, fault_code: u32) -> AxisState {
    let set = |name: &str| {
        map.status_bits
            .get(name)
            .is_some_and(|b| status_word & (1 << b) != 0)
    };
    if set("fault") {
        AxisState::Fault { code: fault_code }
    } else if !set("ready") {
        AxisState::Disabled
    } else if set("moving") {
        AxisState::Moving
    } else {
        AxisState::Idle
    }
}

/// The readback registers grouped into runs of consecutive addresses (gaps are not read:
/// many drives answer a read over an unmapped address with an exception).
fn readback_blocks(map: &DriveMap) -> Vec<Block> {
    let mut regs: Vec<Register> = READBACK
        .iter()
        .filter_map(|r| map.register(r).copied())
        .collect();
    regs.sort_by_key(|r| (r.table, r.address));
    let mut blocks: Vec<Block> = Vec::new();
    for r in regs {
        match blocks.last_mut() {
            Some(b)
                if b.table == r.table
                    && u32::from(b.address) + u32::from(b.quantity) == u32::from(r.address) =>
            {
                b.quantity += r.value_type.width();
            }
            _ => blocks.push(Block {
                table: r.table,
                address: r.address,
                quantity: r.value_type.width(),
            }),
        }
    }
    blocks
}

impl Axis for ModbusAxis {
    fn plate(&self) -> PlateId {
        self.plate
    }

    async fn status(&mut self) -> Result<AxisStatus, Error> {
        if let Some(s) = self.last
            && self.poll_interval_s > 0.0
            && self.clock.now_s() - s.time_s < self.poll_interval_s
        {
            return Ok(s);
        }
        self.read_status().await
    }

    async fn command(&mut self, command: AxisCommand) -> Result<(), Error> {
        // A new command makes any cached readback stale.
        let last = self.last.take();
        match command {
            AxisCommand::MoveTo {
                position_m,
                velocity_m_per_s,
                acceleration_m_per_s2,
            } => {
                if self.is_no_speed(velocity_m_per_s)? {
                    return self.stop().await;
                }
                self.start(position_m, velocity_m_per_s, acceleration_m_per_s2, false)
                    .await
            }
            AxisCommand::Velocity {
                velocity_m_per_s,
                acceleration_m_per_s2,
                ..
            } => {
                if self.is_no_speed(velocity_m_per_s)? {
                    return self.stop().await;
                }
                let now = self.clock.now_s();
                let s = match last {
                    Some(s) if now - s.time_s < 0.1 => s,
                    _ => self.read_status().await?,
                };
                let p = s.position_m + s.velocity_m_per_s * (now - s.time_s).max(0.0);
                let plan = motion::plan_command(
                    now,
                    p,
                    s.velocity_m_per_s,
                    &command,
                    self.limits.max_acceleration_m_per_s2,
                );
                self.start(
                    plan.final_position_m(),
                    velocity_m_per_s.abs(),
                    acceleration_m_per_s2,
                    false,
                )
                .await
            }
            AxisCommand::Stop => self.stop().await,
        }
    }

    fn runs_on_its_own(&self) -> bool {
        true
    }

    async fn enable(&mut self, enabled: bool) -> Result<(), Error> {
        self.last = None;
        self.write_control(if enabled { self.bit("enable") } else { 0 })
            .await
    }

    async fn reset_fault(&mut self) -> Result<(), Error> {
        self.clear_fault().await
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::shipped;

    #[test]
    fn a_set_fault_bit_outranks_the_rest_of_the_status_word() {
        // compact_servo: ready 15, moving 12, fault 3.
        let m = shipped("compact_servo.toml");
        assert_eq!(axis_state(&m, 0, 0), AxisState::Disabled);
        assert_eq!(axis_state(&m, 1 << 15, 0), AxisState::Idle);
        assert_eq!(axis_state(&m, 1 << 15 | 1 << 12, 0), AxisState::Moving);
        assert_eq!(
            axis_state(&m, 1 << 15 | 1 << 12 | 1 << 3, 0x8001),
            AxisState::Fault { code: 0x8001 }
        );
    }

    #[test]
    fn readbacks_are_read_in_contiguous_runs() {
        let g = readback_blocks(&shipped("generic_positioning.toml"));
        assert_eq!(
            g,
            vec![
                Block {
                    table: Table::Input,
                    address: 0,
                    quantity: 1
                },
                Block {
                    table: Table::Input,
                    address: 2,
                    quantity: 5
                },
            ]
        );
        let c = readback_blocks(&shipped("compact_servo.toml"));
        assert_eq!(
            c,
            vec![Block {
                table: Table::Holding,
                address: 100,
                quantity: 6
            }]
        );
    }
}
