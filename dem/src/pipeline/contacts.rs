//! Stage 2 of a step: everything the contact update reads. The walls as the solver sees them
//! (a piston starts the step at the velocity its load gives it), the index of the last step's
//! impulses by lower disc, and the buffers the strips fill; the candidates themselves are built
//! by the solve stage, strip by strip (see [`crate::candidates`]).

use crate::broadphase::Period;
use crate::candidates::ContactBuild;
use crate::candidates::StripContacts;
use crate::contact::{SolverBody, SolverWall, StoredImpulse};
use crate::discs::Discs;
use crate::params::{ContactLaw, WallLaw};
use crate::pipeline::neighbours::{Grid, Neighbourhood};
use crate::wall::{Wall, WallKind};

/// The buffers the contact update reads, kept from step to step.
#[derive(Debug, Default, Clone)]
pub(crate) struct Buffers {
    /// Solver bodies in the cell list's order.
    pub bodies: Vec<SolverBody>,
    /// Where each disc's stored pair impulses start (see `ContactBuild::impulse_start`); the
    /// impulse sort reuses it as its bucket counts.
    pub impulse_start: Vec<u32>,
    /// The solver walls as they start the step (the sweeps move pistons in their own copy).
    pub walls_at_start: Vec<SolverWall>,
}

/// What the world gives the contact update.
pub(crate) struct Inputs<'a> {
    pub discs: &'a Discs,
    pub walls: &'a [Wall],
    /// Load length of each wall (used by pistons only: the box extent along the wall).
    pub load_lengths: &'a [f64],
    /// The last step's impulses, sorted by key.
    pub impulses: &'a [StoredImpulse],
    pub law: ContactLaw,
    pub wall_law: WallLaw,
    pub dt: f64,
    /// Gravity (acceleration along −y).
    pub gravity: f64,
    pub period: Option<Period>,
}

/// Prepare this step's contact update: fill `solver_walls` (which the sweeps then move),
/// index the stored impulses, size the bodies and one contact list per strip, and hand out
/// what the strips read.
pub(crate) fn prepare<'a>(
    input: Inputs<'a>,
    near: &Neighbourhood,
    grid: &'a Grid,
    buffers: &'a mut Buffers,
    solver_walls: &mut Vec<SolverWall>,
    strip_contacts: &mut Vec<StripContacts>,
) -> ContactBuild<'a> {
    let n = input.discs.len();
    let dt = input.dt;
    solver_walls.clear();
    for (k, w) in input.walls.iter().enumerate() {
        let mut velocity = w.velocity;
        let mut inv_m = 0.0;
        if let WallKind::Piston { mass, stress } = w.kind {
            let len = input.load_lengths[k];
            let n_axis = if w.side.is_vertical() {
                w.side.normal()[0]
            } else {
                w.side.normal()[1]
            };
            velocity += dt * stress * len * n_axis / mass;
            inv_m = 1.0 / mass;
        }
        solver_walls.push(SolverWall {
            velocity,
            inv_m,
            vertical: w.side.is_vertical(),
        });
    }
    index_impulses(input.impulses, n, &mut buffers.impulse_start);
    // The contact update reads the walls as they start the step; the sweeps move pistons.
    buffers.walls_at_start.clear();
    buffers.walls_at_start.extend_from_slice(solver_walls);
    buffers.bodies.resize_with(n, SolverBody::default);
    strip_contacts.truncate(near.strips);
    strip_contacts.resize_with(near.strips, StripContacts::default);
    ContactBuild {
        discs: input.discs,
        cells: &grid.cells,
        bodies: &buffers.bodies,
        strip_columns: &grid.strip_columns,
        strip_bodies: &grid.strip_bodies,
        impulses: input.impulses,
        impulse_start: &buffers.impulse_start,
        walls: input.walls,
        solver_walls: &buffers.walls_at_start,
        law: input.law,
        wall_law: input.wall_law,
        dt,
        gravity: input.gravity,
        alert: near.alert,
        reach: near.reach,
        period: input.period,
        single: near.strips == 1,
    }
}

/// Index the stored impulses by their lower disc (pair keys are `lo << 32 | hi`, sorted; wall
/// keys sort after every pair): `start[i]..start[i + 1]` are disc `i`'s pairs.
fn index_impulses(impulses: &[StoredImpulse], n: usize, start: &mut Vec<u32>) {
    start.clear();
    start.resize(n + 1, 0);
    for p in impulses {
        let lo = (p.key >> 32) as usize;
        if lo >= n {
            break;
        }
        start[lo + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
}
