//! The 3D world: spheres (structure of arrays), the walls on the faces of the box, x/y
//! periodicity, the laws and solver parameters, and the persistent contact impulses. The
//! caller owns it; [`SphereWorld::step`] runs the stages (neighbour search → contact update
//! and warm start → Gauss–Seidel → stored impulses → integration → walls) and returns the
//! counters of the 2D core's [`StepStats`].

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::commands;
use crate::error::{DemError, Result, finite, positive};
use crate::params::SolverParams;
use crate::pipeline::convergence::Judge;
use crate::pipeline::neighbours::split_columns;
use crate::sphere::boundary::{
    Face, Periodicity, SphereWall, SphereWallContactForce, SphereWallForces,
};
use crate::sphere::build::{self, Build};
use crate::sphere::cells::CellList3;
use crate::sphere::impulses::{self, Lookup, SphereImpulse};
use crate::sphere::law::{SphereLaw, SphereWallLaw};
use crate::sphere::local::{Body3, SolverWall3, SpherePair, SphereWallContact};
use crate::sphere::motion;
use crate::sphere::parallel::{self, Split, StripLists3};
use crate::sphere::solve::{self, Setup};
use crate::sphere::spheres::Spheres;
use crate::stats::{StepStats, StepTotals};
use crate::wall::WallKind;

/// The buffers a step reuses (not saved with the world).
#[derive(Debug, Default, Clone)]
pub(crate) struct Scratch3 {
    pub cells: CellList3,
    pub bodies: Vec<Body3>,
    pub pairs: Vec<SpherePair>,
    pub wall_contacts: Vec<SphereWallContact>,
    pub solver_walls: Vec<SolverWall3>,
    pub impulse_start: Vec<u32>,
    /// Time step of the last step (the records turn its impulses into forces).
    pub last_dt: f64,
    /// The strips of a split step and their contacts.
    pub split: Split,
    /// Whether the last step was split (its contacts are in the strips' lists, not in
    /// `pairs` and `wall_contacts`).
    pub split_step: bool,
}

impl Scratch3 {
    /// The last step's sphere pairs, list by list: the serial list, or each strip's interior
    /// and boundary in strip order (the contacts are never copied into one list).
    pub fn pair_lists(&self) -> impl Iterator<Item = &[SpherePair]> + '_ {
        let serial = (!self.split_step).then_some(&self.pairs[..]);
        serial.into_iter().chain(
            self.strip_lists()
                .iter()
                .flat_map(|l| [&l.interior[..], &l.boundary[..]]),
        )
    }

    /// The last step's wall contacts, list by list: the serial list, or each strip's contacts
    /// with massless walls in strip order, then each strip's piston contacts.
    pub fn wall_lists(&self) -> impl Iterator<Item = &[SphereWallContact]> + '_ {
        let serial = (!self.split_step).then_some(&self.wall_contacts[..]);
        let strips = self.strip_lists();
        serial
            .into_iter()
            .chain(strips.iter().map(|l| &l.walls[..]))
            .chain(strips.iter().map(|l| &l.pistons[..]))
    }

    /// The strips' lists of the last step: none after a serial step.
    fn strip_lists(&self) -> &[StripLists3] {
        if self.split_step {
            &self.split.lists
        } else {
            &[]
        }
    }

    /// Sphere pairs and wall contacts of the last step.
    pub fn counts(&self) -> (usize, usize) {
        (
            self.pair_lists().map(<[_]>::len).sum(),
            self.wall_lists().map(<[_]>::len).sum(),
        )
    }

    /// Heap bytes of the solver's buffers (from capacities).
    fn bytes(&self) -> usize {
        use std::mem::size_of;
        let strips: usize = self
            .split
            .lists
            .iter()
            .map(|l| {
                (l.interior.capacity() + l.boundary.capacity()) * size_of::<SpherePair>()
                    + (l.walls.capacity() + l.pistons.capacity()) * size_of::<SphereWallContact>()
            })
            .sum();
        self.cells.bytes()
            + self.bodies.capacity() * size_of::<Body3>()
            + self.pairs.capacity() * size_of::<SpherePair>()
            + self.wall_contacts.capacity() * size_of::<SphereWallContact>()
            + self.solver_walls.capacity() * size_of::<SolverWall3>()
            + self.impulse_start.capacity() * 4
            + strips
            + (self.split.columns.capacity() + self.split.bounds.capacity()) * size_of::<usize>()
    }
}

