//! The twin's specimen: a DEM slice in the x–z plane whose side walls follow the x plates.
//!
//! **Geometry.** DEM x is the rig's x (the compaction direction), DEM y the rig's z. The
//! slice's left and right walls track the x− and x+ plates scaled by strain:
//! `wall = wall₀ + (plate − plate₀) · s`, `s = W₀ / Lx₀` (slice width over box length at
//! filling), so the slice sees the same ε_x(t) as the box. Bottom and top are fixed (the rig's
//! fixed z plates). The y plates are outside the slice (plane strain, see below).
//!
//! **Why pistons.** Rigid discs store no elastic energy: a packing between two position-driven
//! walls at rest carries *any* wall force from zero to its yield load, and contact dynamics
//! returns zero. So the side walls are pistons (a mass, a stress pushing inward, as in the
//! paper's compaction) and the twin servoes their common stress so that the slice's width
//! follows the plates: while the plates compact, the stress rises until the packing yields at
//! the plates' pace — the stress of the paper's stress-controlled compaction at that density; at
//! a hold it stays (the packing is static under it, as a real powder keeps its elastic load);
//! when the plates retract it decays, as a rigid-plastic packing unloads. The pistons may not
//! follow a plate faster than the packing yields, never further than it (the servo is bounded).
//!
//! **Time.** Quasi-static: the slice is updated at most every `update_interval_s` of rig time.
//! An update moves the target width in steps of at most `wall_step_radii`, servoing every step,
//! then adds up to `relax_steps` steps while the slice still moves. Rig time and DEM time are
//! unrelated; what matters is the wall travel per DEM step. Between updates the cells read the
//! last one.
//!
//! **Loads.** Wall reactions are averaged over the steps of an update. A side plate reads
//! σx = F_wall / H (a 2D stress) · σ0 over its face Ly · Lz; the bottom σz = F_bottom / W · σ0
//! over Lx · Ly. Moments come from the centre of pressure of the wall's contacts (mapped from
//! the slice to the plate) about the cell centre; shear from the tangential reactions. σy is
//! modelled: ν (σx + σz) with ν = `plane_strain_ratio`.

use std::time::Instant;

use biax_dem::wall::Side;
use biax_dem::world::World;
use serde::{Deserialize, Serialize};

use crate::config::TwinConfig;
use crate::loads::{CellLoads, FaceLoad};
use crate::prepare::{PreparationReport, PreparedSlice};
use crate::units::TwinUnits;
use biax_rig::types::{PlateId, SpecimenMass, Wrench5};
use biax_sim::specimen::BoxState;

/// Kinetic energy per disc below which the slice counts as at rest (F_C · r): the scaled
/// static threshold of the DEM core.
const REST_KINETIC_ENERGY_PER_DISC: f64 = 1e-8;

/// Servo gain: log-change of the piston stress per step per radius of width error.
const SERVO_GAIN_PER_RADIUS: f64 = 5.0;
/// Largest rise of the piston stress in one step (log, ×1.05): slow enough not to overshoot a
/// packing's yield by much before it gives.
const SERVO_MAX_LOG_RISE: f64 = 0.05;
/// Largest fall of the piston stress in one step while compacting with the pistons at their
/// plates (log, ×0.995): the stress eases down to what the packing needs at the plates' pace.
const SERVO_MAX_LOG_EASE: f64 = 0.005;
/// Largest fall of the piston stress in one step on unloading (log, ×0.82).
const SERVO_MAX_LOG_FALL: f64 = 0.2;
/// The smallest piston stress (F_C / r): the pistons always rest on the packing, gently
/// (x = 10⁵, far below any stress that compacts a cohesive packing).
const SERVO_FLOOR_STRESS: f64 = 1e-5;
/// The largest piston stress (F_C / r, 100 σ0): a jammed slice cannot follow the plates at any
/// stress; beyond this the cells read what the packing returns and the supervisor's force
/// limits take over.
const SERVO_MAX_STRESS: f64 = 100.0;
/// The lag behind the plates the servo keeps while they compact (radii).
const SERVO_LAG_RADII: f64 = 0.01;
/// A width error below this (radii) needs no relaxation steps when the slice is at rest.
const SERVO_TOLERANCE_RADII: f64 = 1e-3;

