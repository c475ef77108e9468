//! The local contact laws: one function per shape pair, each one exact local solve of one
//! contact with all others frozen (DEM.md section 3).

use std::sync::atomic::AtomicU64;
use std::sync::atomic::Ordering::Relaxed;

use serde::{Deserialize, Serialize};

/// Solver-side copy of one body's velocity and inverse inertia, packed in one cache line.
///
/// The velocities are atomics so that the parallel sweep's threads can share one array without
/// `unsafe`: at any moment each body is written by at most one thread (the phases of
/// `crate::team` hand out disjoint strips), so plain relaxed loads and stores are enough (on
/// x86-64 and AArch64 they compile to ordinary moves); the barriers between phases order them.
#[derive(Debug, Default)]
#[repr(C, align(64))]
pub(crate) struct SolverBody {
    vx: AtomicU64,
    vy: AtomicU64,
    w: AtomicU64,
    inv_m: AtomicU64,
    inv_i: AtomicU64,
}

impl SolverBody {
    pub fn new(vx: f64, vy: f64, w: f64, inv_m: f64, inv_i: f64) -> Self {
        let b = Self::default();
        b.set(vx, vy, w, inv_m, inv_i);
        b
    }

    /// Set every field (the parallel step fills its strips' bodies in place).
    #[inline(always)]
    pub fn set(&self, vx: f64, vy: f64, w: f64, inv_m: f64, inv_i: f64) {
        self.set_velocity(vx, vy, w);
        self.inv_m.store(inv_m.to_bits(), Relaxed);
        self.inv_i.store(inv_i.to_bits(), Relaxed);
    }

    /// `(vx, vy, ω)`.
    #[inline(always)]
    pub fn velocity(&self) -> (f64, f64, f64) {
        (
            f64::from_bits(self.vx.load(Relaxed)),
            f64::from_bits(self.vy.load(Relaxed)),
            f64::from_bits(self.w.load(Relaxed)),
        )
    }

    #[inline(always)]
    pub fn inv_m(&self) -> f64 {
        f64::from_bits(self.inv_m.load(Relaxed))
    }

    #[inline(always)]
    pub fn inv_i(&self) -> f64 {
        f64::from_bits(self.inv_i.load(Relaxed))
    }

    #[inline(always)]
    pub fn set_velocity(&self, vx: f64, vy: f64, w: f64) {
        self.vx.store(vx.to_bits(), Relaxed);
        self.vy.store(vy.to_bits(), Relaxed);
        self.w.store(w.to_bits(), Relaxed);
    }

    /// Add an impulse `(jx, jy)` and an angular impulse `a` (the body's inverse mass and
    /// inertia are applied here).
    #[inline(always)]
    pub fn apply(&self, jx: f64, jy: f64, a: f64) {
        let (vx, vy, w) = self.velocity();
        let (im, ii) = (self.inv_m(), self.inv_i());
        self.set_velocity(vx + jx * im, vy + jy * im, w + a * ii);
    }
}

impl Clone for SolverBody {
    fn clone(&self) -> Self {
        let (vx, vy, w) = self.velocity();
        Self::new(vx, vy, w, self.inv_m(), self.inv_i())
    }
}

/// A disc–disc candidate contact as the solver sees it (hot data, streamed in sweep order).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct PairContact {
    /// Solver indices of the two bodies (local to the strip for strip contacts).
    pub a: u32,
    pub b: u32,
    /// Unit normal from a to b.
    pub nx: f64,
    pub ny: f64,
    /// Radii of a and b.
    pub ra: f64,
    pub rb: f64,
    /// `max(g, 0) / Δt`.
    pub rhs_n: f64,
    /// `χ F_C Δt`: the shift between the true normal impulse and P'.
    pub shift: f64,
    pub inv_wnn: f64,
    pub inv_wtt: f64,
    pub inv_wrr: f64,
    pub wnn: f64,
    pub wtt: f64,
    pub wrr: f64,
    pub wtr: f64,
    /// Coulomb coefficient μ.
    pub mu: f64,
    /// μ_r × lever arm (length).
    pub roll: f64,
    /// Subtract the shift from the rolling load (the `NormalOnly` convention).
    pub roll_normal_only: bool,
    /// Shifted normal impulse P' ≥ 0, tangential impulse, rolling torque impulse.
    pub pn: f64,
    pub pt: f64,
    pub mr: f64,
    /// 1 / mean radius, to weigh the rolling impulse in the norms.
    pub inv_rm: f64,
    /// Persistent key (disc indices) and gap at the step start.
    pub key: u64,
    pub gap: f64,
}

