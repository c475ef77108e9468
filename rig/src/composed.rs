//! A [`Rig`] assembled from four [`Axis`] drives and three [`LoadCell`]s: the one place that
//! turns readbacks into coherent samples and checks every command against the limits before it
//! reaches a drive. The simulators and the real backend are all built this way.
//!
//! A drive that runs on its own ([`Axis::runs_on_its_own`]: a separate device) is never sent a
//! whole motion: it gets the checked trajectory in bounded segments ([`crate::segments`]),
//! the first with the command and the next ones from [`Rig::sample`], which the control loop
//! calls every tick; when the loop or the link dies, the plate stops within the bound. A
//! velocity of exactly zero is a stop (drives refuse a profile velocity of 0).

use crate::calibration::TareRecord;
use crate::clock::Clock;
use crate::description::ValidRig;
use crate::error::{Error, ErrorKind};
use crate::geometry::BoxGeometry;
use crate::limits::{self, Limits};
use crate::motion::{self, Trajectory};
use crate::segments::{self, SegmentFeed};
use crate::traits::{Axis, LoadCell, Rig};
use crate::types::{
    AxisCommand, AxisSetpoint, AxisState, AxisStatus, LoadCellId, LoadCellReading, PlateCommand,
    PlateId, Sample, SpecimenMass,
};

/// How far a readback may be from the planned motion and still count as following it (m).
const PLAN_MATCH_TOLERANCE_M: f64 = 50e-6;

/// A rig made of separate drives and load cells.
#[derive(Debug)]
pub struct ComposedRig<A, L> {
    rig: ValidRig,
    limits: Limits,
    clock: Clock,
    /// In [`PlateId::ALL`] order.
    axes: [A; 4],
    /// In [`LoadCellId::ALL`] order.
    cells: [L; 3],
    /// What each plate was last commanded to follow: the checker needs the plates that are not
    /// re-commanded to keep their predicted motion.
    planned: [Trajectory; 4],
    setpoints: [AxisSetpoint; 4],
    /// Per plate, the checked motion still being fed to a drive that runs on its own.
    feeds: [Option<SegmentFeed>; 4],
    specimen: Option<SpecimenMass>,
    sequence: u64,
    /// The latest readbacks, reused by `apply` when fresh so a command costs no extra bus reads.
    last_status: Option<[AxisStatus; 4]>,
    calibration_ids: [String; 3],
    estopped: bool,
}

impl<A: Axis, L: LoadCell> ComposedRig<A, L> {
    /// Assemble a rig. `axes` in [`PlateId::ALL`] order, `cells` in [`LoadCellId::ALL`] order;
    /// the plates are assumed at rest at their current readback until the first sample.
    pub fn new(rig: ValidRig, clock: Clock, axes: [A; 4], cells: [L; 3]) -> Result<Self, Error> {
        for (i, a) in axes.iter().enumerate() {
            if a.plate() != PlateId::ALL[i] {
                return Err(Error::new(
                    ErrorKind::Other,
                    format!(
                        "axis {i} drives plate {}, expected {}",
                        a.plate(),
                        PlateId::ALL[i]
                    ),
                ));
            }
        }
        for (i, c) in cells.iter().enumerate() {
            if c.id() != LoadCellId::ALL[i] {
                return Err(Error::new(
                    ErrorKind::Other,
                    format!(
                        "load cell {i} is {}, expected {}",
                        c.id(),
                        LoadCellId::ALL[i]
                    ),
                ));
            }
        }
        let limits = Limits::from_rig(&rig);
        let home = rig.home_positions_m();
        let now = clock.now_s();
        let calibration_ids = rig.load_cells.clone().map(|(c, _)| c.calibration.id);
        Ok(ComposedRig {
            limits,
            planned: std::array::from_fn(|i| Trajectory::at_rest(now, home[i])),
            setpoints: std::array::from_fn(|i| AxisSetpoint {
                plate: PlateId::ALL[i],
                target_position_m: home[i],
                velocity_m_per_s: 0.0,
            }),
            feeds: [None; 4],
            rig,
            clock,
            axes,
            cells,
            specimen: None,
            sequence: 0,
            last_status: None,
            calibration_ids,
            estopped: false,
        })
    }

