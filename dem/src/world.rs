//! The world: discs (structure of arrays), walls, periodicity, material and solver parameters,
//! plus the persistent contact impulses. The caller owns it; [`World::step`] runs the stages of
//! the private `pipeline` module (neighbour search → contact update → warm start and solve →
//! stored impulses → integration → walls) and returns its counters.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::broadphase::Period;
use crate::commands;
use crate::contact::{PairContact, SolverBody, StoredImpulse, WallContact};
use crate::error::{DemError, Result, finite, positive};
use crate::params::{ContactLaw, SolverParams, WallLaw};
use crate::pipeline::convergence::Judge;
use crate::pipeline::{Scratch, contacts, impulses, integrate, neighbours, solve, walls};
use crate::wall::{Side, Wall, WallContactForce, WallForces, WallKind};

pub use crate::discs::Discs;
pub use crate::stats::{ContactRecord, RunReport, StepStats, StepTotals};

/// Periodic boundary in x: the box is `[x_min, x_min + length)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PeriodicX {
    /// Left edge of the periodic cell (length).
    pub x_min: f64,
    /// Period (length).
    pub length: f64,
}

/// A 2D contact-dynamics world.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct World {
    /// The discs.
    pub discs: Discs,
    /// The walls (axis-aligned planes).
    pub walls: Vec<Wall>,
    /// Periodicity in x (None: the sides must be walls or open).
    pub periodic: Option<PeriodicX>,
    /// Disc–disc contact law.
    pub contact_law: ContactLaw,
    /// Disc–wall contact law.
    pub wall_law: WallLaw,
    /// Solver parameters.
    pub solver: SolverParams,
    /// Simulated time (time).
    pub time: f64,
    /// Steps done.
    pub steps: u64,
    /// Impulses of the last step's contacts (warm start), sorted by key.
    impulses: Vec<StoredImpulse>,
    /// Reaction on each wall in the last step.
    wall_forces: Vec<WallForces>,
    #[serde(skip)]
    wall_contact_forces: Vec<WallContactForce>,
    #[serde(skip)]
    last_stats: StepStats,
    #[serde(skip)]
    totals: StepTotals,
    #[serde(skip)]
    scratch: Scratch,
}

impl PartialEq for World {
    fn eq(&self, o: &Self) -> bool {
        self.discs == o.discs
            && self.walls == o.walls
            && self.periodic == o.periodic
            && self.contact_law == o.contact_law
            && self.wall_law == o.wall_law
            && self.solver == o.solver
            && self.time.to_bits() == o.time.to_bits()
            && self.steps == o.steps
            && self.impulses == o.impulses
    }
}

impl commands::CommandedWall for Wall {
    fn parts(&mut self) -> (&mut WallKind, &mut f64, f64) {
        (&mut self.kind, &mut self.velocity, self.position)
    }
}

impl World {
    /// An empty world with the given boundaries and parameters (checked).
    pub fn new(
        periodic: Option<PeriodicX>,
        walls: Vec<Wall>,
        contact_law: ContactLaw,
        wall_law: WallLaw,
        solver: SolverParams,
    ) -> Result<Self> {
        let w = Self {
            discs: Discs::default(),
            walls,
            periodic,
            contact_law,
            wall_law,
            solver,
            time: 0.0,
            steps: 0,
            impulses: Vec::new(),
            wall_forces: Vec::new(),
            wall_contact_forces: Vec::new(),
            last_stats: StepStats::default(),
            totals: StepTotals::default(),
            scratch: Scratch::default(),
        };
        w.validate_parameters()?;
        Ok(w)
    }

    /// Add a disc at rest; returns its index.
    pub fn add_disc(&mut self, x: f64, y: f64, radius: f64, mass: f64) -> Result<usize> {
        self.discs.push(x, y, radius, mass)
    }