/// Per-sweep convergence accumulators.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SweepNorms {
    pub sum_dp: f64,
    pub sum_p: f64,
    pub sum_overlap: f64,
    pub sum_du2: f64,
    pub sum_u2: f64,
    pub max_du2: f64,
    pub count: usize,
}

impl SweepNorms {
    pub fn merge(&mut self, o: &SweepNorms) {
        self.sum_dp += o.sum_dp;
        self.sum_p += o.sum_p;
        self.sum_overlap += o.sum_overlap;
        self.sum_du2 += o.sum_du2;
        self.sum_u2 += o.sum_u2;
        self.max_du2 = self.max_du2.max(o.max_du2);
        self.count += o.count;
    }
}

/// Exact solve of the 2×2 box-constrained tangential/rolling block.
///
/// Finds `x` in `[-bt, bt] × [-br, br]` with `u = q + W x` such that each component is either
/// interior with zero velocity, or at its upper bound with `u ≤ 0`, or at its lower bound with
/// `u ≥ 0` (W symmetric positive definite, so the solution is unique), by enumerating the nine
/// stick/slide cases.
pub(crate) fn solve_tangent_rolling_block(
    q: [f64; 2],
    wtt: f64,
    wtr: f64,
    wrr: f64,
    bt: f64,
    br: f64,
) -> [f64; 2] {
    const TOL: f64 = 1e-12;
    let det = wtt * wrr - wtr * wtr;
    let ok_free = |x: f64, b: f64| x.abs() <= b * (1.0 + TOL) + 1e-300;
    let ok_fixed = |u: f64, x: f64, b: f64| {
        if b == 0.0 {
            true
        } else if x > 0.0 {
            u <= TOL * u.abs().max(1e-300) + 1e-15
        } else {
            u >= -(TOL * u.abs().max(1e-300) + 1e-15)
        }
    };
    // Both free (stick, no rolling).
    if det > 0.0 {
        let xt = (-q[0] * wrr + q[1] * wtr) / det;
        let xr = (q[0] * wtr - q[1] * wtt) / det;
        if ok_free(xt, bt) && ok_free(xr, br) {
            return [xt, xr];
        }
    }
    for &sr in &[1.0, -1.0] {
        // Rolling at a bound, tangential free.
        let xr = sr * br;
        let xt = -(q[0] + wtr * xr) / wtt;
        let ur = q[1] + wtr * xt + wrr * xr;
        if ok_free(xt, bt) && ok_fixed(ur, xr, br) {
            return [xt, xr];
        }
    }
    for &st in &[1.0, -1.0] {
        // Sliding, rolling free.
        let xt = st * bt;
        let xr = -(q[1] + wtr * xt) / wrr;
        let ut = q[0] + wtt * xt + wtr * xr;
        if ok_free(xr, br) && ok_fixed(ut, xt, bt) {
            return [xt, xr];
        }
    }
    for &st in &[1.0, -1.0] {
        for &sr in &[1.0, -1.0] {
            let xt = st * bt;
            let xr = sr * br;
            let ut = q[0] + wtt * xt + wtr * xr;
            let ur = q[1] + wtr * xt + wrr * xr;
            if ok_fixed(ut, xt, bt) && ok_fixed(ur, xr, br) {
                return [xt, xr];
            }
        }
    }
    // Numerically degenerate: fall back to one projected Gauss–Seidel pass.
    let xt = (-(q[0]) / wtt).clamp(-bt, bt);
    let xr = (-(q[1] + wtr * xt) / wrr).clamp(-br, br);
    [xt, xr]
}