    /// The rig's limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The rig's clock.
    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// True while emergency-stopped.
    pub fn is_estopped(&self) -> bool {
        self.estopped
    }

    /// The drives, for backend-specific access (fault injection in simulators).
    pub fn axes_mut(&mut self) -> &mut [A; 4] {
        &mut self.axes
    }

    async fn read_axes(&mut self) -> Result<[AxisStatus; 4], Error> {
        let mut out = Vec::with_capacity(4);
        for a in &mut self.axes {
            out.push(a.status().await?);
        }
        let statuses: [AxisStatus; 4] = out
            .try_into()
            .map_err(|_| Error::new(ErrorKind::Other, "axis count changed"))?;
        self.last_status = Some(statuses);
        Ok(statuses)
    }

    async fn stop_all(&mut self) -> Result<(), Error> {
        let all = PlateId::ALL.map(|plate| PlateCommand {
            plate,
            command: AxisCommand::Stop,
        });
        self.stop_plates(&all).await
    }

    /// Stop the plates of `commands` (all stops), each even if another fails.
    async fn stop_plates(&mut self, commands: &[PlateCommand]) -> Result<(), Error> {
        let now = self.clock.now_s();
        let mut first_err = None;
        let statuses = self.last_status;
        for (i, a) in self.axes.iter_mut().enumerate() {
            if !commands.iter().any(|c| c.plate.index() == i) {
                continue;
            }
            // Send to every axis even if one fails: stopping the others matters more.
            if let Err(e) = a.command(AxisCommand::Stop).await {
                first_err.get_or_insert(e);
            }
            let (p, v) = statuses.map_or((self.planned[i].state_at(now).0, 0.0), |s| {
                (s[i].position_m, s[i].velocity_m_per_s)
            });
            let lim = self.limits.plates[i];
            self.feeds[i] = None;
            self.planned[i] = motion::plan_stop(now, p, v, lim.max_acceleration_m_per_s2);
            self.setpoints[i].target_position_m = self.planned[i].final_position_m();
            self.setpoints[i].velocity_m_per_s = 0.0;
        }
        first_err.map_or(Ok(()), Err)
    }

    /// Send the next segment of every motion still being fed, each plate whose end moved.
    async fn feed_segments(&mut self) -> Result<(), Error> {
        let now = self.clock.now_s();
        for i in 0..4 {
            let Some(feed) = self.feeds[i].as_mut() else {
                continue;
            };
            // Where the plate is now, from its last readback: no segment ends further than the
            // bound ahead of it, even when it has fallen behind its trajectory.
            let plate_now_m = self.last_status.map(|s| {
                let a = s[i];
                a.position_m + a.velocity_m_per_s * (now - a.time_s).max(0.0)
            });
            let max_lead_m = segments::run_on_bound_m(&self.limits.plates[i]);
            if let Some(segment) = feed.next(&self.planned[i], now, plate_now_m, max_lead_m)
                && let Err(e) = self.axes[i].command(segment).await
            {
                self.stop_feeding(i, now);
                return Err(e);
            }
            if feed.is_complete() {
                self.feeds[i] = None;
            }
        }
        Ok(())
    }

    /// Feed plate `i` no more: its drive stops at the end of the last segment it took, and
    /// that is its motion now (a part of the checked one).
    fn stop_feeding(&mut self, i: usize, now_s: f64) {
        let Some(feed) = self.feeds[i].take() else {
            return;
        };
        let (p, v) = self.planned[i].state_at(now_s);
        let (speed, accel) = feed.profile();
        self.planned[i] = motion::plan_move(now_s, p, v, feed.sent_end_m(), speed, accel);
        self.setpoints[i].target_position_m = feed.sent_end_m();
    }

    /// What goes to plate `i`'s drive for an accepted command with trajectory `checked`: the
    /// first segment for a drive that runs on its own (and the feed of the rest), else the
    /// command itself.
    fn to_drive(
        &self,
        i: usize,
        command: AxisCommand,
        checked: &Trajectory,
        now_s: f64,
    ) -> (AxisCommand, Option<SegmentFeed>) {
        if !self.axes[i].runs_on_its_own() {
            return (command, None);
        }
        match SegmentFeed::start(&command, checked, now_s) {
            Some((feed, first)) => (first, (!feed.is_complete()).then_some(feed)),
            None => (command, None),
        }
    }
}

