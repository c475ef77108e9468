//! Stage 2 of a 3D step: the candidate contacts with their frames, Delassus terms and
//! warm-start impulses, and the solver bodies with their free velocities.

use crate::sphere::boundary::{Periodicity, SphereWall};
use crate::sphere::capacity::{clear_for_refill, trim_after_refill};
use crate::sphere::cells::{Candidate3, CellList3};
use crate::sphere::impulses::{Lookup, SphereImpulse, pair_key, wall_key};
use crate::sphere::law::{SphereLaw, SphereWallLaw};
use crate::sphere::local::{
    Body3, BodyAccess, Coefficients, SolverWall3, SpherePair, SphereWallContact, V3, axpy, cross,
    project_disc, project_interval, tangential_part,
};
use crate::sphere::spheres::Spheres;
use crate::wall::WallKind;

/// Everything the contact update reads.
pub(crate) struct Build<'a> {
    pub spheres: &'a Spheres,
    pub cells: &'a CellList3,
    pub lookup: Lookup<'a>,
    pub law: SphereLaw,
    pub wall_law: SphereWallLaw,
    pub dt: f64,
    /// Gravity (acceleration along −z).
    pub gravity: f64,
    /// Gap below which a pair is a candidate (length).
    pub alert: f64,
    /// Largest centre distance of a candidate pair (length).
    pub reach: f64,
    pub period: Periodicity,
}

/// The warm-start impulses `(P', P_t, M_r, M_tor)` of a persisting contact: the stored ones,
/// shifted by this step's cohesion, turned into this step's tangent plane (the normal has moved
/// a little) and clipped to this step's bounds.
fn warm_start(
    p: &SphereImpulse,
    n: V3,
    shift: f64,
    k: &Coefficients,
    lever: f64,
) -> (f64, V3, V3, f64) {
    let pn = (p.normal + shift).max(0.0);
    let load = if k.normal_only {
        (pn - shift).max(0.0)
    } else {
        pn
    };
    (
        pn,
        project_disc(tangential_part(p.tangential, n), k.mu * pn),
        project_disc(tangential_part(p.rolling, n), k.roll * lever * load),
        project_interval(p.torsion, k.twist * lever * load),
    )
}

