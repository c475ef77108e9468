//! The local solves of the 3D core: one function per shape pair (`contact_sphere_sphere`,
//! `contact_sphere_wall`), each a solve of one contact's six unknowns with every other contact
//! frozen (DEM.md sections 3 and 9), and the projections they use.
//!
//! **What is exact.** With `W_tr = ri/Ii − rj/Ij` the only coupling between the blocks (the
//! normal, tangential, rolling and torsion blocks are otherwise decoupled: `n × n = 0`, and a
//! tangential impulse has no torque about `n`), the solve goes normal → tangential → rolling →
//! torsion, each block projected exactly onto its disc or interval with the blocks before it
//! already updated. For identical spheres `W_tr = 0` and this *is* the exact local solve of the
//! contact. For sphere–wall contacts and polydisperse pairs (`W_tr ≠ 0`) it is one block
//! Gauss–Seidel pass inside the contact (the rolling block sees the tangential update through
//! `W_tr`); its fixed point, reached over the sweeps, is the exact solution. Walls are
//! frictionless by default, so their tangential and rolling blocks are then zero anyway.

use crate::contact::SweepNorms;

/// A 3-vector (x, y, z).
pub(crate) type V3 = [f64; 3];

#[inline(always)]
pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline(always)]
pub(crate) fn axpy(a: f64, x: V3, y: V3) -> V3 {
    [a * x[0] + y[0], a * x[1] + y[1], a * x[2] + y[2]]
}

#[inline(always)]
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline(always)]
fn l1(a: V3) -> f64 {
    a[0].abs() + a[1].abs() + a[2].abs()
}

/// The part of `x` perpendicular to the unit vector `n`.
#[inline(always)]
pub(crate) fn tangential_part(x: V3, n: V3) -> V3 {
    axpy(-dot(x, n), n, x)
}

/// Euclidean projection of `x` onto the ball `|x| ≤ radius` (`radius ≥ 0`): the disc of a
/// tangential or rolling 2-vector (a 3-vector in the tangent plane stays in it).
#[inline(always)]
pub(crate) fn project_disc<const N: usize>(x: [f64; N], radius: f64) -> [f64; N] {
    let n2: f64 = x.iter().map(|v| v * v).sum();
    if n2 <= radius * radius {
        x
    } else if radius > 0.0 {
        let s = radius / n2.sqrt();
        x.map(|v| v * s)
    } else {
        [0.0; N]
    }
}

/// Projection of `x` onto the interval `[−bound, bound]` (`bound ≥ 0`): the torsion block.
#[inline(always)]
pub(crate) fn project_interval(x: f64, bound: f64) -> f64 {
    x.clamp(-bound, bound)
}

/// Solver-side copy of one sphere: velocity, angular velocity, inverse mass and inverse moment
/// of inertia, in one cache line (the sweeps touch two of these per contact).
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(64))]
pub(crate) struct Body3 {
    pub v: V3,
    pub w: V3,
    pub inv_m: f64,
    pub inv_i: f64,
}

impl Body3 {
    /// Add an impulse `j` at the centre and an angular impulse `a`.
    #[inline(always)]
    pub fn apply(&mut self, j: V3, a: V3) {
        self.v = axpy(self.inv_m, j, self.v);
        self.w = axpy(self.inv_i, a, self.w);
    }
}

/// Where a local solve finds its bodies by solver index: the whole array (the serial step), one
/// strip's block or two strips' blocks (a split step, whose threads each hold the blocks of
/// the phase's jobs). Generic, so each kind of access compiles to its own loop (the serial one
/// is a plain slice index, as before the split existed).
pub(crate) trait BodyAccess {
    fn get(&self, i: usize) -> Body3;
    fn get_mut(&mut self, i: usize) -> &mut Body3;
}

impl BodyAccess for [Body3] {
    #[inline(always)]
    fn get(&self, i: usize) -> Body3 {
        self[i]
    }

    #[inline(always)]
    fn get_mut(&mut self, i: usize) -> &mut Body3 {
        &mut self[i]
    }
}

/// A block of bodies that starts at solver index `base`.
#[derive(Debug)]
pub(crate) struct Block<'a> {
    pub base: usize,
    pub bodies: &'a mut [Body3],
}