/// A velocity of exactly zero asks for no motion: it is sent as the stop it is.
fn zero_speed_as_stop(c: &PlateCommand) -> PlateCommand {
    if let AxisCommand::Velocity {
        velocity_m_per_s, ..
    } = c.command
        && velocity_m_per_s == 0.0
    {
        return PlateCommand {
            plate: c.plate,
            command: AxisCommand::Stop,
        };
    }
    *c
}

impl<A: Axis, L: LoadCell> Rig for ComposedRig<A, L> {
    fn description(&self) -> &ValidRig {
        &self.rig
    }

    async fn sample(&mut self) -> Result<Sample, Error> {
        // Keep the moving plates fed first: the control loop calls this every tick, and a
        // drive must get its next segment before it brakes at the end of the last.
        self.feed_segments().await?;
        let axes = self.read_axes().await?;
        let mut readings: Vec<LoadCellReading> = Vec::with_capacity(3);
        for c in &mut self.cells {
            readings.push(c.read().await?);
        }
        let load_cells: [LoadCellReading; 3] = readings
            .try_into()
            .map_err(|_| Error::new(ErrorKind::Other, "load cell count changed"))?;
        for (i, r) in load_cells.iter().enumerate() {
            if r.calibration_id != self.calibration_ids[i] {
                self.calibration_ids[i].clone_from(&r.calibration_id);
            }
        }
        let geometry = BoxGeometry::new(axes.map(|a| a.position_m), self.rig.lz_m());
        let wrenches = [
            load_cells[0].wrench,
            load_cells[1].wrench,
            load_cells[2].wrench,
        ];
        let derived = geometry.derive(&wrenches, self.specimen);
        let sample = Sample {
            sequence: self.sequence,
            time_s: self.clock.now_s(),
            axes,
            setpoints: self.setpoints,
            load_cells,
            derived,
        };
        self.sequence += 1;
        Ok(sample)
    }