/// The serial contact update, warm start and sweeps (one strip). Returns what the sweeps did
/// and when they began.
fn serial(
    b: &Build<'_>,
    walls: &[SphereWall],
    setup: &Setup,
    bodies: &mut Vec<Body3>,
    pairs: &mut Vec<SpherePair>,
    contacts: &mut Vec<SphereWallContact>,
    solver_walls: &mut [SolverWall3],
) -> (solve::Solved, Instant) {
    b.bodies(bodies);
    b.pairs(bodies, pairs);
    b.walls(walls, solver_walls, bodies, contacts);
    build::warm(
        pairs,
        contacts,
        &mut bodies[..],
        solver_walls,
        &setup.pair_law,
    );
    let t2 = Instant::now();
    let solved = solve::run(setup, pairs, contacts, bodies, solver_walls);
    (solved, t2)
}

/// A 3D contact-dynamics world of rigid spheres.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SphereWorld {
    /// The spheres.
    pub spheres: Spheres,
    /// The walls (axis-aligned planes on the faces of the box).
    pub walls: Vec<SphereWall>,
    /// Periodicity in x and y (a periodic axis cannot also have walls).
    pub periodic: Periodicity,
    /// Sphere–sphere contact law.
    pub law: SphereLaw,
    /// Sphere–wall contact law.
    pub wall_law: SphereWallLaw,
    /// Solver parameters (the 2D ones: gravity acts along −z; `strips` cuts the box along x
    /// for the parallel sweep, as in 2D).
    pub solver: SolverParams,
    /// Simulated time (time).
    pub time: f64,
    /// Steps done.
    pub steps: u64,
    /// Impulses of the last step's contacts (warm start), sorted by key.
    impulses: Vec<SphereImpulse>,
    /// Reaction on each wall in the last step.
    wall_forces: Vec<SphereWallForces>,
    #[serde(skip)]
    wall_contact_forces: Vec<SphereWallContactForce>,
    #[serde(skip)]
    last_stats: StepStats,
    #[serde(skip)]
    totals: StepTotals,
    /// The largest [`Self::memory_bytes`] after any step since this world was built or loaded.
    #[serde(skip)]
    peak_memory_bytes: usize,
    #[serde(skip)]
    pub(crate) scratch: Scratch3,
}

impl PartialEq for SphereWorld {
    fn eq(&self, o: &Self) -> bool {
        self.spheres == o.spheres
            && self.walls == o.walls
            && self.periodic == o.periodic
            && self.law == o.law
            && self.wall_law == o.wall_law
            && self.solver == o.solver
            && self.time.to_bits() == o.time.to_bits()
            && self.steps == o.steps
            && self.impulses == o.impulses
    }
}

impl commands::CommandedWall for SphereWall {
    fn parts(&mut self) -> (&mut WallKind, &mut f64, f64) {
        (&mut self.kind, &mut self.velocity, self.position)
    }
}

impl SphereWorld {
    /// An empty world with the given boundaries and parameters (checked).
    pub fn new(
        periodic: Periodicity,
        walls: Vec<SphereWall>,
        law: SphereLaw,
        wall_law: SphereWallLaw,
        solver: SolverParams,
    ) -> Result<Self> {
        let w = Self {
            spheres: Spheres::default(),
            walls,
            periodic,
            law,
            wall_law,
            solver,
            time: 0.0,
            steps: 0,
            impulses: Vec::new(),
            wall_forces: Vec::new(),
            wall_contact_forces: Vec::new(),
            last_stats: StepStats::default(),
            totals: StepTotals::default(),
            peak_memory_bytes: 0,
            scratch: Scratch3::default(),
        };
        w.validate_parameters()?;
        Ok(w)
    }

    /// Add a sphere at rest; returns its index.
    pub fn add_sphere(&mut self, centre: [f64; 3], radius: f64, mass: f64) -> Result<usize> {
        self.spheres.push(centre, radius, mass)
    }