impl BodyAccess for Block<'_> {
    #[inline(always)]
    fn get(&self, i: usize) -> Body3 {
        self.bodies[i - self.base]
    }

    #[inline(always)]
    fn get_mut(&mut self, i: usize) -> &mut Body3 {
        &mut self.bodies[i - self.base]
    }
}

/// Two blocks (the strips on either side of a boundary), in any order.
#[derive(Debug)]
pub(crate) struct TwoBlocks<'a, 'b>(pub &'a mut Block<'b>, pub &'a mut Block<'b>);

impl BodyAccess for TwoBlocks<'_, '_> {
    #[inline(always)]
    fn get(&self, i: usize) -> Body3 {
        let j = i.wrapping_sub(self.0.base);
        if j < self.0.bodies.len() {
            self.0.bodies[j]
        } else {
            self.1.get(i)
        }
    }

    #[inline(always)]
    fn get_mut(&mut self, i: usize) -> &mut Body3 {
        let j = i.wrapping_sub(self.0.base);
        if j < self.0.bodies.len() {
            &mut self.0.bodies[j]
        } else {
            self.1.get_mut(i)
        }
    }
}

/// The coefficients of one law, shared by all its contacts (kept out of the contact so the
/// hot list stays small).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Coefficients {
    /// Coulomb μ.
    pub mu: f64,
    /// Rolling μ_r (multiplies the contact's lever).
    pub roll: f64,
    /// Torsion μ_t (multiplies the contact's lever).
    pub twist: f64,
    /// Bound rolling and torsion by `N` alone instead of `P'`.
    pub normal_only: bool,
    /// The lever arm of a pair is its reduced radius `ra rb / (ra + rb)`, not its mean radius.
    pub reduced_lever: bool,
    /// `F_C Δt` (impulse): the shift of a cohesive contact this step, computed once per step.
    pub cohesion_impulse: f64,
}

impl Coefficients {
    /// The rolling/torsion load from the shifted normal impulse.
    #[inline(always)]
    fn load(&self, pn: f64, shift: f64) -> f64 {
        if self.normal_only {
            (pn - shift).max(0.0)
        } else {
            pn
        }
    }

    /// Lever arm of the rolling and torsion bounds of radii `ra`, `rb` (the same arithmetic
    /// as [`crate::sphere::SphereLaw::lever`]).
    #[inline(always)]
    pub fn lever(&self, ra: f64, rb: f64) -> f64 {
        if self.reduced_lever {
            ra * rb / (ra + rb)
        } else {
            0.5 * (ra + rb)
        }
    }
}

/// The top bit of [`SpherePair`]'s second index: cohesion acts on the pair this step.
const COHESIVE: u32 = 1 << 31;

/// Most spheres a world may hold: the pair keeps a flag in its index's top bit.
pub(crate) const MAX_SPHERES: usize = COHESIVE as usize;

/// A sphere–sphere candidate contact as the solver sees it (hot data, streamed in sweep order):
/// 152 bytes. It holds the frame, the gap, the radii, the three inverse Delassus terms and the
/// impulses; the tangential–rolling coupling, the lever, the norm weight and the cohesive shift
/// are recomputed in every local solve (a few products, and a division off the impulses' path
/// for the norm weight) with the arithmetic the contact update used when it stored them, so the
/// results are the bits of the 192-byte layout before it. Measured on the 3D benchmark's
/// states: 2–8 % more updates per second than 192 bytes; 128 bytes (the Delassus terms
/// recomputed too: three more divisions per solve) was 5 % slower than 192.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C)]
pub(crate) struct SpherePair {
    /// Solver index of body a (the lower sphere index).
    pub a: u32,
    /// Solver index of body b, with [`COHESIVE`] set while cohesion acts (see [`Self::b`]).
    b_tagged: u32,
    /// Unit normal from a to b.
    pub n: V3,
    pub ra: f64,
    pub rb: f64,
    /// `max(g, 0) / Δt`.
    pub rhs_n: f64,
    /// Gap at the step start (length).
    pub gap: f64,
    /// Inverse Delassus terms: normal `1/W_nn`, tangential `1/W_tt` and rolling (= torsion)
    /// `1/W_rr`.
    pub inv_w: [f64; 3],
    /// Shifted normal impulse P' ≥ 0, tangential impulse (in the tangent plane), rolling
    /// torque impulse (in the tangent plane) and torsion impulse (about n), all on b.
    pub pn: f64,
    pub pt: V3,
    pub mr: V3,
    pub mtor: f64,
}