    async fn apply(&mut self, commands: &[PlateCommand]) -> Result<(), Error> {
        let commands: Vec<PlateCommand> = commands.iter().map(zero_speed_as_stop).collect();
        let commands = commands.as_slice();
        let all_stops = commands
            .iter()
            .all(|c| matches!(c.command, AxisCommand::Stop));
        if self.estopped && !all_stops {
            return Err(Error::new(
                ErrorKind::EmergencyStopped,
                "the rig is emergency-stopped: reset it before commanding motion",
            ));
        }

        let now = self.clock.now_s();
        let max_age_s = 2.0 / self.rig.description.control.control_rate_hz;
        let statuses = match self.last_status {
            Some(s) if s.iter().all(|a| now - a.time_s <= max_age_s) => s,
            _ => match self.read_axes().await {
                Ok(s) => s,
                // Stops need no readback: when a plate cannot be read (a lost link), still
                // stop every plate that can be reached, then report why the rest could not.
                Err(e) if all_stops => {
                    let _ = self.stop_plates(commands).await;
                    return Err(e);
                }
                Err(e) => return Err(e),
            },
        };
        for c in commands {
            if matches!(c.command, AxisCommand::Stop) {
                continue;
            }
            match statuses[c.plate.index()].state {
                AxisState::Fault { code } => {
                    return Err(Error::new(
                        ErrorKind::Fault,
                        format!(
                            "plate {}: drive reports fault {}; reset it before moving",
                            c.plate,
                            crate::types::FaultCode(code)
                        ),
                    )
                    .with_plate(c.plate));
                }
                AxisState::Disabled => {
                    return Err(Error::new(
                        ErrorKind::Fault,
                        format!("plate {}: drive is disabled", c.plate),
                    )
                    .with_plate(c.plate));
                }
                AxisState::Idle | AxisState::Moving => {}
            }
        }
        // Plan from where each plate is *now*: the planned motion when the readback agrees
        // with it (exact for simulators, and free of readback noise), else the readback
        // extrapolated to now.
        let states: [(f64, f64); 4] = std::array::from_fn(|i| {
            let s = statuses[i];
            let (planned_p, _) = self.planned[i].state_at(s.time_s);
            if (planned_p - s.position_m).abs() <= PLAN_MATCH_TOLERANCE_M {
                self.planned[i].state_at(now)
            } else {
                (
                    s.position_m + s.velocity_m_per_s * (now - s.time_s).max(0.0),
                    s.velocity_m_per_s,
                )
            }
        });
        // A plate at rest by its plan but elsewhere by its readback is where the readback says
        // (its last stop was planned on readbacks that were wrong, or it was moved by hand):
        // the interlock checks the plates that are not re-commanded from there.
        let current: [Trajectory; 4] = std::array::from_fn(|i| {
            let s = statuses[i];
            let (planned_p, _) = self.planned[i].state_at(s.time_s);
            if !self.planned[i].is_moving_at(now)
                && (planned_p - s.position_m).abs() > PLAN_MATCH_TOLERANCE_M
            {
                Trajectory::at_rest(now, states[i].0)
            } else {
                self.planned[i].clone()
            }
        });
        let accepted = limits::accept(&self.limits, now, &current, &states, commands)?;
        let extra: Vec<PlateCommand> = accepted
            .also_stopped
            .iter()
            .map(|&plate| PlateCommand {
                plate,
                command: AxisCommand::Stop,
            })
            .collect();
        let mut first_err = None;
        for c in commands.iter().chain(&extra) {
            let i = c.plate.index();
            let (to_drive, feed) = self.to_drive(i, c.command, &accepted.trajectories[i], now);
            if let Err(e) = self.axes[i].command(to_drive).await {
                // Whatever the plate was fed before, it is fed no more: it stops within the
                // bound. A stop goes to every plate even if one fails; any other command stops
                // at the first failure.
                self.stop_feeding(i, now);
                if !all_stops {
                    return Err(e);
                }
                first_err.get_or_insert(e);
                continue;
            }
            // The drive has this motion now: feed it (the plates sent before a failure too).
            self.feeds[i] = feed;
            self.planned[i] = accepted.trajectories[i].clone();
        }
        if let Some(e) = first_err {
            return Err(e);
        }
        for (i, changed) in accepted.changed.iter().enumerate() {
            if *changed {
                let velocity = commands
                    .iter()
                    .find(|c| c.plate.index() == i)
                    .map_or(0.0, |c| match c.command {
                        AxisCommand::MoveTo {
                            position_m,
                            velocity_m_per_s,
                            ..
                        } => velocity_m_per_s.copysign(position_m - states[i].0),
                        AxisCommand::Velocity {
                            velocity_m_per_s, ..
                        } => velocity_m_per_s,
                        AxisCommand::Stop => 0.0,
                    });
                self.setpoints[i] = AxisSetpoint {
                    plate: PlateId::ALL[i],
                    target_position_m: accepted.trajectories[i].final_position_m(),
                    velocity_m_per_s: velocity,
                };
            }
        }
        self.planned = accepted.trajectories;
        Ok(())
    }

    async fn emergency_stop(&mut self) -> Result<(), Error> {
        self.estopped = true;
        self.stop_all().await
    }

    async fn reset(&mut self) -> Result<(), Error> {
        self.estopped = false;
        // Clear the drive faults that can be cleared; one that cannot stays visible in the
        // readback and keeps its plate from moving.
        let mut first_err = None;
        for a in &mut self.axes {
            if let Err(e) = a.reset_fault().await {
                first_err.get_or_insert(e);
            }
        }
        self.last_status = None;
        first_err.map_or(Ok(()), Err)
    }

    async fn tare(&mut self, cells: &[LoadCellId]) -> Result<Vec<(LoadCellId, TareRecord)>, Error> {
        let mut out = Vec::new();
        for &id in cells {
            let record = self.cells[id.index()].tare().await?;
            out.push((id, record));
        }
        Ok(out)
    }

    fn set_specimen(&mut self, specimen: Option<SpecimenMass>) {
        self.specimen = specimen;
    }

    fn calibration_ids(&self) -> [String; 3] {
        self.calibration_ids.clone()
    }
}