/// Counters of the twin, for benchmarks and the operator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TwinStats {
    /// Slice updates.
    pub updates: u64,
    /// DEM steps.
    pub dem_steps: u64,
    /// Local contact solves.
    pub contact_updates: u64,
    /// Wall time spent in the DEM (s).
    pub dem_wall_time_s: f64,
    /// Whether the last update ended with the slice at rest.
    pub at_rest: bool,
    /// Largest y strain seen since filling: the slice does not see it (plane strain).
    pub max_abs_strain_y: f64,
}

/// Reactions of one wall averaged over an update (DEM units).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct WallMean {
    /// Force on the wall, [x, y].
    force: [f64; 2],
    /// Normal force, positive in compression.
    normal: f64,
    /// Moment whose ratio to the force along the wall's normal is the centre of pressure.
    moment: f64,
    /// Coordinate of the centre of pressure along the wall (y for side walls, x for the
    /// bottom), or NaN without load.
    centre: f64,
}

/// The 2D slice in the simulated box (`twin.dim = 2`).
#[derive(Debug)]
pub struct SliceSpecimen {
    world: World,
    units: TwinUnits,
    config: TwinConfig,
    report: PreparationReport,
    mass: SpecimenMass,
    walls: [usize; 4],
    /// Left and right wall positions when the specimen was filled (DEM length).
    sides0: [f64; 2],
    height: f64,
    last_update_s: Option<f64>,
    last_target_width: Option<f64>,
    last_side_targets: Option<[f64; 2]>,
    /// The stress on both side pistons (F_C / r).
    piston_stress: f64,
    means: [WallMean; 4],
    stats: TwinStats,
    last_error: Option<String>,
}

const LEFT: usize = 0;
const RIGHT: usize = 1;
const BOTTOM: usize = 2;

impl SliceSpecimen {
    /// A specimen from a prepared slice.
    pub fn new(
        slice: PreparedSlice,
        config: TwinConfig,
        particle_density_kg_per_m3: f64,
    ) -> Result<Self, String> {
        let PreparedSlice { world, report } = slice;
        let find = |side: Side| {
            world
                .wall_on(side)
                .ok_or_else(|| format!("the twin's slice has no {side:?} wall"))
        };
        let walls = [
            find(Side::Left)?,
            find(Side::Right)?,
            find(Side::Bottom)?,
            find(Side::Top)?,
        ];
        let height = world.box_height().ok_or("the twin's slice has no height")?;
        Ok(SliceSpecimen {
            sides0: [
                world.walls[walls[LEFT]].position,
                world.walls[walls[RIGHT]].position,
            ],
            height,
            units: report.units,
            mass: SpecimenMass {
                mass_kg: report.mass_kg,
                particle_density_kg_per_m3,
            },
            report,
            world,
            config,
            walls,
            last_update_s: None,
            last_target_width: None,
            last_side_targets: None,
            piston_stress: 0.0,
            means: [WallMean::default(); 4],
            stats: TwinStats::default(),
            last_error: None,
        })
    }

    /// The slice now.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The unit conversion.
    pub fn units(&self) -> &TwinUnits {
        &self.units
    }

    /// What the preparation did.
    pub fn report(&self) -> &PreparationReport {
        &self.report
    }

    /// The last DEM failure, if any (the cells then read NaN).
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// The servo: the side pistons' stress (F_C / r), the slice's width and the width the
    /// plates set (DEM length).
    pub fn servo(&self) -> (f64, f64, f64) {
        let w = &self.world.walls;
        (
            self.piston_stress,
            w[self.walls[RIGHT]].position - w[self.walls[LEFT]].position,
            self.last_target_width.unwrap_or(f64::NAN),
        )
    }

    /// The normal forces on the slice's x− and x+ walls, filtered as the cells read them, in
    /// newtons on a plate of the box in `geometry` (the x− plate carries no cell on the rig).
    pub fn side_forces_n(&self, geometry: &biax_rig::geometry::BoxGeometry) -> [f64; 2] {
        let f = self.units.sigma0_pa / self.height * geometry.ly_m() * geometry.lz_m;
        [self.means[LEFT].normal * f, self.means[RIGHT].normal * f]
    }

    /// Counters.
    pub fn stats(&self) -> TwinStats {
        self.stats
    }