    fn validate_parameters(&self) -> Result<()> {
        self.contact_law.validate()?;
        self.wall_law.validate()?;
        self.solver.validate()?;
        if let Some(p) = self.periodic {
            finite("periodic.x_min", p.x_min)?;
            positive("periodic.length", p.length)?;
            if self.walls.iter().any(|w| w.side.is_vertical()) {
                return Err(DemError::InvalidConfiguration(
                    "a periodic x direction cannot also have left/right walls".into(),
                ));
            }
        }
        for w in &self.walls {
            finite("wall.position", w.position)?;
            finite("wall.velocity", w.velocity)?;
            if let WallKind::Piston { mass, stress } = w.kind {
                positive("wall.piston.mass", mass)?;
                finite("wall.piston.stress", stress)?;
            }
        }
        Ok(())
    }

    /// Check parameters and every disc (finite, positive radius and mass).
    pub fn validate(&self) -> Result<()> {
        self.validate_parameters()?;
        self.discs.validate()
    }

    /// Counters of the last step.
    pub fn last_stats(&self) -> &StepStats {
        &self.last_stats
    }

    /// Counters summed over all steps since this world was built or loaded.
    pub fn totals(&self) -> &StepTotals {
        &self.totals
    }

    /// Estimated heap memory of the world and its scratch (bytes), from vector capacities.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        let d = &self.discs;
        let f = size_of::<f64>();
        let discs = [
            &d.x, &d.y, &d.vx, &d.vy, &d.angle, &d.omega, &d.radius, &d.mass, &d.force_x,
            &d.force_y, &d.torque,
        ]
        .iter()
        .map(|v| v.capacity() * f)
        .sum::<usize>();
        let sc = &self.scratch;
        let c = &sc.grid.cells;
        let cells = (c.order.capacity() + c.rank.capacity() + c.cell_start.capacity()) * 4
            + c.scratch_bytes();
        let contacts = sc
            .strip_contacts
            .iter()
            .map(|s| {
                (s.interior.capacity() + s.boundary.capacity()) * size_of::<PairContact>()
                    + s.walls.capacity() * size_of::<WallContact>()
            })
            .sum::<usize>()
            + sc.pistons.capacity() * size_of::<WallContact>();
        discs
            + cells
            + sc.contacts.bodies.capacity() * size_of::<SolverBody>()
            + contacts
            + self.impulses.capacity() * size_of::<StoredImpulse>()
            + self.wall_contact_forces.capacity() * size_of::<WallContactForce>()
    }

    /// Reaction on wall `index` in the last step (zero before the first step).
    pub fn wall_forces(&self, index: usize) -> WallForces {
        self.wall_forces.get(index).copied().unwrap_or_default()
    }

    /// Per-contact forces on the walls in the last step, with the contact points.
    pub fn wall_contact_forces(&self) -> &[WallContactForce] {
        &self.wall_contact_forces
    }

    /// Disc–disc contacts of the last step (all candidates, with their forces), built on
    /// demand from the solver's scratch (empty after loading until the next step).
    pub fn contacts(&self) -> Vec<ContactRecord> {
        let dt = self.scratch.last_dt;
        let strips = &self.scratch.strip_contacts;
        strips
            .iter()
            .flat_map(|s| &s.interior)
            .chain(strips.iter().flat_map(|s| &s.boundary))
            .map(|c| {
                let pn = c.pn - c.shift;
                let bt = c.mu * c.pn;
                let load = if c.roll_normal_only {
                    (c.pn - c.shift).max(0.0)
                } else {
                    c.pn
                };
                let br = c.roll * load;
                let dist = c.gap + c.ra + c.rb;
                ContactRecord {
                    i: (c.key >> 32) as u32,
                    j: (c.key & 0xFFFF_FFFF) as u32,
                    gap: c.gap,
                    branch: [c.nx * dist, c.ny * dist],
                    normal_force: pn / dt,
                    tangential_force: c.pt / dt,
                    rolling_torque: c.mr / dt,
                    sliding: bt > 0.0 && c.pt.abs() >= bt * (1.0 - 1e-6),
                    rolling: br > 0.0 && c.mr.abs() >= br * (1.0 - 1e-6),
                    cohesive: c.shift > 0.0,
                    touching: c.pn > 0.0,
                }
            })
            .collect()
    }

    /// Set the velocity (along +axis) of a kinematic wall, to take effect from the next step.
    pub fn set_wall_velocity(&mut self, index: usize, velocity: f64) -> Result<()> {
        commands::set_wall_velocity(&mut self.walls, index, velocity)
    }

    /// Command a kinematic wall to reach `position` at the end of the next step (sets its
    /// velocity to `(position − current) / Δt`): the twin's position-driven plates.
    pub fn set_wall_target_position(&mut self, index: usize, position: f64) -> Result<()> {
        commands::set_wall_target_position(&mut self.walls, index, position, self.solver.time_step)
    }

    /// Set the stress (force per length) on a piston wall, from the next step.
    pub fn set_piston_stress(&mut self, index: usize, stress: f64) -> Result<()> {
        commands::set_piston_stress(&mut self.walls, index, stress)
    }

    /// Index of the first wall on `side`.
    pub fn wall_on(&self, side: Side) -> Option<usize> {
        self.walls.iter().position(|w| w.side == side)
    }

    /// Width of the box (length): the period, or the distance between left and right walls.
    pub fn box_width(&self) -> Option<f64> {
        if let Some(p) = self.periodic {
            return Some(p.length);
        }
        let l = self.walls[self.wall_on(Side::Left)?].position;
        let r = self.walls[self.wall_on(Side::Right)?].position;
        Some(r - l)
    }

    /// Height of the box (length): the distance between bottom and top walls.
    pub fn box_height(&self) -> Option<f64> {
        let b = self.walls[self.wall_on(Side::Bottom)?].position;
        let t = self.walls[self.wall_on(Side::Top)?].position;
        Some(t - b)
    }

    /// Total kinetic energy (energy), translational plus rotational.
    pub fn kinetic_energy(&self) -> f64 {
        (0..self.discs.len())
            .map(|i| self.discs.kinetic_energy(i))
            .sum()
    }

    /// SHA-256 of the bit patterns of all disc positions, velocities and angles, the walls and
    /// the time: the golden hash of the determinism test.
    pub fn state_hash(&self) -> String {
        let d = &self.discs;
        let discs = [&d.x, &d.y, &d.vx, &d.vy, &d.angle, &d.omega]
            .into_iter()
            .flat_map(|v| v.iter().copied());
        let walls = self.walls.iter().flat_map(|w| [w.position, w.velocity]);
        commands::bit_hash(discs.chain(walls).chain([self.time]))
    }

    /// Serialise the whole state (JSON, exact f64 round trip).
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string(self)?)
    }

    /// Restore a state written by [`Self::to_json`]; continues bit-identically.
    pub fn from_json(text: &str) -> Result<Self> {
        let w: World = serde_json::from_str(text)?;
        w.validate()?;
        Ok(w)
    }

    /// Load length of a piston wall: the box extent along the wall.
    fn load_length(&self, side: Side) -> Result<f64> {
        let l = if side.is_vertical() {
            self.box_height()
        } else {
            self.box_width()
        };
        l.ok_or_else(|| {
            DemError::InvalidConfiguration(format!(
                "the {side:?} piston needs the box extent along it (periodic x or two opposite walls)"
            ))
        })
    }

    /// Whether a split domain (`solver.strips` > 1) always steps on a team of all the threads
    /// the caller allows (rayon's current pool), instead of the default adaptive choice that
    /// steps alone while the team does not pay off (a loaded machine). Not saved with the
    /// world; the result is the same either way.
    pub fn set_always_team(&mut self, always: bool) {
        self.scratch.policy.always = always;
    }

    /// Load length of each wall: the box extent along a piston (0 for the other walls).
    fn load_lengths(&self) -> Result<Vec<f64>> {
        self.walls
            .iter()
            .map(|w| match w.kind {
                WallKind::Piston { .. } => self.load_length(w.side),
                _ => Ok(0.0),
            })
            .collect()
    }

    /// Advance by one time step: the stages of the `pipeline` module, in order.
    pub fn step(&mut self) -> Result<StepStats> {
        self.validate_parameters()?;
        self.discs.check_lengths()?;
        let t0 = Instant::now();
        let n = self.discs.len();
        let dt = self.solver.time_step;
        let period = self.periodic.map(|p| Period {
            x_min: p.x_min,
            length: p.length,
        });
        let load_lengths = self.load_lengths()?;
        let sc = &mut self.scratch;

        let near = neighbours::find(
            &self.discs,
            &self.walls,
            &self.solver,
            self.contact_law.cohesion_range,
            period,
            &mut sc.grid,
        );
        let t1 = Instant::now();

        sc.last_dt = dt;
        let inputs = contacts::Inputs {
            discs: &self.discs,
            walls: &self.walls,
            load_lengths: &load_lengths,
            impulses: &self.impulses,
            law: self.contact_law,
            wall_law: self.wall_law,
            dt,
            gravity: self.solver.gravity,
            period,
        };
        let build = contacts::prepare(
            inputs,
            &near,
            &sc.grid,
            &mut sc.contacts,
            &mut sc.solver_walls,
            &mut sc.strip_contacts,
        );
        let setup = solve::Setup {
            judge: Judge {
                convergence: self.solver.convergence,
                mean_radius: near.mean_radius,
            },
            order: self.solver.sweep_order,
            max_iterations: self.solver.max_iterations,
            seed: self.solver.seed,
            step_index: self.steps,
            periodic: period.is_some(),
            started: t1,
        };
        let lists = solve::Lists {
            strips: &mut sc.strip_contacts,
            pistons: &mut sc.pistons,
            solver_walls: &mut sc.solver_walls,
        };
        let solved = solve::run(&build, lists, &setup, &mut sc.policy);
        let t2 = solved.sweeps_started;
        let t3 = Instant::now();

        // The last step's impulses are read: their buffer takes this step's.
        impulses::store(
            &sc.strip_contacts,
            &sc.pistons,
            n,
            &mut self.impulses,
            &mut sc.sort_buffer,
            &mut sc.contacts.impulse_start,
        );
        integrate::discs(
            &mut self.discs,
            &sc.contacts.bodies,
            &sc.grid.cells.rank,
            dt,
            period,
            near.strips > 1,
        );
        let wall_state = walls::Solved {
            strips: &sc.strip_contacts,
            pistons: &sc.pistons,
            solver_walls: &sc.solver_walls,
            order: &sc.grid.cells.order,
            dt,
        };
        let reactions = walls::Reactions {
            forces: &mut self.wall_forces,
            contact_forces: &mut self.wall_contact_forces,
        };
        walls::update(&mut self.walls, &wall_state, reactions);
        self.time += dt;
        self.steps += 1;
        let t4 = Instant::now();

        let stats = StepStats::of(&solved, near.alert, [t0, t1, t2, t3, t4]);
        if near.strips > 1 && stats.contact_updates > 0 {
            sc.policy.record(
                stats.threads,
                (t4 - t1).as_secs_f64() / stats.contact_updates as f64,
            );
        }
        let d = &self.discs;
        if !d.x.iter().chain(d.y.iter()).all(|v| v.is_finite()) {
            return Err(DemError::InvalidConfiguration(format!(
                "the state became non-finite at step {}: check the time step and loads",
                self.steps
            )));
        }
        self.last_stats = stats;
        self.totals.add(&stats);
        Ok(stats)
    }
}