    fn validate_parameters(&self) -> Result<()> {
        self.law.validate()?;
        self.wall_law.validate()?;
        self.solver.validate()?;
        for (axis, name) in [(0, "periodic.x"), (1, "periodic.y")] {
            if let Some(p) = self.periodic.axis(axis) {
                finite(
                    if axis == 0 {
                        "periodic.x.min"
                    } else {
                        "periodic.y.min"
                    },
                    p.min,
                )?;
                positive(
                    if axis == 0 {
                        "periodic.x.length"
                    } else {
                        "periodic.y.length"
                    },
                    p.length,
                )?;
                if self.walls.iter().any(|w| w.face.axis() == axis) {
                    return Err(DemError::InvalidConfiguration(format!(
                        "{name}: a periodic direction cannot also have walls on its faces"
                    )));
                }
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

    /// Whether a split domain (`solver.strips` > 1) always sweeps on a team of all the threads
    /// the caller allows (rayon's current pool), instead of the default adaptive choice that
    /// sweeps alone while the team does not pay off (a loaded machine). Not saved with the
    /// world; the result is the same either way.
    pub fn set_always_team(&mut self, always: bool) {
        self.scratch.split.policy.always = always;
    }

    /// Check parameters and every sphere.
    pub fn validate(&self) -> Result<()> {
        self.validate_parameters()?;
        self.spheres.validate()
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
        let s = &self.spheres;
        let f = size_of::<f64>();
        let v3 = size_of::<[f64; 3]>();
        let spheres = (s.x.capacity() + s.y.capacity() + s.z.capacity()) * f
            + (s.radius.capacity() + s.mass.capacity()) * f
            + (s.v.capacity() + s.omega.capacity() + s.force.capacity() + s.torque.capacity()) * v3;
        spheres
            + self.scratch.bytes()
            + self.impulses.capacity() * size_of::<SphereImpulse>()
            + self.wall_forces.capacity() * size_of::<SphereWallForces>()
            + self.wall_contact_forces.capacity() * size_of::<SphereWallContactForce>()
    }

    /// The largest [`Self::memory_bytes`] after any step since this world was built or loaded
    /// (what a run needs, where the end figure may be lower).
    pub fn peak_memory_bytes(&self) -> usize {
        self.peak_memory_bytes
    }

    /// Reaction on wall `index` in the last step (zero before the first step).
    pub fn wall_forces(&self, index: usize) -> SphereWallForces {
        self.wall_forces.get(index).copied().unwrap_or_default()
    }

    /// Per-contact forces on the walls in the last step, with the contact points.
    pub fn wall_contact_forces(&self) -> &[SphereWallContactForce] {
        &self.wall_contact_forces
    }

    /// Index of the first wall on `face`.
    pub fn wall_on(&self, face: Face) -> Option<usize> {
        self.walls.iter().position(|w| w.face == face)
    }

    /// Extent of the box along `axis` (length): the period, or the distance between the two
    /// walls on that axis.
    pub fn extent(&self, axis: usize) -> Option<f64> {
        if let Some(p) = self.periodic.axis(axis) {
            return Some(p.length);
        }
        let faces = [
            [Face::XMinus, Face::XPlus],
            [Face::YMinus, Face::YPlus],
            [Face::Bottom, Face::Top],
        ][axis];
        let lo = self.walls[self.wall_on(faces[0])?].position;
        let hi = self.walls[self.wall_on(faces[1])?].position;
        Some(hi - lo)
    }

    /// Height of the box (length): Top minus Bottom wall.
    pub fn box_height(&self) -> Option<f64> {
        self.extent(2)
    }

    /// Area of wall `index` (area): the product of the box's other two extents.
    pub fn wall_area(&self, index: usize) -> Result<f64> {
        let w = self.walls.get(index).ok_or_else(|| {
            DemError::InvalidConfiguration(format!(
                "no wall {index} (there are {})",
                self.walls.len()
            ))
        })?;
        let [a, b] = w.face.plane_axes();
        match (self.extent(a), self.extent(b)) {
            (Some(la), Some(lb)) => Ok(la * lb),
            _ => Err(DemError::InvalidConfiguration(format!(
                "the {:?} wall needs the box extents along its plane (periods or two opposite walls on each axis)",
                w.face
            ))),
        }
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

    /// Set the stress (force per area) on a piston wall, from the next step.
    pub fn set_piston_stress(&mut self, index: usize, stress: f64) -> Result<()> {
        commands::set_piston_stress(&mut self.walls, index, stress)
    }

    /// Total kinetic energy (energy), translational plus rotational.
    pub fn kinetic_energy(&self) -> f64 {
        (0..self.spheres.len())
            .map(|i| self.spheres.kinetic_energy(i))
            .sum()
    }

    /// The last step's impulses, sorted by key (the warm start of the next step).
    pub fn impulses(&self) -> &[SphereImpulse] {
        &self.impulses
    }

    /// SHA-256 of the bit patterns of all sphere positions, velocities and angular velocities,
    /// the walls, the stored impulses and the time: the golden hash of the determinism test.
    pub fn state_hash(&self) -> String {
        let s = &self.spheres;
        let centres = [&s.x, &s.y, &s.z]
            .into_iter()
            .flat_map(|v| v.iter().copied());
        let motion = [&s.v, &s.omega]
            .into_iter()
            .flat_map(|v| v.iter().flatten().copied());
        let walls = self.walls.iter().flat_map(|w| [w.position, w.velocity]);
        let impulses = self.impulses.iter().flat_map(|p| {
            [f64::from_bits(p.key), p.normal]
                .into_iter()
                .chain(p.tangential)
                .chain(p.rolling)
                .chain([p.torsion])
        });
        commands::bit_hash(
            centres
                .chain(motion)
                .chain(walls)
                .chain(impulses)
                .chain([self.time]),
        )
    }

    /// Serialise the whole state (JSON, exact f64 round trip).
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string(self)?)
    }

    /// Restore a state written by [`Self::to_json`]; it continues bit-identically.
    pub fn from_json(text: &str) -> Result<Self> {
        let w: SphereWorld = serde_json::from_str(text)?;
        w.validate()?;
        Ok(w)
    }

    /// Area of each piston (0 for the other walls).
    fn piston_areas(&self) -> Result<Vec<f64>> {
        (0..self.walls.len())
            .map(|k| match self.walls[k].kind {
                WallKind::Piston { .. } => self.wall_area(k),
                _ => Ok(0.0),
            })
            .collect()
    }

    /// Alert distance, candidate reach and mean radius of this step.
    fn reach(&self) -> Result<(f64, f64, f64)> {
        let s = &self.spheres;
        let (mut v2max, mut rmax, mut rsum) = (0.0f64, 0.0f64, 0.0);
        for i in 0..s.len() {
            let v = s.v[i];
            v2max = v2max.max(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            rmax = rmax.max(s.radius[i]);
            rsum += s.radius[i];
        }
        let vmax = self
            .walls
            .iter()
            .fold(v2max.sqrt(), |m, w| m.max(w.velocity.abs()));
        let mean_radius = if s.is_empty() {
            1.0
        } else {
            rsum / s.len() as f64
        };
        let dt = self.solver.time_step;
        let alert = self
            .solver
            .alert_distance
            .max(self.law.cohesion_range + 4.0 * vmax * dt + 1e-9 * rmax);
        let reach = 2.0 * rmax + alert;
        for (axis, name) in [(0, "periodic.x.length"), (1, "periodic.y.length")] {
            if let Some(p) = self.periodic.axis(axis)
                && p.length <= 2.0 * reach
            {
                return Err(DemError::InvalidParameter {
                    name,
                    value: p.length,
                    requirement: "must exceed twice the candidate reach 2 r_max + d_alert (minimal image)",
                });
            }
        }
        Ok((alert, reach, mean_radius))
    }

    /// Advance by one time step.
    pub fn step(&mut self) -> Result<StepStats> {
        self.validate_parameters()?;
        self.spheres.check_lengths()?;
        let t0 = Instant::now();
        let dt = self.solver.time_step;
        let (alert, reach, mean_radius) = self.reach()?;
        let areas = self.piston_areas()?;
        motion::wrap(&mut self.spheres, &self.periodic);
        let sc = &mut self.scratch;
        let s = &self.spheres;
        sc.cells.build([&s.x, &s.y, &s.z], reach, &self.periodic);
        let t1 = Instant::now();

        impulses::index(&self.impulses, s.len(), &mut sc.impulse_start);
        let b = Build {
            spheres: s,
            cells: &sc.cells,
            lookup: Lookup {
                impulses: &self.impulses,
                start: &sc.impulse_start,
            },
            law: self.law,
            wall_law: self.wall_law,
            dt,
            gravity: self.solver.gravity,
            alert,
            reach,
            period: self.periodic,
        };
        build::solver_walls(&self.walls, &areas, dt, &mut sc.solver_walls);
        let setup = Setup {
            judge: Judge {
                convergence: self.solver.convergence,
                mean_radius,
            },
            order: self.solver.sweep_order,
            max_iterations: self.solver.max_iterations,
            seed: self.solver.seed,
            step_index: self.steps,
            dt,
            pair_law: self.law.coefficients(dt),
            wall_law: self.wall_law.coefficients(&self.law, dt),
        };
        let cells = &sc.cells;
        let strips = split_columns(
            cells.columns(),
            self.solver.strips as usize,
            s.len(),
            |c| cells.column_start(c),
            &mut sc.split.columns,
            &mut sc.split.bounds,
        );
        let (solved, threads, t2) = if strips > 1 {
            let lists = parallel::Lists {
                build: &b,
                walls: &self.walls,
                bodies: &mut sc.bodies,
                solver_walls: &mut sc.solver_walls,
            };
            let r = parallel::run(&setup, &mut sc.split, lists, self.periodic.x.is_some());
            (r.solved, r.threads, r.sweeps_started)
        } else {
            let (solved, t2) = serial(
                &b,
                &self.walls,
                &setup,
                &mut sc.bodies,
                &mut sc.pairs,
                &mut sc.wall_contacts,
                &mut sc.solver_walls,
            );
            (solved, 1, t2)
        };
        let t3 = Instant::now();

        sc.split_step = strips > 1;
        let order = &sc.cells.order;
        impulses::store(
            sc.pair_lists().flatten(),
            sc.wall_lists().flatten(),
            order,
            &setup.pair_law,
            &mut self.impulses,
        );
        motion::integrate(
            &mut self.spheres,
            &sc.bodies,
            &sc.cells.rank,
            dt,
            &self.periodic,
        );
        motion::walls(
            &mut self.walls,
            sc.wall_lists().flatten(),
            &sc.solver_walls,
            &self.spheres,
            order,
            dt,
            &mut self.wall_forces,
            &mut self.wall_contact_forces,
        );
        sc.last_dt = dt;
        self.time += dt;
        self.steps += 1;
        let t4 = Instant::now();

        let (pair_contacts, wall_contacts) = sc.counts();
        let contacts = pair_contacts + wall_contacts;
        let mut stats = StepStats {
            pair_contacts,
            wall_contacts,
            iterations: solved.iterations,
            converged: solved.converged,
            contact_updates: solved.iterations as u64 * contacts as u64,
            alert_distance: alert,
            time_neighbour_s: (t1 - t0).as_secs_f64(),
            time_contacts_s: (t2 - t1).as_secs_f64(),
            time_solve_s: (t3 - t2).as_secs_f64(),
            time_integrate_s: (t4 - t3).as_secs_f64(),
            threads,
            ..Default::default()
        };
        if strips > 1 && stats.contact_updates > 0 {
            sc.split.policy.record(
                threads,
                (t4 - t1).as_secs_f64() / stats.contact_updates as f64,
            );
        }
        if let Some(v) = solved.verdict {
            stats.impulse_change = v.impulse_change;
            stats.mean_overlap = v.mean_overlap;
            stats.quad_norm = v.quad_norm;
            stats.max_norm = v.max_norm;
        }
        let s = &self.spheres;
        if !s.x.iter().chain(&s.y).chain(&s.z).all(|v| v.is_finite()) {
            return Err(DemError::InvalidConfiguration(format!(
                "the state became non-finite at step {}: check the time step and loads",
                self.steps
            )));
        }
        self.last_stats = stats;
        self.totals.add(&stats);
        self.peak_memory_bytes = self.peak_memory_bytes.max(self.memory_bytes());
        Ok(stats)
    }
}