const _: () = assert!(std::mem::size_of::<SpherePair>() == 152);

impl SpherePair {
    /// A contact between solver bodies `a` and `b` (`b < 2³¹`), cohesive or not, with zero
    /// impulses; `inv_w` = `[1/W_nn, 1/W_tt, 1/W_rr]`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        a: u32,
        b: u32,
        cohesive: bool,
        n: V3,
        ra: f64,
        rb: f64,
        rhs_n: f64,
        gap: f64,
        inv_w: [f64; 3],
    ) -> Self {
        debug_assert!(b < COHESIVE);
        Self {
            a,
            b_tagged: b | if cohesive { COHESIVE } else { 0 },
            n,
            ra,
            rb,
            rhs_n,
            gap,
            inv_w,
            ..Default::default()
        }
    }

    /// Solver index of body b.
    #[inline(always)]
    pub fn b(&self) -> u32 {
        self.b_tagged & !COHESIVE
    }

    /// Whether cohesion acts (the gap at the step start within d_c, F_C > 0).
    #[inline(always)]
    pub fn cohesive(&self) -> bool {
        self.b_tagged & COHESIVE != 0
    }

    /// `χ F_C Δt`: the shift between the true normal impulse and P'.
    #[inline(always)]
    pub fn shift(&self, k: &Coefficients) -> f64 {
        if self.cohesive() {
            k.cohesion_impulse
        } else {
            0.0
        }
    }
}

/// One local solve of a sphere–sphere contact: update its impulses and both bodies.
#[inline(always)]
pub(crate) fn contact_sphere_sphere<const VELOCITY_NORMS: bool>(
    c: &mut SpherePair,
    bodies: &mut (impl BodyAccess + ?Sized),
    k: &Coefficients,
    dt: f64,
    norms: &mut SweepNorms,
) {
    let (ia, ib) = (c.a as usize, c.b() as usize);
    let (ba, bb) = (bodies.get(ia), bodies.get(ib));
    let n = c.n;
    let (ra, rb) = (c.ra, c.rb);
    let [inv_wnn, inv_wtt, inv_wrr] = c.inv_w;
    // `ra/Ia − rb/Ib`: the tangential–rolling coupling (0 for identical spheres).
    let wtr = ra * ba.inv_i - rb * bb.inv_i;
    let shift = c.shift(k);
    // Relative velocity of b's contact point with respect to a's.
    let s = axpy(ra, ba.w, [rb * bb.w[0], rb * bb.w[1], rb * bb.w[2]]);
    let u = sub(sub(bb.v, ba.v), cross(s, n));
    let un = dot(u, n);
    let ut = axpy(-un, n, u);
    let wrel = sub(bb.w, ba.w);
    let wn = dot(wrel, n);
    let wr = axpy(-wn, n, wrel);

    let viol = un + c.rhs_n;
    norms.sum_overlap += (-viol).max(0.0) * dt;
    let pn = (c.pn - viol * inv_wnn).max(0.0);
    let dpn = pn - c.pn;
    let load = k.load(pn, shift);
    let lever = k.lever(ra, rb);

    let pt = project_disc(axpy(-inv_wtt, ut, c.pt), k.mu * pn);
    let dpt = sub(pt, c.pt);
    let nxdpt = cross(n, dpt);
    // The rolling block sees the tangential update through W_tr (block Gauss–Seidel). Skipped
    // when W_tr = 0 (identical spheres): then the rolling projection need not wait for the
    // tangential one's square root and division.
    let wr = if wtr != 0.0 { axpy(wtr, nxdpt, wr) } else { wr };
    let mr = project_disc(axpy(-inv_wrr, wr, c.mr), k.roll * lever * load);
    let dmr = sub(mr, c.mr);
    // Torsion: W = 1/Ia + 1/Ib = W_rr.
    let mtor = project_interval(c.mtor - wn * inv_wrr, k.twist * lever * load);
    let dmtor = mtor - c.mtor;
    c.pn = pn;
    c.pt = pt;
    c.mr = mr;
    c.mtor = mtor;

    let j = axpy(dpn, n, dpt);
    let m = axpy(dmtor, n, dmr);
    let ba = bodies.get_mut(ia);
    ba.v = axpy(-ba.inv_m, j, ba.v);
    ba.w = axpy(-ba.inv_i, axpy(ra, nxdpt, m), ba.w);
    let bb = bodies.get_mut(ib);
    bb.v = axpy(bb.inv_m, j, bb.v);
    bb.w = axpy(bb.inv_i, axpy(-rb, nxdpt, m), bb.w);

    // `2 / (ra + rb)` weighs the moments in the convergence norms.
    let inv_rm = 2.0 / (ra + rb);
    // L1 norms of the vector parts: cheaper than Euclidean, and within √3 of them.
    norms.sum_dp += dpn.abs() + l1(dpt) + (l1(dmr) + dmtor.abs()) * inv_rm;
    norms.sum_p += pn + l1(pt) + (l1(mr) + mtor.abs()) * inv_rm;
    norms.count += 1;
    if VELOCITY_NORMS {
        let wnn = 1.0 / inv_wnn;
        let wtt = 1.0 / inv_wtt;
        let wrr_r = 1.0 / (inv_wrr * inv_rm);
        let du2 = (wnn * dpn).powi(2)
            + wtt * wtt * dot(dpt, dpt)
            + wrr_r * wrr_r * (dot(dmr, dmr) + dmtor * dmtor);
        norms.sum_du2 += du2;
        norms.max_du2 = norms.max_du2.max(du2);
        let ut_new = axpy(wtt, dpt, ut);
        norms.sum_u2 += (un + wnn * dpn).powi(2) + dot(ut_new, ut_new);
    }
}

