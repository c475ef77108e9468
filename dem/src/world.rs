//! The world: discs (structure of arrays), walls, periodicity, material and solver parameters,
//! plus the persistent contact impulses. The caller owns it; [`World::step`] runs the pipeline
//! (neighbour search → contact update → solve → integrate) and returns its counters.

use std::time::Instant;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::broadphase::{CellList, Period};
use crate::candidates::ContactBuild;
use crate::contact::{
    PairContact, SolverBody, SolverWall, StoredImpulse, SweepNorms, WallContact, contact_disc_wall,
    sweep_pairs,
};
use crate::error::{DemError, Result, finite, positive};
use crate::measure::StaticCriteria;
use crate::params::{ContactLaw, SolverParams, SweepOrder, VelocityNorm, WallLaw};
use crate::team::{self, StripContacts, TeamPolicy, TeamStep, warm_pairs, warm_walls};
use crate::wall::{Side, Wall, WallContactForce, WallForces, WallKind};

/// Sort impulses by key in O(m): a counting sort by the key's high half (the lower disc of a
/// pair; every wall key lands in the last bucket), then each small bucket by the full key. The
/// keys are unique, so this is exactly the order a comparison sort gives.
fn sort_by_key_buckets(
    v: &mut Vec<StoredImpulse>,
    buffer: &mut Vec<StoredImpulse>,
    counts: &mut Vec<u32>,
    n: usize,
) {
    let bucket = |p: &StoredImpulse| ((p.key >> 32) as usize).min(n);
    counts.clear();
    counts.resize(n + 2, 0);
    for p in v.iter() {
        counts[bucket(p) + 1] += 1;
    }
    for b in 0..=n {
        counts[b + 1] += counts[b];
    }
    buffer.clear();
    buffer.resize(
        v.len(),
        StoredImpulse {
            key: 0,
            normal: 0.0,
            tangential: 0.0,
            rolling: 0.0,
        },
    );
    for p in v.iter() {
        let b = bucket(p);
        buffer[counts[b] as usize] = *p;
        counts[b] += 1;
    }
    // counts[b] is now the end of bucket b (and the start of b + 1).
    let mut start = 0;
    for b in 0..=n {
        let end = counts[b] as usize;
        if end - start > 1 {
            buffer[start..end].sort_unstable_by_key(|p| p.key);
        }
        start = end;
    }
    std::mem::swap(v, buffer);
}

/// Periodic boundary in x: the box is `[x_min, x_min + length)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PeriodicX {
    /// Left edge of the periodic cell (length).
    pub x_min: f64,
    /// Period (length).
    pub length: f64,
}

/// The discs, as a structure of arrays (one entry per disc in every vector).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Discs {
    /// Centre x (length).
    pub x: Vec<f64>,
    /// Centre y (length).
    pub y: Vec<f64>,
    /// Velocity x (velocity).
    pub vx: Vec<f64>,
    /// Velocity y (velocity).
    pub vy: Vec<f64>,
    /// Rotation angle (radian).
    pub angle: Vec<f64>,
    /// Angular velocity (radian per time).
    pub omega: Vec<f64>,
    /// Radius (length).
    pub radius: Vec<f64>,
    /// Mass (mass); the moment of inertia is `m r² / 2`.
    pub mass: Vec<f64>,
    /// External force x applied every step (force), e.g. for unit tests. Usually 0.
    pub force_x: Vec<f64>,
    /// External force y applied every step (force).
    pub force_y: Vec<f64>,
    /// External torque applied every step (force × length).
    pub torque: Vec<f64>,
}

impl Discs {
    /// Number of discs.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no discs.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Append a disc at rest. Checks radius and mass (> 0) and position (finite).
    pub fn push(&mut self, x: f64, y: f64, radius: f64, mass: f64) -> Result<usize> {
        finite("disc.x", x)?;
        finite("disc.y", y)?;
        positive("disc.radius", radius)?;
        positive("disc.mass", mass)?;
        self.x.push(x);
        self.y.push(y);
        self.vx.push(0.0);
        self.vy.push(0.0);
        self.angle.push(0.0);
        self.omega.push(0.0);
        self.radius.push(radius);
        self.mass.push(mass);
        self.force_x.push(0.0);
        self.force_y.push(0.0);
        self.torque.push(0.0);
        Ok(self.x.len() - 1)
    }

