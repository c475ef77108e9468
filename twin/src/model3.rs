//! The 3D cell (`twin.dim = 3`): a representative cell of spheres whose four side walls follow
//! the four plates, bottom and top fixed; all three load cells read the walls' reactions.
//!
//! **Geometry.** DEM axes are the rig's. Each side wall tracks its plate scaled by strain:
//! `wall = wall₀ + (plate − plate₀) · s_a`, `s_a = W₀_a / L₀_a` per axis, so the cell sees the
//! box's ε_x(t) and ε_y(t), the volume-preserving εx = −εy cycle included.
//!
//! **Why pistons, and the servo.** As in the 2D slice (`model`): rigid spheres store no
//! elastic energy, so a position-driven wall at rest reads zero. Each pair of opposite walls is
//! a pair of pistons with a common stress, servoed per axis so that the pair's width follows
//! its plates: while its plates close in, the stress rises until the packing yields at their
//! pace; each plate is a stop its piston can neither pass nor outrun; while its plates open,
//! the stress decays. An axis whose plates stand still while the other axis moves is held at
//! its width the same way (stops, and a stress that rises when the packing pushes its walls
//! outward): that is how σy arises in a uniaxial x compaction, simulated, not modelled. When
//! no plate moves, the pistons keep their stresses (the packing static under them).
//!
//! **Loads.** Per wall, the reactions of each step are summed (force, normal force, and the
//! normal-force-weighted contact points, whose ratio is the centre of pressure), averaged over
//! the steps of an update and low-passed with `load_filter_s`. A face's stress is its normal
//! force over the cell's face area × σ0 (F_C / r²); the centre of pressure is kept as a
//! fraction of the face, so a moment is never larger than the force × half the plate, as on
//! the rig (see [`crate::loads`]).

use std::time::Instant;

use biax_dem::sphere::SphereWorld;
use biax_dem::wall::WallKind;
use biax_rig::types::{PlateId, SpecimenMass};
use biax_sim::specimen::BoxState;

use crate::config::TwinConfig;
use crate::loads::{CellLoads, FaceLoad};
use crate::model::TwinStats;
use crate::prepare::PreparationReport;
use crate::prepare3::{CELL_FACES, PreparedCell, solid_fraction};
use crate::units::TwinUnits;

/// The servo of the 2D slice, per axis (see `model` for the reasons of each bound).
const SERVO_GAIN_PER_RADIUS: f64 = 5.0;
const SERVO_MAX_LOG_RISE: f64 = 0.05;
const SERVO_MAX_LOG_EASE: f64 = 0.005;
const SERVO_MAX_LOG_FALL: f64 = 0.2;
const SERVO_FLOOR_STRESS: f64 = 1e-5;
const SERVO_MAX_STRESS: f64 = 100.0;
const SERVO_LAG_RADII: f64 = 0.01;
const SERVO_TOLERANCE_RADII: f64 = 1e-3;
/// Kinetic energy per sphere below which the cell counts as at rest (F_C · r).
const REST_KINETIC_ENERGY_PER_SPHERE: f64 = 1e-8;

/// The plates the four side walls follow, in the order of [`CELL_FACES`].
const PLATES: [PlateId; 4] = [
    PlateId::XMinus,
    PlateId::XPlus,
    PlateId::YMinus,
    PlateId::YPlus,
];

/// One wall's reactions, summed over steps or low-passed (DEM units).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct FaceSums {
    /// Force on the wall.
    force: [f64; 3],
    /// Normal force, positive in compression.
    normal: f64,
    /// Σ f_n · contact point along the face's two plane axes.
    first_moment: [f64; 2],
}

impl FaceSums {
    fn add(&mut self, o: &FaceSums, weight: f64) {
        for k in 0..3 {
            self.force[k] += weight * o.force[k];
        }
        self.normal += weight * o.normal;
        self.first_moment[0] += weight * o.first_moment[0];
        self.first_moment[1] += weight * o.first_moment[1];
    }
}

/// The 3D cell in the simulated box.
#[derive(Debug)]
pub struct CellSpecimen {
    world: SphereWorld,
    /// Index in `world.walls` of each face of [`CELL_FACES`].
    walls: [usize; 6],
    units: TwinUnits,
    config: TwinConfig,
    report: PreparationReport,
    mass: SpecimenMass,
    /// Side wall positions at filling (DEM length).
    sides0: [f64; 4],
    last_update_s: Option<f64>,
    last_targets: Option<[f64; 4]>,
    /// The stress on the x pair and on the y pair (F_C / r²).
    piston_stress: [f64; 2],
    filtered: [FaceSums; 6],
    stats: TwinStats,
    last_error: Option<String>,
}