/// One Gauss–Seidel pass over the sphere pairs (the C2 norms only when asked for).
pub(crate) fn sweep_pairs(
    cs: &mut [SpherePair],
    bodies: &mut (impl BodyAccess + ?Sized),
    k: &Coefficients,
    dt: f64,
    velocity_norms: bool,
    norms: &mut SweepNorms,
) {
    if velocity_norms {
        for c in cs.iter_mut() {
            contact_sphere_sphere::<true>(c, bodies, k, dt, norms);
        }
    } else {
        for c in cs.iter_mut() {
            contact_sphere_sphere::<false>(c, bodies, k, dt, norms);
        }
    }
}

/// Solver-side state of a wall: its velocity along its axis, inverse mass along it (0 unless a
/// piston) and which axis (0 = x, 1 = y, 2 = z).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SolverWall3 {
    pub velocity: f64,
    pub inv_m: f64,
    pub axis: usize,
}

/// A sphere–wall candidate contact. The wall is body "a" (no rotation), the sphere body "b".
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SphereWallContact {
    pub sphere: u32,
    pub wall: u32,
    /// Inward unit normal of the wall (±1 along its axis).
    pub n_axis: f64,
    pub r: f64,
    pub rhs_n: f64,
    pub shift: f64,
    /// `1/m + 1/M` (M the piston mass, infinite for other walls).
    pub wnn: f64,
    pub wtt: f64,
    pub wrr: f64,
    pub pn: f64,
    pub pt: V3,
    pub mr: V3,
    pub mtor: f64,
}

impl SphereWallContact {
    /// The inward normal as a vector.
    #[inline(always)]
    pub fn normal(&self, axis: usize) -> V3 {
        let mut n = [0.0; 3];
        n[axis] = self.n_axis;
        n
    }
}