    /// Moment of inertia of disc `i` (mass × length²).
    pub fn inertia(&self, i: usize) -> f64 {
        0.5 * self.mass[i] * self.radius[i] * self.radius[i]
    }

    fn validate(&self) -> Result<()> {
        self.check_lengths()?;
        let n = self.x.len();
        for i in 0..n {
            positive("disc.radius", self.radius[i])?;
            positive("disc.mass", self.mass[i])?;
            for (name, v) in [
                ("disc.x", self.x[i]),
                ("disc.y", self.y[i]),
                ("disc.vx", self.vx[i]),
                ("disc.vy", self.vy[i]),
                ("disc.omega", self.omega[i]),
                ("disc.force_x", self.force_x[i]),
                ("disc.force_y", self.force_y[i]),
                ("disc.torque", self.torque[i]),
            ] {
                finite(name, v)?;
            }
        }
        Ok(())
    }

    /// Check that all arrays have one entry per disc (O(1)).
    fn check_lengths(&self) -> Result<()> {
        let n = self.x.len();
        let lens = [
            self.y.len(),
            self.vx.len(),
            self.vy.len(),
            self.angle.len(),
            self.omega.len(),
            self.radius.len(),
            self.mass.len(),
            self.force_x.len(),
            self.force_y.len(),
            self.torque.len(),
        ];
        if lens.iter().any(|&l| l != n) {
            return Err(DemError::InvalidConfiguration(
                "disc arrays have different lengths".into(),
            ));
        }
        Ok(())
    }
}

/// One disc–disc contact of the last step, as measurements see it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactRecord {
    /// First disc (lower index).
    pub i: u32,
    /// Second disc.
    pub j: u32,
    /// Gap at the start of the step (length; negative = overlap).
    pub gap: f64,
    /// Branch vector from i to j (minimal image; length).
    pub branch: [f64; 2],
    /// Force on j along the normal (force; negative = cohesive tension).
    pub normal_force: f64,
    /// Force on j along `t = (−n_y, n_x)` (force).
    pub tangential_force: f64,
    /// Rolling torque on j (force × length).
    pub rolling_torque: f64,
    /// Whether the tangential impulse sits at the Coulomb bound `μ P'` (and `P' > 0`).
    pub sliding: bool,
    /// Whether the rolling impulse sits at its bound (and the bound is > 0).
    pub rolling: bool,
    /// Whether cohesion was active (gap ≤ d_c at the step start).
    pub cohesive: bool,
}

/// Counters of one step (names carry units where they have one).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    /// Candidate disc–disc contacts (gap below the alert distance).
    pub pair_contacts: usize,
    /// Candidate disc–wall contacts.
    pub wall_contacts: usize,
    /// Gauss–Seidel sweeps done.
    pub iterations: u32,
    /// Whether the convergence criteria were met before the cap.
    pub converged: bool,
    /// Local solves done (contacts × sweeps).
    pub contact_updates: u64,
    /// C1 relative impulse change of the last sweep (dimensionless).
    pub impulse_change: f64,
    /// C1 mean newly predicted overlap of the last sweep, over the mean radius (dimensionless).
    pub mean_overlap: f64,
    /// C2 Quad norm of the last sweep (dimensionless).
    pub quad_norm: f64,
    /// C2 Maxm norm of the last sweep (dimensionless).
    pub max_norm: f64,
    /// Alert distance used (length).
    pub alert_distance: f64,
    /// Wall time of the neighbour search (s).
    pub time_neighbour_s: f64,
    /// Wall time of the contact update and warm start (s).
    pub time_contacts_s: f64,
    /// Wall time of the Gauss–Seidel solve (s).
    pub time_solve_s: f64,
    /// Wall time of the integration and bookkeeping (s).
    pub time_integrate_s: f64,
    /// Threads the step ran on (a split domain uses a team while it pays off; the result does
    /// not depend on it).
    #[serde(default)]
    pub threads: usize,
}