    /// The powder in the box: the slice's solid fraction × the box volume × particle density.
    pub fn mass(&self) -> SpecimenMass {
        self.mass
    }

    /// The slice's solid fraction now.
    pub fn solid_fraction(&self) -> f64 {
        let a: f64 = self
            .world
            .discs
            .radius
            .iter()
            .map(|r| std::f64::consts::PI * r * r)
            .sum();
        a / (self.world.box_width().unwrap_or(1.0) * self.height)
    }

    /// Where the side walls should be for the plates in `state` (DEM length).
    fn targets(&self, state: &BoxState<'_>) -> [f64; 2] {
        let f = &state.filled_positions_m;
        let lx0 = f[PlateId::XPlus.index()] - f[PlateId::XMinus.index()];
        let s = (self.sides0[1] - self.sides0[0]) / lx0;
        let p = &state.geometry.positions_m;
        [
            self.sides0[0] + (p[PlateId::XMinus.index()] - f[PlateId::XMinus.index()]) * s,
            self.sides0[1] + (p[PlateId::XPlus.index()] - f[PlateId::XPlus.index()]) * s,
        ]
    }

    /// Servo the side pistons so the slice's width follows the plates to `targets`, relax, and
    /// average the reactions.
    fn update(&mut self, targets: [f64; 2]) -> Result<(), String> {
        let start = Instant::now();
        let width_of = |w: &World, walls: &[usize; 4]| {
            w.walls[walls[RIGHT]].position - w.walls[walls[LEFT]].position
        };
        let target_end = targets[1] - targets[0];
        let target_start = self.last_target_width.unwrap_or(target_end);
        self.last_target_width = Some(target_end);
        let travel = (target_end - target_start).abs();
        let n_discs = self.world.discs.len().max(1) as f64;
        let error_now = width_of(&self.world, &self.walls) - target_end;
        let at_rest = self.world.kinetic_energy() / n_discs < REST_KINETIC_ENERGY_PER_DISC;
        let steps_planned = if travel > 1e-12 {
            (travel / self.config.wall_step_radii).ceil() as u64
        } else if !at_rest || error_now > SERVO_TOLERANCE_RADII {
            u64::from(self.config.relax_steps)
        } else {
            0
        };
        let mut sums = [[0.0f64; 4]; 4];
        let dt = self.world.solver.time_step;
        let height = self.height;
        let side_targets_start = self.last_side_targets.unwrap_or(targets);
        self.last_side_targets = Some(targets);
        for step in 0..steps_planned {
            let f = (step + 1) as f64 / steps_planned as f64;
            let target = target_start + (target_end - target_start) * f;
            // The servo, only while the plates move. Compacting: a slice wider than the plates
            // allow (the pistons lag by more than a hair) needs more stress; a piston at its
            // plate is held by it, so the loading curve follows the packing's yield
            // envelope, as a stress-controlled compaction gives it; it eases down slowly while the
            // pistons keep up, so it stays near what the packing needs. Retracting: the stress
            // decays with the gap the plates open (a rigid-plastic packing unloads at once).
            // Multiplicative, so it works the same over decades of stress; bounded per step.
            let error = width_of(&self.world, &self.walls) - target;
            let log_change = if target_end < target_start {
                (SERVO_GAIN_PER_RADIUS * (error - SERVO_LAG_RADII))
                    .clamp(-SERVO_MAX_LOG_EASE, SERVO_MAX_LOG_RISE)
            } else if target_end > target_start {
                (SERVO_GAIN_PER_RADIUS * error).clamp(-SERVO_MAX_LOG_FALL, 0.0)
            } else {
                0.0
            };
            self.piston_stress = (self.piston_stress.max(SERVO_FLOOR_STRESS) * log_change.exp())
                .min(SERVO_MAX_STRESS);
            for k in [LEFT, RIGHT] {
                let w = self.walls[k];
                self.world
                    .set_piston_stress(w, self.piston_stress)
                    .map_err(|e| format!("twin: {e}"))?;
                // While the plates move, each is a stop: a piston never gets further into the
                // box than its plate, nor moves inward faster than it.
                let t0 = side_targets_start[k];
                let t_now = t0 + (targets[k] - t0) * f;
                let t_prev = t0 + (targets[k] - t0) * (step as f64 / steps_planned as f64);
                let inward = if k == LEFT { 1.0 } else { -1.0 };
                let plate_speed_in = inward * (t_now - t_prev) / dt;
                let wall = &mut self.world.walls[w];
                let room = inward * (t_now - wall.position);
                let max_in = (room / dt)
                    .max(0.0)
                    .min(plate_speed_in.max(0.0) + room.max(0.0) / dt);
                // The step adds the stress's impulse before the contacts: leave room for it.
                let push_in = match wall.kind {
                    biax_dem::wall::WallKind::Piston { mass, stress } => {
                        dt * stress * height / mass
                    }
                    _ => 0.0,
                };
                // At a hold the pistons are pure stress-controlled pistons: the packing carries
                // their stress (a stop there would take the load off the packing).
                if travel > 1e-12 && inward * wall.velocity + push_in > max_in {
                    wall.velocity = inward * (max_in - push_in);
                }
            }
            let st = self
                .world
                .step()
                .map_err(|e| format!("twin: DEM step: {e}"))?;
            self.stats.contact_updates += st.contact_updates;
            for (i, &w) in self.walls.iter().enumerate() {
                let f = self.world.wall_forces(w);
                let p = self.world.walls[w].position;
                // Moment about the point of the wall plane at the origin of its own axis: its
                // ratio to the force is the centre of pressure along the wall.
                let m = if self.world.walls[w].side.is_vertical() {
                    -f.moment_about([p, 0.0])
                } else {
                    f.moment_about([0.0, p])
                };
                sums[i][0] += f.force[0];
                sums[i][1] += f.force[1];
                sums[i][2] += f.normal_force;
                sums[i][3] += m;
            }
        }
        self.stats.at_rest = self.world.kinetic_energy() / n_discs < REST_KINETIC_ENERGY_PER_DISC;
        if steps_planned > 0 {
            let n = steps_planned as f64;
            // The cells low-pass the reactions (a first-order filter of time constant
            // `load_filter_s`): a rigid packing yields in bursts, and a load cell with its
            // amplifier averages them as the membrane and grease do on the rig.
            let alpha = 1.0 - (-self.config.update_interval_s / self.config.load_filter_s).exp();
            for (i, s) in sums.iter().enumerate() {
                let side_wall = i < 2;
                let m = &mut self.means[i];
                m.force[0] += alpha * (s[0] / n - m.force[0]);
                m.force[1] += alpha * (s[1] / n - m.force[1]);
                m.normal += alpha * (s[2] / n - m.normal);
                m.moment += alpha * (s[3] / n - m.moment);
                // Side walls: Σ y f_x = −M; the bottom: Σ x f_y = M.
                let along = if side_wall { m.force[0] } else { m.force[1] };
                m.centre = if along.abs() > 1e-12 {
                    m.moment / along
                } else {
                    f64::NAN
                };
            }
        }
        self.stats.updates += 1;
        self.stats.dem_steps += steps_planned;
        self.stats.dem_wall_time_s += start.elapsed().as_secs_f64();
        Ok(())
    }