/// One local solve of a sphere–wall contact (the wall's law in `k`, lever = the radius).
#[inline]
pub(crate) fn contact_sphere_wall(
    c: &mut SphereWallContact,
    bodies: &mut (impl BodyAccess + ?Sized),
    walls: &mut [SolverWall3],
    k: &Coefficients,
    dt: f64,
    norms: &mut SweepNorms,
) {
    let sw = walls[c.wall as usize];
    let n = c.normal(sw.axis);
    let b = bodies.get(c.sphere as usize);
    let mut v = b.v;
    v[sw.axis] -= sw.velocity;
    let u = sub(v, cross([c.r * b.w[0], c.r * b.w[1], c.r * b.w[2]], n));
    let un = dot(u, n);
    let ut = axpy(-un, n, u);
    let wn = dot(b.w, n);
    let wr = axpy(-wn, n, b.w);

    let viol = un + c.rhs_n;
    norms.sum_overlap += (-viol).max(0.0) * dt;
    let pn = (c.pn - viol / c.wnn).max(0.0);
    let dpn = pn - c.pn;
    let load = k.load(pn, c.shift);
    let (pt, mr, mtor) = if k.mu == 0.0 && (k.roll == 0.0 && k.twist == 0.0) {
        ([0.0; 3], [0.0; 3], 0.0)
    } else {
        let pt = project_disc(axpy(-1.0 / c.wtt, ut, c.pt), k.mu * pn);
        // W_tr = −r / I: the sphere's spin from the tangential update.
        let wr = axpy(-c.r * c.wrr, cross(n, sub(pt, c.pt)), wr);
        let mr = project_disc(axpy(-1.0 / c.wrr, wr, c.mr), k.roll * c.r * load);
        let mtor = project_interval(c.mtor - wn / c.wrr, k.twist * c.r * load);
        (pt, mr, mtor)
    };
    let dpt = sub(pt, c.pt);
    let dmr = sub(mr, c.mr);
    let dmtor = mtor - c.mtor;
    c.pn = pn;
    c.pt = pt;
    c.mr = mr;
    c.mtor = mtor;

    let body = bodies.get_mut(c.sphere as usize);
    body.v = axpy(body.inv_m, axpy(dpn, n, dpt), body.v);
    let m = axpy(dmtor, n, dmr);
    body.w = axpy(body.inv_i, axpy(-c.r, cross(n, dpt), m), body.w);
    walls[c.wall as usize].velocity -= dpn * c.n_axis * sw.inv_m;

    let inv_r = 1.0 / c.r;
    norms.sum_dp += dpn.abs() + l1(dpt) + (l1(dmr) + dmtor.abs()) * inv_r;
    norms.sum_p += pn + l1(pt) + (l1(mr) + mtor.abs()) * inv_r;
    let du2 = (c.wnn * dpn).powi(2)
        + c.wtt * c.wtt * dot(dpt, dpt)
        + (c.wrr * c.r).powi(2) * (dot(dmr, dmr) + dmtor * dmtor);
    norms.sum_du2 += du2;
    norms.max_du2 = norms.max_du2.max(du2);
    let ut_new = axpy(c.wtt, dpt, ut);
    norms.sum_u2 += (un + c.wnn * dpn).powi(2) + dot(ut_new, ut_new);
    norms.count += 1;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disc_projection_of_a_2_vector() {
        // Inside: unchanged (bit for bit).
        assert_eq!(project_disc([0.3, -0.4], 1.0), [0.3, -0.4]);
        // On the boundary: unchanged.
        assert_eq!(project_disc([0.6, 0.8], 1.0), [0.6, 0.8]);
        // Outside: radial projection onto the circle, direction kept.
        let p = project_disc([3.0, 4.0], 2.0);
        assert!(
            (p[0] - 1.2).abs() < 1e-15 && (p[1] - 1.6).abs() < 1e-15,
            "{p:?}"
        );
        // A zero radius gives zero (no NaN from 0/0).
        assert_eq!(project_disc([3.0, 4.0], 0.0), [0.0, 0.0]);
        assert_eq!(project_disc([0.0, 0.0], 0.0), [0.0, 0.0]);
    }

    #[test]
    fn disc_projection_keeps_a_tangent_vector_in_its_plane() {
        let n = [0.0, 0.6, 0.8];
        let x = tangential_part([1.0, 2.0, -3.0], n);
        assert!(dot(x, n).abs() < 1e-14);
        let p = project_disc(x, 0.5);
        assert!(dot(p, n).abs() < 1e-14);
        assert!((dot(p, p).sqrt() - 0.5).abs() < 1e-14);
    }

    #[test]
    fn interval_projection() {
        assert_eq!(project_interval(0.2, 0.5), 0.2);
        assert_eq!(project_interval(0.7, 0.5), 0.5);
        assert_eq!(project_interval(-0.7, 0.5), -0.5);
        assert_eq!(project_interval(-0.7, 0.0), 0.0);
    }

    proptest::proptest! {
        /// The projection is the nearest point of the disc: inside it, and no point of the disc
        /// sampled on its boundary is nearer.
        #[test]
        fn disc_projection_is_the_nearest_point(
            x0 in -5.0f64..5.0, x1 in -5.0f64..5.0, r in 0.0f64..3.0, th in 0.0f64..6.3,
        ) {
            let p = project_disc([x0, x1], r);
            proptest::prop_assert!((p[0] * p[0] + p[1] * p[1]).sqrt() <= r * (1.0 + 1e-12));
            let d = (p[0] - x0).hypot(p[1] - x1);
            let q = [r * th.cos(), r * th.sin()];
            proptest::prop_assert!(d <= (q[0] - x0).hypot(q[1] - x1) + 1e-12);
        }
    }

    const X: V3 = [1.0, 0.0, 0.0];
    /// `[1/W_nn, 1/W_tt, 1/W_rr]` of two spheres of inverse mass 1 and inverse inertia 2.5.
    const IDENTICAL: [f64; 3] = [0.5, 1.0 / 7.0, 0.2];

    fn pair() -> (SpherePair, Vec<Body3>) {
        let body = Body3 {
            v: [0.0; 3],
            w: [0.0; 3],
            inv_m: 1.0,
            inv_i: 2.5,
        };
        // W_nn = 2, W_tt = 2 + 2 · 2.5, W_rr = 5; lever 1 (the mean radius).
        let c = SpherePair::new(0, 1, false, X, 1.0, 1.0, 0.0, 0.0, IDENTICAL);
        (c, vec![body, body])
    }

    /// A sticking contact stops the relative sliding, rolling and twisting in one local solve
    /// (identical spheres: the local solve is exact).
    #[test]
    fn one_solve_sticks_an_identical_pair() {
        let (mut c, mut bodies) = pair();
        bodies[1].v = [-0.1, 0.05, -0.02];
        bodies[1].w = [0.03, 0.01, -0.04];
        let k = Coefficients {
            mu: 10.0,
            roll: 10.0,
            twist: 10.0,
            ..Default::default()
        };
        let mut norms = SweepNorms::default();
        contact_sphere_sphere::<true>(&mut c, &mut bodies[..], &k, 1e-2, &mut norms);
        let (a, b) = (bodies[0], bodies[1]);
        let s = axpy(1.0, a.w, b.w);
        let u = sub(sub(b.v, a.v), cross(s, c.n));
        assert!(dot(u, u).sqrt() < 1e-15, "u = {u:?}");
        let wrel = sub(b.w, a.w);
        assert!(dot(wrel, wrel).sqrt() < 1e-15, "ω_rel = {wrel:?}");
        assert!(c.pn > 0.0 && dot(c.pt, c.n).abs() < 1e-18 && dot(c.mr, c.n).abs() < 1e-18);
    }

    /// The cohesive shift is part of the load: with P' = N + F_C Δt the torsion and rolling
    /// bounds are μ_t r P' and μ_r r P' (not μ r N), and `NormalOnly` drops the shift.
    #[test]
    fn cohesion_shift_enters_the_rolling_and_torsion_bounds() {
        for normal_only in [false, true] {
            let (_, mut bodies) = pair();
            let mut c = SpherePair::new(0, 1, true, X, 1.0, 1.0, 0.0, 0.0, IDENTICAL);
            let k = Coefficients {
                mu: 0.5,
                roll: 0.1,
                twist: 0.2,
                normal_only,
                cohesion_impulse: 0.01,
                ..Default::default()
            };
            let shift = c.shift(&k);
            assert_eq!(shift, 0.01);
            c.pn = shift; // resting contact: P' = F_C Δt, N = 0
            bodies[1].w = [3.0, 3.0, 0.0]; // twisting about x = n, rolling about y
            let mut norms = SweepNorms::default();
            contact_sphere_sphere::<false>(&mut c, &mut bodies[..], &k, 1e-2, &mut norms);
            let load = if normal_only { c.pn - shift } else { c.pn };
            assert!(c.pn >= shift, "P' = {}", c.pn);
            assert!(
                (c.mtor.abs() - 0.2 * load).abs() < 1e-15,
                "{} vs {}",
                c.mtor,
                0.2 * load
            );
            assert!((dot(c.mr, c.mr).sqrt() - 0.1 * load).abs() < 1e-15);
            if normal_only {
                // N = 0: no rolling or torsion resistance at all.
                assert!(c.mtor == 0.0 && c.mr == [0.0; 3], "{c:?}");
            } else {
                assert!(c.mtor < 0.0 && c.mr[1] < 0.0, "opposes the spin: {c:?}");
            }
        }
    }

    /// A polydisperse pair (W_tr ≠ 0): the block Gauss–Seidel pass inside the contact is not
    /// exact in one solve, but repeated solves (the sweeps) reach the sticking solution.
    #[test]
    fn polydisperse_pair_converges_to_stick_over_repeated_solves() {
        let (ra, rb, ma, mb) = (1.0, 0.5, 1.0, 0.125);
        let (ia, ib) = (0.4 * ma * ra * ra, 0.4 * mb * rb * rb);
        let mut bodies = vec![
            Body3 {
                inv_m: 1.0 / ma,
                inv_i: 1.0 / ia,
                ..Default::default()
            },
            Body3 {
                v: [-0.1, 0.05, -0.02],
                w: [0.03, 0.2, -0.04],
                inv_m: 1.0 / mb,
                inv_i: 1.0 / ib,
            },
        ];
        // W_tr = ra/Ia − rb/Ib ≠ 0; lever (ra + rb)/2 = 0.75.
        let wnn = 1.0 / ma + 1.0 / mb;
        let inv_w = [
            1.0 / wnn,
            1.0 / (wnn + ra * ra / ia + rb * rb / ib),
            1.0 / (1.0 / ia + 1.0 / ib),
        ];
        let mut c = SpherePair::new(0, 1, false, X, ra, rb, 0.0, 0.0, inv_w);
        let k = Coefficients {
            mu: 10.0,
            roll: 10.0,
            twist: 10.0,
            ..Default::default()
        };
        let slip = |bodies: &[Body3], c: &SpherePair| {
            let (a, b) = (bodies[0], bodies[1]);
            let s = axpy(c.ra, a.w, b.w.map(|v| v * c.rb));
            let u = sub(sub(b.v, a.v), cross(s, c.n));
            let wrel = sub(b.w, a.w);
            (dot(u, u).sqrt(), dot(wrel, wrel).sqrt())
        };
        let mut norms = SweepNorms::default();
        contact_sphere_sphere::<false>(&mut c, &mut bodies[..], &k, 1e-2, &mut norms);
        let (u1, w1) = slip(&bodies, &c);
        assert!(u1 + w1 > 1e-6, "one pass is not exact here: u {u1}, ω {w1}");
        for _ in 0..200 {
            contact_sphere_sphere::<false>(&mut c, &mut bodies[..], &k, 1e-2, &mut norms);
        }
        let (u, w) = slip(&bodies, &c);
        assert!(u < 1e-12 && w < 1e-12, "u {u}, ω_rel {w}");
    }

    /// A sliding contact sits on its Coulomb circle, opposite the slip.
    #[test]
    fn sliding_impulse_is_on_the_coulomb_circle() {
        let (mut c, mut bodies) = pair();
        bodies[1].v = [-0.1, 3.0, 4.0];
        let k = Coefficients {
            mu: 0.3,
            ..Default::default()
        };
        let mut norms = SweepNorms::default();
        contact_sphere_sphere::<false>(&mut c, &mut bodies[..], &k, 1e-2, &mut norms);
        let bound = 0.3 * c.pn;
        assert!((dot(c.pt, c.pt).sqrt() - bound).abs() < 1e-14);
        // Opposite the slip direction (0, 3, 4)/5.
        assert!((c.pt[1] / bound + 0.6).abs() < 1e-12 && (c.pt[2] / bound + 0.8).abs() < 1e-12);
    }
}