/// Counters summed over all steps since the world was built or loaded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepTotals {
    /// Steps.
    pub steps: u64,
    /// Gauss–Seidel sweeps.
    pub iterations: u64,
    /// Local contact solves.
    pub contact_updates: u64,
    /// Neighbour search time (s).
    pub time_neighbour_s: f64,
    /// Contact update time (s).
    pub time_contacts_s: f64,
    /// Solver time (s).
    pub time_solve_s: f64,
    /// Integration time (s).
    pub time_integrate_s: f64,
    /// Steps that ran on more than one thread.
    #[serde(default)]
    pub team_steps: u64,
}

/// Outcome of [`World::run_until_static`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// Steps done.
    pub steps: u64,
    /// Whether the static criteria were met (else the step budget ran out).
    pub reached_static: bool,
    /// Total Gauss–Seidel sweeps.
    pub iterations: u64,
    /// Total local solves.
    pub contact_updates: u64,
    /// Wall time (s).
    pub wall_time_s: f64,
}

#[derive(Debug, Default, Clone)]
struct Scratch {
    cells: CellList,
    bodies: Vec<SolverBody>,
    /// Each strip's contacts (one strip when the domain is not split).
    strip_contacts: Vec<StripContacts>,
    /// Cell-column bounds of the strips (strips + 1).
    strip_columns: Vec<usize>,
    /// Solver-body bounds of the strips (strips + 1).
    strip_bodies: Vec<usize>,
    /// Contacts with pistons when the domain is split (swept on one thread).
    pistons: Vec<WallContact>,
    /// Scatter buffer of the impulse sort.
    sort_buffer: Vec<StoredImpulse>,
    /// Where each disc's stored pair impulses start (see `ContactBuild::impulse_start`).
    impulse_start: Vec<u32>,
    last_dt: f64,
    solver_walls: Vec<SolverWall>,
    /// When the split step uses a team of threads.
    policy: TeamPolicy,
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
        let cells =
            (sc.cells.order.capacity() + sc.cells.rank.capacity() + sc.cells.cell_start.capacity())
                * 4
                + sc.cells.scratch_bytes();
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
            + sc.bodies.capacity() * size_of::<SolverBody>()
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
                }
            })
            .collect()
    }

    /// Set the velocity (along +x/+y) of a kinematic wall, to take effect from the next step.
    pub fn set_wall_velocity(&mut self, index: usize, velocity: f64) -> Result<()> {
        finite("wall.velocity", velocity)?;
        let n = self.walls.len();
        let w = self.walls.get_mut(index).ok_or_else(|| {
            DemError::InvalidConfiguration(format!("no wall {index} (there are {n})"))
        })?;
        if !matches!(w.kind, WallKind::Kinematic) {
            return Err(DemError::InvalidConfiguration(format!(
                "wall {index} is not kinematic, its velocity cannot be prescribed"
            )));
        }
        w.velocity = velocity;
        Ok(())
    }

    /// Command a kinematic wall to reach `position` at the end of the next step (sets its
    /// velocity to `(position − current) / Δt`): the twin's position-driven plates.
    pub fn set_wall_target_position(&mut self, index: usize, position: f64) -> Result<()> {
        finite("wall.target_position", position)?;
        let current = self
            .walls
            .get(index)
            .map(|w| w.position)
            .ok_or_else(|| DemError::InvalidConfiguration(format!("no wall {index}")))?;
        self.set_wall_velocity(index, (position - current) / self.solver.time_step)
    }

    /// Set the stress (force per length) on a piston wall, from the next step.
    pub fn set_piston_stress(&mut self, index: usize, stress: f64) -> Result<()> {
        finite("wall.piston.stress", stress)?;
        match self.walls.get_mut(index).map(|w| &mut w.kind) {
            Some(WallKind::Piston { stress: s, .. }) => {
                *s = stress;
                Ok(())
            }
            _ => Err(DemError::InvalidConfiguration(format!(
                "wall {index} is not a piston"
            ))),
        }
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
        let d = &self.discs;
        (0..d.len())
            .map(|i| {
                0.5 * d.mass[i] * (d.vx[i] * d.vx[i] + d.vy[i] * d.vy[i])
                    + 0.5 * d.inertia(i) * d.omega[i] * d.omega[i]
            })
            .sum()
    }

    /// SHA-256 of the bit patterns of all disc positions, velocities and angles, the walls and
    /// the time: the golden hash of the determinism test.
    pub fn state_hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        let d = &self.discs;
        for v in [&d.x, &d.y, &d.vx, &d.vy, &d.angle, &d.omega] {
            for x in v.iter() {
                h.update(x.to_bits().to_le_bytes());
            }
        }
        for w in &self.walls {
            h.update(w.position.to_bits().to_le_bytes());
            h.update(w.velocity.to_bits().to_le_bytes());
        }
        h.update(self.time.to_bits().to_le_bytes());
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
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

    /// Advance by one time step.
    pub fn step(&mut self) -> Result<StepStats> {
        self.validate_parameters()?;
        self.discs.check_lengths()?;
        let t0 = Instant::now();
        let n = self.discs.len();
        let dt = self.solver.time_step;
        let law = self.contact_law;
        let wl = self.wall_law;
        let period = self.periodic.map(|p| Period {
            x_min: p.x_min,
            length: p.length,
        });
        let mut stats = StepStats::default();

        // Stage 1: neighbour search.
        let mut vmax: f64 = 0.0;
        let mut rmax: f64 = 0.0;
        let mut rsum = 0.0;
        for i in 0..n {
            let v2 = self.discs.vx[i].powi(2) + self.discs.vy[i].powi(2);
            vmax = vmax.max(v2);
            rmax = rmax.max(self.discs.radius[i]);
            rsum += self.discs.radius[i];
        }
        let mut vmax = vmax.sqrt();
        for w in &self.walls {
            vmax = vmax.max(w.velocity.abs());
        }
        let rmean = if n > 0 { rsum / n as f64 } else { 1.0 };
        let alert = self
            .solver
            .alert_distance
            .max(law.cohesion_range + 4.0 * vmax * dt + 1e-9 * rmax);
        stats.alert_distance = alert;
        let strips_wanted = self.solver.strips as usize;
        let mut load_lengths = Vec::with_capacity(self.walls.len());
        for w in &self.walls {
            load_lengths.push(match w.kind {
                WallKind::Piston { .. } => self.load_length(w.side)?,
                _ => 0.0,
            });
        }
        let sc = &mut self.scratch;
        let reach = 2.0 * rmax + alert;
        sc.cells.build(&self.discs.x, &self.discs.y, reach, period);
        let nx = sc.cells.nx;
        let strips = strips_wanted.min(nx).max(1);
        // Strip bounds in cell columns, balanced by disc count (a pure function of the state,
        // so the split is the same on any number of threads); every strip keeps one column.
        sc.strip_columns.clear();
        sc.strip_columns.push(0);
        for k in 1..strips {
            let target = k * n / strips;
            let mut c = sc.strip_columns[k - 1] + 1;
            while c < nx - (strips - k) && sc.cells.column_range(c, c).0 < target {
                c += 1;
            }
            sc.strip_columns.push(c);
        }
        sc.strip_columns.push(nx);
        sc.strip_bodies.clear();
        for &c in &sc.strip_columns {
            sc.strip_bodies.push(sc.cells.column_range(c, c).0);
        }
        let t1 = Instant::now();

        // Stage 2: contact update (solver bodies, candidates, local frames, warm start).
        let d = &self.discs;
        sc.last_dt = dt;
        sc.solver_walls.clear();
        for (k, w) in self.walls.iter().enumerate() {
            let mut velocity = w.velocity;
            let mut inv_m = 0.0;
            if let WallKind::Piston { mass, stress } = w.kind {
                let len = load_lengths[k];
                let n_axis = if w.side.is_vertical() {
                    w.side.normal()[0]
                } else {
                    w.side.normal()[1]
                };
                velocity += dt * stress * len * n_axis / mass;
                inv_m = 1.0 / mass;
            }
            sc.solver_walls.push(SolverWall {
                velocity,
                inv_m,
                vertical: w.side.is_vertical(),
            });
        }
        // Index the stored impulses by their lower disc (pair keys are `lo << 32 | hi`, sorted;
        // wall keys sort after every pair).
        sc.impulse_start.clear();
        sc.impulse_start.resize(n + 1, 0);
        for p in &self.impulses {
            let lo = (p.key >> 32) as usize;
            if lo >= n {
                break;
            }
            sc.impulse_start[lo + 1] += 1;
        }
        for i in 0..n {
            sc.impulse_start[i + 1] += sc.impulse_start[i];
        }
        // The contact update reads the walls as they start the step; the sweeps move pistons.
        let walls_at_start = sc.solver_walls.clone();
        sc.bodies.resize_with(n, SolverBody::default);
        sc.strip_contacts.truncate(strips);
        sc.strip_contacts
            .resize_with(strips, StripContacts::default);
        let build = ContactBuild {
            discs: d,
            cells: &sc.cells,
            bodies: &sc.bodies,
            strip_columns: &sc.strip_columns,
            strip_bodies: &sc.strip_bodies,
            impulses: &self.impulses,
            impulse_start: &sc.impulse_start,
            walls: &self.walls,
            solver_walls: &walls_at_start,
            law,
            wall_law: wl,
            dt,
            gravity: self.solver.gravity,
            alert,
            reach,
            period,
            single: strips == 1,
        };

        // Sweep order: one generator per strip interior (index k), per boundary (strips + 1 + k)
        // and one for the walls (strips + 1 with one strip, strips with several).
        let seed = self.solver.seed;
        let step_index = self.steps;
        let rng = |g: usize| {
            let mut r = ChaCha8Rng::seed_from_u64(
                seed ^ (g as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            r.set_stream(step_index);
            r
        };
        let order = self.solver.sweep_order;
        let conv = self.solver.convergence;
        let max_iterations = self.solver.max_iterations;
        let c2 = conv.velocity_norm != VelocityNorm::Off;
        let judge = |iterations: u32, norms: &SweepNorms| {
            let cnt = norms.count.max(1) as f64;
            let impulse_change = if norms.sum_p > 0.0 {
                norms.sum_dp / norms.sum_p
            } else {
                0.0
            };
            let mean_overlap = norms.sum_overlap / cnt / rmean;
            let vf2 = conv.velocity_floor * conv.velocity_floor;
            let quad_norm = (norms.sum_du2 / (norms.sum_u2 + cnt * vf2)).sqrt();
            let max_norm = (norms.max_du2 / (norms.sum_u2 / cnt + vf2)).sqrt();
            let c1 =
                impulse_change < conv.impulse_tolerance && mean_overlap < conv.overlap_tolerance;
            let c2 = match conv.velocity_norm {
                VelocityNorm::Off => true,
                VelocityNorm::Quad => quad_norm < conv.velocity_tolerance,
                VelocityNorm::Maxm => max_norm < conv.velocity_tolerance,
            };
            let converged = iterations >= conv.min_iterations && c1 && c2;
            (impulse_change, mean_overlap, quad_norm, max_norm, converged)
        };
        let mut iterations = 0u32;
        let mut last = SweepNorms::default();
        let mut team_threads = 1;
        let t2;
        if strips == 1 {
            // One strip: the plain serial step, every wall contact after the discs.
            build.init_bodies(0, n);
            let lists = &mut sc.strip_contacts[0];
            build.strip(0, lists);
            warm_pairs(&lists.interior, &sc.bodies);
            warm_walls(&lists.walls, &sc.bodies, Some(&mut sc.solver_walls));
            t2 = Instant::now();

            // Stage 3: nonlinear Gauss–Seidel.
            let (mut pair_rng, mut wall_rng) = (rng(0), rng(2));
            let StripContacts {
                interior, walls, ..
            } = lists;
            let mut converged = interior.is_empty() && walls.is_empty();
            while !converged && iterations < max_iterations {
                let shuffle = match order {
                    SweepOrder::Spatial => false,
                    SweepOrder::ShuffledPerStep => iterations == 0,
                    SweepOrder::ShuffledPerIteration => true,
                };
                if shuffle {
                    interior.shuffle(&mut pair_rng);
                    walls.shuffle(&mut wall_rng);
                }
                let mut norms = SweepNorms::default();
                sweep_pairs(interior, &sc.bodies, dt, c2, &mut norms);
                for c in walls.iter_mut() {
                    contact_disc_wall(c, &sc.bodies, &mut sc.solver_walls, dt, &mut norms);
                }
                iterations += 1;
                converged = judge(iterations, &norms).4;
                last = norms;
            }
        } else {
            // Several strips: a team of threads does the bodies, the contacts, the warm start
            // and the sweeps (see `team`).
            let mut rngs: Vec<ChaCha8Rng> = (0..strips)
                .map(rng)
                .chain((0..strips).map(|k| rng(strips + 1 + k)))
                .chain(std::iter::once(rng(strips)))
                .collect();
            let done = |it: u32, norms: &SweepNorms| judge(it, norms).4 || it >= max_iterations;
            team_threads = sc.policy.threads(rayon::current_num_threads()).min(strips);
            let report = team::run_step(
                TeamStep {
                    build: &build,
                    strips: &mut sc.strip_contacts,
                    pistons: &mut sc.pistons,
                    solver_walls: &mut sc.solver_walls,
                    rngs: &mut rngs,
                    periodic: period.is_some(),
                    velocity_norms: c2,
                    shuffle_first: order != SweepOrder::Spatial,
                    shuffle_every_iteration: order == SweepOrder::ShuffledPerIteration,
                    threads: team_threads,
                },
                &done,
            );
            iterations = report.iterations;
            last = report.norms;
            t2 = t1 + std::time::Duration::from_secs_f64(report.contact_update_s);
        }
        if strips == 1 {
            // (left over from a split step)
            sc.pistons.clear();
        }
        let (mut pair_count, mut wall_count) = (0, sc.pistons.len());
        for s in &sc.strip_contacts {
            pair_count += s.interior.len() + s.boundary.len();
            wall_count += s.walls.len();
        }
        stats.pair_contacts = pair_count;
        stats.wall_contacts = wall_count;
        let total_contacts = pair_count + wall_count;
        let converged = total_contacts == 0 || (iterations > 0 && judge(iterations, &last).4);
        if iterations > 0 {
            let (ic, mo, qn, mn, _) = judge(iterations, &last);
            stats.impulse_change = ic;
            stats.mean_overlap = mo;
            stats.quad_norm = qn;
            stats.max_norm = mn;
        }
        stats.iterations = iterations;
        stats.converged = converged;
        stats.contact_updates = iterations as u64 * total_contacts as u64;
        let t3 = Instant::now();

        // Stage 4: integrate and book-keep.
        // The last step's impulses are read: reuse their buffer.
        let mut stored = std::mem::take(&mut self.impulses);
        stored.clear();
        for s in &sc.strip_contacts {
            for c in s.interior.iter().chain(&s.boundary) {
                let pn = c.pn - c.shift;
                if pn != 0.0 || c.pt != 0.0 || c.mr != 0.0 {
                    stored.push(StoredImpulse {
                        key: c.key,
                        normal: pn,
                        tangential: c.pt,
                        rolling: c.mr,
                    });
                }
            }
        }
        self.wall_forces.clear();
        self.wall_forces
            .resize(self.walls.len(), WallForces::default());
        self.wall_contact_forces.clear();
        let wall_lists = sc
            .strip_contacts
            .iter()
            .map(|s| &s.walls)
            .chain(std::iter::once(&sc.pistons));
        for c in wall_lists.flatten() {
            let pn = c.pn - c.shift;
            if pn == 0.0 && c.pt == 0.0 && c.mr == 0.0 {
                continue;
            }
            stored.push(StoredImpulse {
                key: c.key,
                normal: pn,
                tangential: c.pt,
                rolling: c.mr,
            });
            let fx = -(pn * c.nx - c.pt * c.ny) / dt;
            let fy = -(pn * c.ny + c.pt * c.nx) / dt;
            let torque = -c.mr / dt;
            let wf = &mut self.wall_forces[c.wall as usize];
            wf.force[0] += fx;
            wf.force[1] += fy;
            wf.moment_about_origin += c.point[0] * fy - c.point[1] * fx + torque;
            wf.contacts += 1;
            self.wall_contact_forces.push(WallContactForce {
                wall: c.wall as usize,
                disc: sc.cells.order[c.disc as usize] as usize,
                point: c.point,
                force: [fx, fy],
                torque,
            });
        }
        for (k, w) in self.walls.iter().enumerate() {
            let nrm = w.side.normal();
            let wf = &mut self.wall_forces[k];
            wf.normal_force = -(wf.force[0] * nrm[0] + wf.force[1] * nrm[1]);
            wf.tangential_force = -wf.force[0] * nrm[1] + wf.force[1] * nrm[0];
        }
        // The impulse index was only needed by the contact update: its buffer counts the sort
        // (the next step indexes the sorted impulses afresh).
        sort_by_key_buckets(&mut stored, &mut sc.sort_buffer, &mut sc.impulse_start, n);
        self.impulses = stored;

        let dd = &mut self.discs;
        let rank = &sc.cells.rank;
        let bodies = &sc.bodies;
        let integrate = |i: usize,
                         (x, y, vx, vy, angle, omega): (
            &mut f64,
            &mut f64,
            &mut f64,
            &mut f64,
            &mut f64,
            &mut f64,
        )| {
            let (bvx, bvy, bw) = bodies[rank[i] as usize].velocity();
            *vx = bvx;
            *vy = bvy;
            *omega = bw;
            *x += dt * bvx;
            *y += dt * bvy;
            *angle += dt * bw;
            if let Some(p) = period {
                let u = *x - p.x_min;
                if !(0.0..p.length).contains(&u) {
                    *x = p.x_min + u.rem_euclid(p.length);
                }
            }
        };
        if strips == 1 {
            let arrays =
                dd.x.iter_mut()
                    .zip(dd.y.iter_mut())
                    .zip(dd.vx.iter_mut())
                    .zip(dd.vy.iter_mut())
                    .zip(dd.angle.iter_mut())
                    .zip(dd.omega.iter_mut());
            for (i, (((((x, y), vx), vy), angle), omega)) in arrays.enumerate() {
                integrate(i, (x, y, vx, vy, angle, omega));
            }
        } else {
            (
                dd.x.par_iter_mut(),
                dd.y.par_iter_mut(),
                dd.vx.par_iter_mut(),
                dd.vy.par_iter_mut(),
                dd.angle.par_iter_mut(),
                dd.omega.par_iter_mut(),
            )
                .into_par_iter()
                .enumerate()
                .for_each(|(i, arrays)| integrate(i, arrays));
        }
        for (k, w) in self.walls.iter_mut().enumerate() {
            match w.kind {
                WallKind::Fixed => {}
                WallKind::Kinematic => w.position += dt * w.velocity,
                WallKind::Piston { .. } => {
                    w.velocity = sc.solver_walls[k].velocity;
                    w.position += dt * w.velocity;
                }
            }
        }
        self.time += dt;
        self.steps += 1;
        let t4 = Instant::now();
        stats.time_neighbour_s = (t1 - t0).as_secs_f64();
        stats.time_contacts_s = (t2 - t1).as_secs_f64();
        stats.time_solve_s = (t3 - t2).as_secs_f64();
        stats.time_integrate_s = (t4 - t3).as_secs_f64();
        stats.threads = team_threads;
        if strips > 1 && stats.contact_updates > 0 {
            sc.policy.record(
                team_threads,
                (t4 - t1).as_secs_f64() / stats.contact_updates as f64,
            );
        }
        if !dd.x.iter().chain(dd.y.iter()).all(|v| v.is_finite()) {
            return Err(DemError::InvalidConfiguration(format!(
                "the state became non-finite at step {}: check the time step and loads",
                self.steps
            )));
        }
        self.last_stats = stats;
        let t = &mut self.totals;
        t.steps += 1;
        t.iterations += stats.iterations as u64;
        t.contact_updates += stats.contact_updates;
        t.time_neighbour_s += stats.time_neighbour_s;
        t.time_contacts_s += stats.time_contacts_s;
        t.time_solve_s += stats.time_solve_s;
        t.time_integrate_s += stats.time_integrate_s;
        t.team_steps += u64::from(stats.threads > 1);
        Ok(stats)
    }

    /// Step until `criteria` say the packing is static, or `max_steps` are done.
    pub fn run_until_static(
        &mut self,
        criteria: &StaticCriteria,
        max_steps: u64,
    ) -> Result<RunReport> {
        criteria.validate()?;
        let start = Instant::now();
        let mut report = RunReport {
            steps: 0,
            reached_static: false,
            iterations: 0,
            contact_updates: 0,
            wall_time_s: 0.0,
        };
        let mut detector = criteria.detector();
        while report.steps < max_steps {
            let s = self.step()?;
            report.steps += 1;
            report.iterations += s.iterations as u64;
            report.contact_updates += s.contact_updates;
            if detector.update(self) {
                report.reached_static = true;
                break;
            }
        }
        report.wall_time_s = start.elapsed().as_secs_f64();
        Ok(report)
    }
}