/// One local solve of a disc–disc contact: update its impulses and both bodies.
#[inline(always)]
pub(crate) fn contact_disc_disc<const VELOCITY_NORMS: bool>(
    c: &mut PairContact,
    bodies: &[SolverBody],
    dt: f64,
    norms: &mut SweepNorms,
) {
    let ba = &bodies[c.a as usize];
    let bb = &bodies[c.b as usize];
    let (avx, avy, aw) = ba.velocity();
    let (bvx, bvy, bw) = bb.velocity();
    let dvx = bvx - avx;
    let dvy = bvy - avy;
    let un = dvx * c.nx + dvy * c.ny;
    let ut = -dvx * c.ny + dvy * c.nx - (c.ra * aw + c.rb * bw);
    let wrel = bw - aw;

    let viol = un + c.rhs_n;
    norms.sum_overlap += (-viol).max(0.0) * dt;
    let pn_new = (c.pn - viol * c.inv_wnn).max(0.0);
    let dpn = pn_new - c.pn;

    let bt = c.mu * pn_new;
    let load = if c.roll_normal_only {
        (pn_new - c.shift).max(0.0)
    } else {
        pn_new
    };
    let br = c.roll * load;
    let (pt_new, mr_new) = if c.wtr == 0.0 {
        (
            (c.pt - ut * c.inv_wtt).clamp(-bt, bt),
            (c.mr - wrel * c.inv_wrr).clamp(-br, br),
        )
    } else {
        let q = [
            ut - c.wtt * c.pt - c.wtr * c.mr,
            wrel - c.wtr * c.pt - c.wrr * c.mr,
        ];
        let x = solve_tangent_rolling_block(q, c.wtt, c.wtr, c.wrr, bt, br);
        (x[0], x[1])
    };
    let dpt = pt_new - c.pt;
    let dmr = mr_new - c.mr;
    c.pn = pn_new;
    c.pt = pt_new;
    c.mr = mr_new;

    let jx = dpn * c.nx - dpt * c.ny;
    let jy = dpn * c.ny + dpt * c.nx;
    ba.set_velocity(
        avx - jx * ba.inv_m(),
        avy - jy * ba.inv_m(),
        aw + (-c.ra * dpt - dmr) * ba.inv_i(),
    );
    bb.set_velocity(
        bvx + jx * bb.inv_m(),
        bvy + jy * bb.inv_m(),
        bw + (-c.rb * dpt + dmr) * bb.inv_i(),
    );

    norms.sum_dp += dpn.abs() + dpt.abs() + dmr.abs() * c.inv_rm;
    norms.sum_p += pn_new + pt_new.abs() + mr_new.abs() * c.inv_rm;
    norms.count += 1;
    if VELOCITY_NORMS {
        let du2 = {
            let a = c.wnn * dpn;
            let b = c.wtt * dpt;
            let d = c.wrr * dmr / c.inv_rm;
            a * a + b * b + d * d
        };
        norms.sum_du2 += du2;
        norms.max_du2 = norms.max_du2.max(du2);
        let un_new = un + c.wnn * dpn;
        let ut_new = ut + c.wtt * dpt + c.wtr * dmr;
        norms.sum_u2 += un_new * un_new + ut_new * ut_new;
    }
}

/// One Gauss–Seidel pass over `cs` (the C2 norms only when asked for).
pub(crate) fn sweep_pairs(
    cs: &mut [PairContact],
    bodies: &[SolverBody],
    dt: f64,
    velocity_norms: bool,
    norms: &mut SweepNorms,
) {
    if velocity_norms {
        for c in cs.iter_mut() {
            contact_disc_disc::<true>(c, bodies, dt, norms);
        }
    } else {
        for c in cs.iter_mut() {
            contact_disc_disc::<false>(c, bodies, dt, norms);
        }
    }
}

/// A disc–wall candidate contact. The wall is body "i" (no rotation), the disc body "j".
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct WallContact {
    pub disc: u32,
    pub wall: u32,
    pub nx: f64,
    pub ny: f64,
    /// Component of the inward normal along the wall's coordinate axis (±1).
    pub n_axis: f64,
    pub r: f64,
    pub rhs_n: f64,
    pub shift: f64,
    pub wnn: f64,
    pub wtt: f64,
    pub wrr: f64,
    pub wtr: f64,
    pub mu: f64,
    pub roll: f64,
    pub roll_normal_only: bool,
    pub pn: f64,
    pub pt: f64,
    pub mr: f64,
    pub key: u64,
    /// Contact point on the wall plane.
    pub point: [f64; 2],
}

/// Solver-side state of a wall: its velocity along its axis and inverse mass along it.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SolverWall {
    pub velocity: f64,
    pub inv_m: f64,
    pub vertical: bool,
}

