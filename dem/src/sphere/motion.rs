//! Stages 5 and 6 of a 3D step: the spheres move with the velocities the solve left in their
//! solver bodies (x += Δt v, with the new v) and wrap into the periodic cell; the walls book
//! their reactions from this step's impulses, then move (a kinematic wall at its prescribed
//! velocity, a piston at the velocity the solve gave it).

use crate::sphere::boundary::{Periodicity, SphereWall, SphereWallContactForce, SphereWallForces};
use crate::sphere::local::{Body3, SolverWall3, SphereWallContact, axpy, cross};
use crate::sphere::spheres::Spheres;
use crate::wall::WallKind;

/// Wrap every centre into the periodic cell (the minimal image assumes it); a no-op for a
/// state the steps made.
pub(crate) fn wrap(spheres: &mut Spheres, period: &Periodicity) {
    for (p, xs) in [(period.x, &mut spheres.x), (period.y, &mut spheres.y)] {
        if let Some(p) = p {
            for x in xs.iter_mut() {
                let u = *x - p.min;
                if !(0.0..p.length).contains(&u) {
                    *x = p.min + u.rem_euclid(p.length);
                }
            }
        }
    }
}

/// Move every sphere by `dt` with its solved velocity; `rank` maps a sphere to its body.
pub(crate) fn integrate(
    spheres: &mut Spheres,
    bodies: &[Body3],
    rank: &[u32],
    dt: f64,
    period: &Periodicity,
) {
    let s = spheres;
    for i in 0..s.len() {
        let b = &bodies[rank[i] as usize];
        s.v[i] = b.v;
        s.omega[i] = b.w;
        s.x[i] += dt * b.v[0];
        s.y[i] += dt * b.v[1];
        s.z[i] += dt * b.v[2];
    }
    wrap(s, period);
}

/// Book this step's reactions on the walls (the opposite of what the contacts gave the
/// spheres), then move the walls by one step.
#[allow(clippy::too_many_arguments)]
pub(crate) fn walls<'a>(
    walls: &mut [SphereWall],
    contacts: impl Iterator<Item = &'a SphereWallContact>,
    solver_walls: &[SolverWall3],
    spheres: &Spheres,
    order: &[u32],
    dt: f64,
    forces: &mut Vec<SphereWallForces>,
    contact_forces: &mut Vec<SphereWallContactForce>,
) {
    forces.clear();
    forces.resize(walls.len(), SphereWallForces::default());
    contact_forces.clear();
    for c in contacts {
        let pn = c.pn - c.shift;
        if pn == 0.0 && c.pt == [0.0; 3] && c.mr == [0.0; 3] && c.mtor == 0.0 {
            continue;
        }
        let axis = solver_walls[c.wall as usize].axis;
        let n = c.normal(axis);
        let f = axpy(pn, n, c.pt).map(|v| -v / dt);
        let torque = axpy(c.mtor, n, c.mr).map(|v| -v / dt);
        let i = order[c.sphere as usize] as usize;
        let mut point = spheres.centre(i);
        point[axis] = walls[c.wall as usize].position;
        let wf = &mut forces[c.wall as usize];
        let pxf = cross(point, f);
        for k in 0..3 {
            wf.force[k] += f[k];
            wf.moment_about_origin[k] += pxf[k] + torque[k];
        }
        wf.contacts += 1;
        contact_forces.push(SphereWallContactForce {
            wall: c.wall as usize,
            sphere: i,
            point,
            force: f,
            torque,
        });
    }
    for (k, w) in walls.iter_mut().enumerate() {
        let wf = &mut forces[k];
        wf.normal_force = -wf.force[w.face.axis()] * w.face.sign();
        match w.kind {
            WallKind::Fixed => {}
            WallKind::Kinematic => w.position += dt * w.velocity,
            WallKind::Piston { .. } => {
                w.velocity = solver_walls[k].velocity;
                w.position += dt * w.velocity;
            }
        }
    }
}