impl Build<'_> {
    /// Solver body `sb` (sphere `order[sb]`): the free velocities `v + Δt F_ext / m − Δt g ẑ`,
    /// `ω + Δt T_ext / I` and the inverse mass and inertia.
    #[inline]
    fn body(&self, sb: usize) -> Body3 {
        let s = self.spheres;
        let dt = self.dt;
        let i = self.cells.order[sb] as usize;
        let (inv_m, inv_i) = (1.0 / s.mass[i], 1.0 / s.inertia(i));
        let mut v = axpy(dt * inv_m, s.force[i], s.v[i]);
        v[2] -= dt * self.gravity;
        Body3 {
            v,
            w: axpy(dt * inv_i, s.torque[i], s.omega[i]),
            inv_m,
            inv_i,
        }
    }

    /// Fill `bodies` (solver order) with every sphere's body.
    pub fn bodies(&self, bodies: &mut Vec<Body3>) {
        bodies.clear();
        bodies.extend((0..self.cells.order.len()).map(|sb| self.body(sb)));
    }

    /// Fill a block of bodies (solver indices from `base`) in place.
    pub fn fill_bodies(&self, base: usize, out: &mut [Body3]) {
        for (j, b) in out.iter_mut().enumerate() {
            *b = self.body(base + j);
        }
    }

    /// The inverse mass and inertia of solver body `sb`, from the spheres (the same bits as
    /// its body's): a strip's contact update reads them for bodies of the next strip, whose
    /// block another thread may be filling.
    pub fn inverse_inertia(&self, sb: usize) -> (f64, f64) {
        let i = self.cells.order[sb] as usize;
        (1.0 / self.spheres.mass[i], 1.0 / self.spheres.inertia(i))
    }

    /// Fill `out` with the sphere–sphere candidates (gap below the alert distance), oriented
    /// from the lower sphere index to the higher.
    pub fn pairs(&self, bodies: &[Body3], out: &mut Vec<SpherePair>) {
        clear_for_refill(out);
        let inv = |sb: usize| (bodies[sb].inv_m, bodies[sb].inv_i);
        let s = self.spheres;
        let pos = [&s.x[..], &s.y[..], &s.z[..]];
        self.cells
            .for_each_pair(pos, self.reach, &self.period, |cand| {
                if let Some(c) = self.pair(cand, inv) {
                    out.push(c);
                }
            });
        trim_after_refill(out);
    }

    /// The contact of candidate `cand` (None when its gap is not below the alert distance).
    #[inline]
    pub fn pair(&self, cand: Candidate3, inv: impl Fn(usize) -> (f64, f64)) -> Option<SpherePair> {
        let s = self.spheres;
        let law = self.law;
        let dt = self.dt;
        let k = law.coefficients(dt);
        let cells = self.cells;
        let (sa, sb) = (cand.a as usize, cand.b as usize);
        let (ia, ib) = (cells.order[sa] as usize, cells.order[sb] as usize);
        let gap = cand.dist - s.radius[ia] - s.radius[ib];
        if gap >= self.alert || cand.dist <= 0.0 {
            return None;
        }
        let (sa, sb, ia, ib, sign) = if ia < ib {
            (sa, sb, ia, ib, 1.0)
        } else {
            (sb, sa, ib, ia, -1.0)
        };
        let (ra, rb) = (s.radius[ia], s.radius[ib]);
        let inv_d = sign / cand.dist;
        let n = [cand.d[0] * inv_d, cand.d[1] * inv_d, cand.d[2] * inv_d];
        let chi = gap <= law.cohesion_range && law.cohesion_force > 0.0;
        let ((ma, ja), (mb, jb)) = (inv(sa), inv(sb));
        let wnn = ma + mb;
        let wtt = wnn + ra * ra * ja + rb * rb * jb;
        let wrr = ja + jb;
        let mut c = SpherePair::new(
            sa as u32,
            sb as u32,
            chi,
            n,
            ra,
            rb,
            gap.max(0.0) / dt,
            gap,
            [1.0 / wnn, 1.0 / wtt, 1.0 / wrr],
        );
        if let Some(p) = self.lookup.pair(ia, pair_key(ia, ib)) {
            let shift = c.shift(&k);
            (c.pn, c.pt, c.mr, c.mtor) = warm_start(p, n, shift, &k, k.lever(ra, rb));
        }
        Some(c)
    }

    /// Fill `out` with the sphere–wall candidates, wall by wall.
    pub fn walls(
        &self,
        walls: &[SphereWall],
        solver_walls: &[SolverWall3],
        bodies: &[Body3],
        out: &mut Vec<SphereWallContact>,
    ) {
        clear_for_refill(out);
        for kw in 0..walls.len() {
            self.wall_contacts(walls, solver_walls, kw, 0, bodies, out);
        }
        trim_after_refill(out);
    }

    /// Append the candidates of wall `kw` with the bodies of a block (solver indices from
    /// `base`).
    pub fn wall_contacts(
        &self,
        walls: &[SphereWall],
        solver_walls: &[SolverWall3],
        kw: usize,
        base: usize,
        bodies: &[Body3],
        out: &mut Vec<SphereWallContact>,
    ) {
        let s = self.spheres;
        let law = self.law;
        let dt = self.dt;
        let k = self.wall_law.coefficients(&law, dt);
        let w = &walls[kw];
        let n = w.face.normal();
        for (j, b) in bodies.iter().enumerate() {
            let sb = base + j;
            let i = self.cells.order[sb] as usize;
            let r = s.radius[i];
            let gap = w.face.gap(w.position, s.centre(i), r);
            if gap >= self.alert {
                continue;
            }
            let chi =
                self.wall_law.cohesive && gap <= law.cohesion_range && law.cohesion_force > 0.0;
            let shift = if chi { law.cohesion_force * dt } else { 0.0 };
            let mut c = SphereWallContact {
                sphere: sb as u32,
                wall: kw as u32,
                n_axis: w.face.sign(),
                r,
                rhs_n: gap.max(0.0) / dt,
                shift,
                wnn: b.inv_m + solver_walls[kw].inv_m,
                wtt: b.inv_m + r * r * b.inv_i,
                wrr: b.inv_i,
                ..Default::default()
            };
            if let Some(p) = self.lookup.wall(wall_key(kw, i)) {
                (c.pn, c.pt, c.mr, c.mtor) = warm_start(p, n, shift, &k, r);
            }
            out.push(c);
        }
    }
}

/// The walls as the solver sees them: velocity along the axis (a piston starts the step at the
/// velocity its load `σ A` gives it) and inverse mass. `areas` holds each piston's area.
pub(crate) fn solver_walls(
    walls: &[SphereWall],
    areas: &[f64],
    dt: f64,
    out: &mut Vec<SolverWall3>,
) {
    out.clear();
    for (k, w) in walls.iter().enumerate() {
        let (mut velocity, mut inv_m) = (w.velocity, 0.0);
        if let WallKind::Piston { mass, stress } = w.kind {
            velocity += dt * stress * areas[k] * w.face.sign() / mass;
            inv_m = 1.0 / mass;
        }
        out.push(SolverWall3 {
            velocity,
            inv_m,
            axis: w.face.axis(),
        });
    }
}

/// Apply the warm-start impulses to the bodies (the cohesive pull `−χ F_C Δt` included: the
/// true normal impulse is `P' − shift`), and a piston's share to its velocity.
pub(crate) fn warm(
    pairs: &[SpherePair],
    walls: &[SphereWallContact],
    bodies: &mut (impl BodyAccess + ?Sized),
    solver_walls: &mut [SolverWall3],
    k: &Coefficients,
) {
    for c in pairs {
        let j = axpy(c.pn - c.shift(k), c.n, c.pt);
        let nxpt = cross(c.n, c.pt);
        let m = axpy(c.mtor, c.n, c.mr);
        bodies
            .get_mut(c.a as usize)
            .apply([-j[0], -j[1], -j[2]], axpy(c.ra, nxpt, m).map(|v| -v));
        bodies
            .get_mut(c.b() as usize)
            .apply(j, axpy(-c.rb, nxpt, m));
    }
    for c in walls {
        let sw = &mut solver_walls[c.wall as usize];
        let n = c.normal(sw.axis);
        let pn = c.pn - c.shift;
        let j = axpy(pn, n, c.pt);
        let m = axpy(c.mtor, n, c.mr);
        bodies
            .get_mut(c.sphere as usize)
            .apply(j, axpy(-c.r, cross(n, c.pt), m));
        sw.velocity -= pn * c.n_axis * sw.inv_m;
    }
}