impl CellSpecimen {
    /// A specimen from a prepared cell.
    pub fn new(
        cell: PreparedCell,
        config: TwinConfig,
        particle_density_kg_per_m3: f64,
    ) -> Result<Self, String> {
        let PreparedCell {
            world,
            walls,
            report,
        } = cell;
        for (k, face) in CELL_FACES.into_iter().enumerate() {
            if world.walls.get(walls[k]).map(|w| w.face) != Some(face) {
                return Err(format!(
                    "the twin's cell has no {face:?} wall at {}",
                    walls[k]
                ));
            }
        }
        Ok(CellSpecimen {
            sides0: [0, 1, 2, 3].map(|k| world.walls[walls[k]].position),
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
            last_targets: None,
            piston_stress: [0.0; 2],
            filtered: [FaceSums::default(); 6],
            stats: TwinStats::default(),
            last_error: None,
        })
    }

    /// The cell now.
    pub fn world(&self) -> &SphereWorld {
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

    /// Counters.
    pub fn stats(&self) -> TwinStats {
        self.stats
    }

    /// The powder in the box: the cell's solid fraction × the box volume × particle density.
    pub fn mass(&self) -> SpecimenMass {
        self.mass
    }

    /// The cell's solid fraction now.
    pub fn solid_fraction(&self) -> f64 {
        solid_fraction(&self.world)
    }

    /// The servo per axis (x, y): the pair's stress (F_C / r²) and the cell's width (DEM
    /// length).
    pub fn servo(&self) -> [(f64, f64); 2] {
        [0, 1].map(|a| (self.piston_stress[a], self.width(a)))
    }

    fn width(&self, axis: usize) -> f64 {
        let w = &self.world.walls;
        w[self.walls[2 * axis + 1]].position - w[self.walls[2 * axis]].position
    }

    /// Where the side walls should be for the plates in `state` (DEM length).
    fn targets(&self, state: &BoxState<'_>) -> [f64; 4] {
        let f = &state.filled_positions_m;
        let p = &state.geometry.positions_m;
        [0, 1, 2, 3].map(|k| {
            let (lo, hi) = (PLATES[k & !1].index(), PLATES[k | 1].index());
            let s = (self.sides0[(k & !1) + 1] - self.sides0[k & !1]) / (f[hi] - f[lo]);
            let plate = PLATES[k].index();
            self.sides0[k] + (p[plate] - f[plate]) * s
        })
    }

    /// Servo the four side pistons so the cell follows the plates to `targets`, relax, and
    /// low-pass the reactions.
    fn update(&mut self, targets: [f64; 4]) -> Result<(), String> {
        let start = Instant::now();
        let from = self.last_targets.unwrap_or(targets);
        self.last_targets = Some(targets);
        let travel = (0..4)
            .map(|k| (targets[k] - from[k]).abs())
            .fold(0.0, f64::max);
        let moving = travel > 1e-12;
        let n = self.world.spheres.len().max(1) as f64;
        let at_rest = self.world.kinetic_energy() / n < REST_KINETIC_ENERGY_PER_SPHERE;
        let off_target = (0..2).any(|a| {
            (self.width(a) - (targets[2 * a + 1] - targets[2 * a])).abs() > SERVO_TOLERANCE_RADII
        });
        let steps = if moving {
            (travel / self.config.wall_step_radii).ceil() as u64
        } else if !at_rest || off_target {
            u64::from(self.config.relax_steps)
        } else {
            0
        };
        let dt = self.world.solver.time_step;
        let mut sums = [FaceSums::default(); 6];
        for step in 0..steps {
            let f = (step + 1) as f64 / steps as f64;
            let f_prev = step as f64 / steps as f64;
            let at = |k: usize, f: f64| from[k] + (targets[k] - from[k]) * f;
            for axis in 0..2 {
                let (lo, hi) = (2 * axis, 2 * axis + 1);
                let (w_from, w_to) = (from[hi] - from[lo], targets[hi] - targets[lo]);
                let error = self.width(axis) - (at(hi, f) - at(lo, f));
                // Closing in, or held while the other axis moves: the plates are stops and
                // the stress rises while the packing holds the walls off them. Opening: the
                // stress decays with the gap. All still: the stress stays.
                let log_change = if w_to > w_from + 1e-12 {
                    (SERVO_GAIN_PER_RADIUS * error).clamp(-SERVO_MAX_LOG_FALL, 0.0)
                } else if moving {
                    (SERVO_GAIN_PER_RADIUS * (error - SERVO_LAG_RADII))
                        .clamp(-SERVO_MAX_LOG_EASE, SERVO_MAX_LOG_RISE)
                } else {
                    0.0
                };
                let stress = (self.piston_stress[axis].max(SERVO_FLOOR_STRESS) * log_change.exp())
                    .min(SERVO_MAX_STRESS);
                self.piston_stress[axis] = stress;
                for k in [lo, hi] {
                    let w = self.walls[k];
                    self.world
                        .set_piston_stress(w, stress)
                        .map_err(|e| format!("twin: {e}"))?;
                    if !moving {
                        // A hold: pure stress-controlled pistons (a stop would take the load
                        // off the packing).
                        continue;
                    }
                    let area = self.world.wall_area(w).map_err(|e| format!("twin: {e}"))?;
                    let wall = &mut self.world.walls[w];
                    let inward = wall.face.sign();
                    let plate_speed_in = inward * (at(k, f) - at(k, f_prev)) / dt;
                    let room = inward * (at(k, f) - wall.position);
                    let max_in = (room / dt)
                        .max(0.0)
                        .min(plate_speed_in.max(0.0) + room.max(0.0) / dt);
                    // The step adds the stress's impulse before the contacts: leave room.
                    let push_in = match wall.kind {
                        WallKind::Piston { mass, stress } => dt * stress * area / mass,
                        _ => 0.0,
                    };
                    if inward * wall.velocity + push_in > max_in {
                        wall.velocity = inward * (max_in - push_in);
                    }
                }
            }
            let st = self
                .world
                .step()
                .map_err(|e| format!("twin: DEM step: {e}"))?;
            self.stats.contact_updates += st.contact_updates;
            self.add_reactions(&mut sums);
        }
        self.stats.at_rest = self.world.kinetic_energy() / n < REST_KINETIC_ENERGY_PER_SPHERE;
        if steps > 0 {
            // The cells low-pass the reactions (first order, time constant `load_filter_s`),
            // as the 2D slice's do.
            let alpha = 1.0 - (-self.config.update_interval_s / self.config.load_filter_s).exp();
            for (m, s) in self.filtered.iter_mut().zip(&sums) {
                let mut d = *s;
                d.add(m, -(steps as f64));
                m.add(&d, alpha / steps as f64);
            }
        }
        self.stats.updates += 1;
        self.stats.dem_steps += steps;
        self.stats.dem_wall_time_s += start.elapsed().as_secs_f64();
        Ok(())
    }

    /// Add this step's reactions on the six walls to `sums`.
    fn add_reactions(&self, sums: &mut [FaceSums; 6]) {
        for (k, &w) in self.walls.iter().enumerate() {
            let f = self.world.wall_forces(w);
            sums[k].force = [0, 1, 2].map(|i| sums[k].force[i] + f.force[i]);
            sums[k].normal += f.normal_force;
        }
        for c in self.world.wall_contact_forces() {
            let Some(k) = self.walls.iter().position(|&w| w == c.wall) else {
                continue;
            };
            let face = CELL_FACES[k];
            // The contact's normal force on the wall, positive in compression.
            let fn_ = -c.force[face.axis()] * face.sign();
            let [p, q] = face.plane_axes();
            sums[k].first_moment[0] += fn_ * c.point[p];
            sums[k].first_moment[1] += fn_ * c.point[q];
        }
    }

    /// What the cells read after the last update, in physical units.
    pub fn snapshot(&self) -> CellLoads {
        let extent = |axis: usize| self.world.extent(axis).unwrap_or(f64::NAN);
        let lo = |axis: usize| match axis {
            0 => self.world.walls[self.walls[0]].position,
            1 => self.world.walls[self.walls[2]].position,
            _ => self.world.walls[self.walls[4]].position,
        };
        let s0 = self.units.sigma0_pa;
        let face_load = |k: usize| {
            let face = CELL_FACES[k];
            let m = &self.filtered[k];
            let [p, q] = face.plane_axes();
            let area = extent(p) * extent(q);
            let centre = [0, 1].map(|i| {
                let axis = [p, q][i];
                if m.normal.abs() > 1e-12 {
                    ((m.first_moment[i] / m.normal - lo(axis)) / extent(axis) - 0.5)
                        .clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            });
            FaceLoad {
                stress_pa: m.normal / area * s0,
                shear_pa: [m.force[p] / area * s0, m.force[q] / area * s0],
                centre,
            }
        };
        CellLoads {
            x: [face_load(0), face_load(1)],
            y: [face_load(2), face_load(3)],
            bottom: face_load(4),
            failed: self.last_error.is_some(),
        }
    }

    /// Whether an update is due at rig time `time_s`.
    pub fn due(&self, time_s: f64) -> bool {
        self.last_update_s
            .is_none_or(|t| time_s - t >= self.config.update_interval_s - 1e-9)
    }

    /// Update the cell for the box in `state` (a DEM failure is kept in [`Self::last_error`]
    /// and makes the cells read NaN).
    pub fn advance(&mut self, state: &BoxState<'_>) {
        if self.last_error.is_some() {
            return;
        }
        self.last_update_s = Some(state.time_s);
        let targets = self.targets(state);
        if let Err(e) = self.update(targets) {
            self.last_error = Some(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_moves_a_fraction_of_the_way_to_the_mean() {
        let mut m = FaceSums::default();
        let sums = FaceSums {
            force: [0.0, 0.0, 10.0],
            normal: 10.0,
            first_moment: [20.0, 0.0],
        };
        // Five steps summing to 10: the mean is 2; alpha 0.5 takes the filter to 1.
        let mut d = sums;
        d.add(&m, -5.0);
        m.add(&d, 0.5 / 5.0);
        assert!((m.normal - 1.0).abs() < 1e-12 && (m.first_moment[0] - 2.0).abs() < 1e-12);
    }
}