    /// What the cells need of the last update (cheap to copy: the threaded twin publishes it).
    pub fn snapshot(&self) -> LoadSnapshot {
        LoadSnapshot {
            means: self.means,
            height: self.height,
            width: self.world.box_width().unwrap_or(1.0),
            left_wall: self.world.walls[self.walls[LEFT]].position,
            top_wall: self.world.walls[self.walls[3]].position,
            sigma0_pa: self.units.sigma0_pa,
            plane_strain_ratio: self.config.plane_strain_ratio,
            failed: self.last_error.is_some(),
        }
    }
}

/// The slice's averaged reactions and extent after an update: all the cells read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadSnapshot {
    means: [WallMean; 4],
    height: f64,
    width: f64,
    left_wall: f64,
    top_wall: f64,
    sigma0_pa: f64,
    plane_strain_ratio: f64,
    failed: bool,
}

impl LoadSnapshot {
    /// The loads on the three cells, in the box of `state`. A failed DEM reads NaN, which the
    /// supervisor's force limits turn into a fault naming the cell.
    pub fn loads(&self, state: &BoxState<'_>) -> [Wrench5; 3] {
        self.face_loads().wrenches(state)
    }

    /// The slice's reactions as loads on the box's faces (the mapping onto the plates is the
    /// 3D cell's, [`CellLoads::wrenches`]): a side wall's stress is its force over the slice
    /// height, the bottom's over its width, both × σ0; the centres of pressure are fractions of
    /// the slice's height (side walls) and width (bottom), kept on the plate; the slice has no y
    /// direction, so σy is ν (mean σx + σz) with its centre at the face's.
    pub fn face_loads(&self) -> CellLoads {
        let (h, width, s0) = (self.height, self.width, self.sigma0_pa);
        let fraction = |centre: f64, from: f64, extent: f64| {
            if centre.is_finite() {
                ((centre - from) / extent - 0.5).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        };
        let side = |k: usize| {
            let m = &self.means[k];
            FaceLoad {
                stress_pa: m.normal / h * s0,
                // Shear along the rig's z (DEM y), with the sign of the force on the plate.
                shear_pa: [0.0, m.force[1] / h * s0],
                centre: [0.0, fraction(m.centre, self.top_wall - h, h)],
            }
        };
        let b = &self.means[BOTTOM];
        // On the plate, whatever the ratio of a burst's moment to its force gives: a centre of
        // pressure off the plate made moments the rig's geometry cannot (LC1 read 279 N·m,
        // range 50, on a 600-disc slice).
        let bottom = FaceLoad {
            stress_pa: b.normal / width * s0,
            shear_pa: [b.force[0] / width * s0, 0.0],
            centre: [fraction(b.centre, self.left_wall, width), 0.0],
        };
        let x = [side(LEFT), side(RIGHT)];
        let sigma_y = FaceLoad {
            stress_pa: self.plane_strain_ratio
                * (0.5 * (x[0].stress_pa + x[1].stress_pa) + bottom.stress_pa),
            ..FaceLoad::default()
        };
        CellLoads {
            x,
            y: [sigma_y; 2],
            bottom,
            failed: self.failed,
        }
    }
}

impl SliceSpecimen {
    /// Whether an update is due at rig time `time_s`.
    pub fn due(&self, time_s: f64) -> bool {
        self.last_update_s
            .is_none_or(|t| time_s - t >= self.config.update_interval_s - 1e-9)
    }

