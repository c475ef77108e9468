//! Stage 6 of a step: the walls. Their reactions (total force, moment and per-contact forces,
//! from this step's contact impulses), then their motion: a kinematic wall at its prescribed
//! velocity, a piston at the velocity the solve gave it.

use crate::candidates::StripContacts;
use crate::contact::{SolverWall, WallContact};
use crate::wall::{Wall, WallContactForce, WallForces, WallKind};

/// This step's wall contacts and what the solve made of the walls.
pub(crate) struct Solved<'a> {
    /// Each strip's wall contacts are read, then the pistons'.
    pub strips: &'a [StripContacts],
    pub pistons: &'a [WallContact],
    pub solver_walls: &'a [SolverWall],
    /// Solver index → disc index (the contacts name solver bodies).
    pub order: &'a [u32],
    pub dt: f64,
}

/// Where the reactions go.
pub(crate) struct Reactions<'a> {
    /// One per wall.
    pub forces: &'a mut Vec<WallForces>,
    /// One per wall contact with a non-zero impulse.
    pub contact_forces: &'a mut Vec<WallContactForce>,
}

/// Book this step's reactions on `walls`, then move them by one step.
pub(crate) fn update(walls: &mut [Wall], solved: &Solved<'_>, out: Reactions<'_>) {
    reactions(walls, solved, out);
    let dt = solved.dt;
    for (k, w) in walls.iter_mut().enumerate() {
        match w.kind {
            WallKind::Fixed => {}
            WallKind::Kinematic => w.position += dt * w.velocity,
            WallKind::Piston { .. } => {
                w.velocity = solved.solver_walls[k].velocity;
                w.position += dt * w.velocity;
            }
        }
    }
}

/// The force and moment on each wall (the opposite of what its contacts gave the discs), and
/// each contact's share.
fn reactions(walls: &[Wall], solved: &Solved<'_>, out: Reactions<'_>) {
    let dt = solved.dt;
    out.forces.clear();
    out.forces.resize(walls.len(), WallForces::default());
    out.contact_forces.clear();
    let contacts = solved
        .strips
        .iter()
        .flat_map(|s| &s.walls)
        .chain(solved.pistons);
    for c in contacts {
        let pn = c.pn - c.shift;
        if pn == 0.0 && c.pt == 0.0 && c.mr == 0.0 {
            continue;
        }
        let fx = -(pn * c.nx - c.pt * c.ny) / dt;
        let fy = -(pn * c.ny + c.pt * c.nx) / dt;
        let torque = -c.mr / dt;
        let wf = &mut out.forces[c.wall as usize];
        wf.force[0] += fx;
        wf.force[1] += fy;
        wf.moment_about_origin += c.point[0] * fy - c.point[1] * fx + torque;
        wf.contacts += 1;
        out.contact_forces.push(WallContactForce {
            wall: c.wall as usize,
            disc: solved.order[c.disc as usize] as usize,
            point: c.point,
            force: [fx, fy],
            torque,
        });
    }
    for (k, w) in walls.iter().enumerate() {
        let nrm = w.side.normal();
        let wf = &mut out.forces[k];
        wf.normal_force = -(wf.force[0] * nrm[0] + wf.force[1] * nrm[1]);
        wf.tangential_force = -wf.force[0] * nrm[1] + wf.force[1] * nrm[0];
    }
}