/// One local solve of a disc–wall contact.
#[inline]
pub(crate) fn contact_disc_wall(
    c: &mut WallContact,
    bodies: &[SolverBody],
    walls: &mut [SolverWall],
    dt: f64,
    norms: &mut SweepNorms,
) {
    let d = &bodies[c.disc as usize];
    let (dvx0, dvy0, dw0) = d.velocity();
    let w = walls[c.wall as usize];
    let (wvx, wvy) = if w.vertical {
        (w.velocity, 0.0)
    } else {
        (0.0, w.velocity)
    };
    let dvx = dvx0 - wvx;
    let dvy = dvy0 - wvy;
    let un = dvx * c.nx + dvy * c.ny;
    let ut = -dvx * c.ny + dvy * c.nx - c.r * dw0;
    let wrel = dw0;

    let viol = un + c.rhs_n;
    norms.sum_overlap += (-viol).max(0.0) * dt;
    let pn_new = (c.pn - viol / c.wnn).max(0.0);
    let dpn = pn_new - c.pn;
    let bt = c.mu * pn_new;
    let load = if c.roll_normal_only {
        (pn_new - c.shift).max(0.0)
    } else {
        pn_new
    };
    let br = c.roll * load;
    let (pt_new, mr_new) = if bt == 0.0 && br == 0.0 {
        (0.0, 0.0)
    } else {
        let q = [
            ut - c.wtt * c.pt - c.wtr * c.mr,
            wrel - c.wtr * c.pt - c.wrr * c.mr,
        ];
        let x = solve_tangent_rolling_block(q, c.wtt, c.wtr, c.wrr, bt, br);
        (x[0], x[1])
    };
    let dpt = pt_new - c.pt;
    let dmr = mr_new - c.mr;
    c.pn = pn_new;
    c.pt = pt_new;
    c.mr = mr_new;

    let jx = dpn * c.nx - dpt * c.ny;
    let jy = dpn * c.ny + dpt * c.nx;
    d.set_velocity(
        dvx0 + jx * d.inv_m(),
        dvy0 + jy * d.inv_m(),
        dw0 + (-c.r * dpt + dmr) * d.inv_i(),
    );
    walls[c.wall as usize].velocity -= dpn * c.n_axis * w.inv_m;

    norms.sum_dp += dpn.abs() + dpt.abs() + dmr.abs() / c.r;
    norms.sum_p += pn_new + pt_new.abs() + mr_new.abs() / c.r;
    let du2 = {
        let a = c.wnn * dpn;
        let b = c.wtt * dpt;
        let e = c.wrr * dmr * c.r;
        a * a + b * b + e * e
    };
    norms.sum_du2 += du2;
    norms.max_du2 = norms.max_du2.max(du2);
    let un_new = un + c.wnn * dpn;
    let ut_new = ut + c.wtt * dpt + c.wtr * dmr;
    norms.sum_u2 += un_new * un_new + ut_new * ut_new;
    norms.count += 1;
}

/// Impulses of one contact kept from one step to the next (warm start), keyed by disc indices.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StoredImpulse {
    /// `(i << 32) | j` with `i < j` for disc pairs; `(WALL_TAG - wall) << 32 | disc` for walls.
    pub key: u64,
    /// True normal impulse `P_n` (impulse; negative = cohesive pull).
    pub normal: f64,
    /// Tangential impulse `P_t` (impulse).
    pub tangential: f64,
    /// Rolling torque impulse `M_r` (impulse × length).
    pub rolling: f64,
}

/// The high half of a wall contact's key starts here (counting down per wall).
pub(crate) const WALL_TAG: u64 = 0xFFFF_FFFF;

/// Key of a disc pair (order-independent).
pub(crate) fn pair_key(i: usize, j: usize) -> u64 {
    let (lo, hi) = if i < j { (i, j) } else { (j, i) };
    ((lo as u64) << 32) | hi as u64
}

/// Key of a disc–wall contact.
pub(crate) fn wall_key(wall: usize, disc: usize) -> u64 {
    ((WALL_TAG - wall as u64) << 32) | disc as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn residual_ok(q: [f64; 2], w: [f64; 3], b: [f64; 2], x: [f64; 2]) -> bool {
        let u = [
            q[0] + w[0] * x[0] + w[1] * x[1],
            q[1] + w[1] * x[0] + w[2] * x[1],
        ];
        (0..2).all(|k| {
            let interior = x[k].abs() < b[k] * (1.0 - 1e-9);
            if interior {
                u[k].abs() < 1e-9
            } else if x[k] > 0.0 {
                u[k] <= 1e-9
            } else {
                u[k] >= -1e-9
            }
        })
    }

    proptest::proptest! {
        /// The exact 2×2 solve satisfies the stick/slide complementarity for any SPD block.
        #[test]
        fn block_solve_satisfies_complementarity(
            q0 in -10.0f64..10.0, q1 in -10.0f64..10.0,
            a in 0.1f64..5.0, c in 0.1f64..5.0, rho in -0.95f64..0.95,
            bt in 0.0f64..3.0, br in 0.0f64..3.0,
        ) {
            let w = [a, rho * (a * c).sqrt(), c];
            let x = solve_tangent_rolling_block([q0, q1], w[0], w[1], w[2], bt, br);
            proptest::prop_assert!(x[0].abs() <= bt + 1e-12 && x[1].abs() <= br + 1e-12);
            proptest::prop_assert!(residual_ok([q0, q1], w, [bt, br], x), "x = {:?}", x);
        }
    }
}