    /// Update the slice for the box in `state` (a DEM failure is kept in [`Self::last_error`]
    /// and makes the cells read NaN).
    pub fn advance(&mut self, state: &BoxState<'_>) {
        if self.last_error.is_some() {
            return;
        }
        self.last_update_s = Some(state.time_s);
        self.stats.max_abs_strain_y = self.stats.max_abs_strain_y.max(state.strains()[1].abs());
        let targets = self.targets(state);
        if let Err(e) = self.update(targets) {
            self.last_error = Some(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use biax_rig::geometry::BoxGeometry;
    use biax_rig::types::LoadCellLocation;

    /// A burst whose moment-to-force ratio puts the bottom's centre of pressure far off the
    /// plate still reads a centre on the plate: |M| ≤ F × the largest plate coordinate.
    #[test]
    fn the_bottom_s_centre_of_pressure_stays_on_the_plate() {
        let bottom = WallMean {
            force: [0.0, 1.0],
            normal: 1.0,
            moment: 500.0,
            centre: 500.0,
        };
        let snap = LoadSnapshot {
            means: [
                WallMean::default(),
                WallMean::default(),
                bottom,
                WallMean::default(),
            ],
            height: 50.0,
            width: 100.0,
            left_wall: 0.0,
            top_wall: 50.0,
            sigma0_pa: 1e5,
            plane_strain_ratio: 0.3,
            failed: false,
        };
        let positions = [-0.05, 0.05, -0.065, 0.065];
        let state = BoxState {
            geometry: BoxGeometry::new(positions, 0.0365),
            filled_positions_m: positions,
            locations: &[
                LoadCellLocation::Bottom,
                LoadCellLocation::Plate(PlateId::XPlus),
                LoadCellLocation::Plate(PlateId::YPlus),
            ],
            time_s: 0.0,
        };
        let w = snap.loads(&state)[0];
        let x = -w.moment_2_nm / w.normal_force_n;
        assert!(w.normal_force_n > 0.0);
        assert!(
            (-0.05..=0.05).contains(&x),
            "centre of pressure at x = {x} m"
        );
    }
}
