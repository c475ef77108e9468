//! Stage 2 of a step for one strip: the candidate contacts found from the strip's cell columns,
//! with their local frames, Delassus terms and warm-start impulses. Strips are independent, so
//! they are built in parallel; each writes only its own [`StripContacts`].

use crate::broadphase::{CellList, Period};
use crate::contact::{
    PairContact, SolverBody, SolverWall, StoredImpulse, WallContact, pair_key, wall_key,
};
use crate::discs::Discs;
use crate::params::{ContactLaw, RollingLever, RollingLoad, WallLaw};
use crate::wall::Wall;

/// The contacts of one strip, as the contact update leaves them.
#[derive(Debug, Default, Clone)]
pub(crate) struct StripContacts {
    /// Disc–disc contacts with both discs in the strip.
    pub interior: Vec<PairContact>,
    /// Disc–disc contacts with the next strip (`k+1`, or strip 0 across the periodic wrap).
    pub boundary: Vec<PairContact>,
    /// Contacts of the strip's discs with walls that have no mass (fixed, kinematic). With a
    /// single strip, every wall contact (pistons too).
    pub walls: Vec<WallContact>,
}

/// Everything the contact update reads (shared by the strips).
pub(crate) struct ContactBuild<'a> {
    pub discs: &'a Discs,
    pub cells: &'a CellList,
    pub bodies: &'a [SolverBody],
    /// Column bounds of the strips (`strips + 1` entries).
    pub strip_columns: &'a [usize],
    /// Solver-body bounds of the strips (`strips + 1` entries).
    pub strip_bodies: &'a [usize],
    /// The last step's impulses, sorted by key.
    pub impulses: &'a [StoredImpulse],
    /// Where disc `i`'s pair impulses start in `impulses` (pair keys sort by their lower disc);
    /// `n + 1` entries. The wall impulses follow the last pair.
    pub impulse_start: &'a [u32],
    pub walls: &'a [Wall],
    pub solver_walls: &'a [SolverWall],
    pub law: ContactLaw,
    pub wall_law: WallLaw,
    pub dt: f64,
    /// Gravity (acceleration along −y).
    pub gravity: f64,
    pub alert: f64,
    pub reach: f64,
    pub period: Option<Period>,
    /// One strip only: every wall contact (pistons too) goes to `walls`, the serial sweep's
    /// order; with several, [`ContactBuild::pistons`] collects the piston contacts.
    pub single: bool,
}

/// The starting impulses `(P', P_t, M_r)` of a persisting contact: the stored ones, shifted by
/// this step's cohesion and clipped to this step's Coulomb and rolling bounds.
fn warm_start(
    p: &StoredImpulse,
    shift: f64,
    mu: f64,
    roll: f64,
    roll_normal_only: bool,
) -> (f64, f64, f64) {
    let pn = (p.normal + shift).max(0.0);
    let bt = mu * pn;
    let load = if roll_normal_only {
        (pn - shift).max(0.0)
    } else {
        pn
    };
    (
        pn,
        p.tangential.clamp(-bt, bt),
        p.rolling.clamp(-roll * load, roll * load),
    )
}

impl ContactBuild<'_> {
    /// The stored impulse of disc pair `lo < hi`: a scan of `lo`'s few entries (a binary
    /// search over all contacts cost a cache miss per probe).
    fn lookup_pair(&self, lo: usize, key: u64) -> Option<&StoredImpulse> {
        let (s0, s1) = (
            self.impulse_start[lo] as usize,
            self.impulse_start[lo + 1] as usize,
        );
        self.impulses[s0..s1].iter().find(|p| p.key == key)
    }

    fn lookup_wall(&self, key: u64) -> Option<&StoredImpulse> {
        let tail = &self.impulses[*self.impulse_start.last().unwrap_or(&0) as usize..];
        tail.binary_search_by_key(&key, |p| p.key)
            .ok()
            .map(|k| &tail[k])
    }

    /// Fill solver bodies `[b0, b1)` (in place: `bodies` has every disc's slot) with the free
    /// velocities `v + Δt F_ext / m` and the inverse inertias.
    pub fn init_bodies(&self, b0: usize, b1: usize) {
        let d = self.discs;
        let dt = self.dt;
        for s in b0..b1 {
            let i = self.cells.order[s] as usize;
            let m = d.mass[i];
            let inertia = d.inertia(i);
            self.bodies[s].set(
                d.vx[i] + dt * (d.force_x[i] / m),
                d.vy[i] + dt * (d.force_y[i] / m - self.gravity),
                d.omega[i] + dt * d.torque[i] / inertia,
                1.0 / m,
                1.0 / inertia,
            );
        }
    }

    /// Fill `out` with strip `k`'s contacts.
    pub fn strip(&self, k: usize, out: &mut StripContacts) {
        out.interior.clear();
        out.boundary.clear();
        out.walls.clear();
        let d = self.discs;
        let law = self.law;
        let dt = self.dt;
        let (b0, b1) = (self.strip_bodies[k], self.strip_bodies[k + 1]);
        let cells = self.cells;
        let (c0, c1) = (self.strip_columns[k], self.strip_columns[k + 1]);
        cells.for_each_pair_in_columns(c0, c1, &d.x, &d.y, self.reach, self.period, |cand| {
            let (sa, sb) = (cand.a as usize, cand.b as usize);
            let (ia, ib) = (cells.order[sa] as usize, cells.order[sb] as usize);
            let (ra, rb) = (d.radius[ia], d.radius[ib]);
            let gap = cand.dist - ra - rb;
            if gap >= self.alert || cand.dist <= 0.0 {
                return;
            }
            // Orient from the lower disc index to the higher one.
            let (sa, sb, ia, ib, ra, rb, sign) = if ia < ib {
                (sa, sb, ia, ib, ra, rb, 1.0)
            } else {
                (sb, sa, ib, ia, rb, ra, -1.0)
            };
            let nx = sign * cand.dx / cand.dist;
            let ny = sign * cand.dy / cand.dist;
            let (ba, bb) = (&self.bodies[sa], &self.bodies[sb]);
            let wnn = ba.inv_m() + bb.inv_m();
            let wtt = wnn + ra * ra * ba.inv_i() + rb * rb * bb.inv_i();
            let wrr = ba.inv_i() + bb.inv_i();
            let wtr = ra * ba.inv_i() - rb * bb.inv_i();
            let chi = gap <= law.cohesion_range && law.cohesion_force > 0.0;
            let shift = if chi { law.cohesion_force * dt } else { 0.0 };
            let lever = match law.rolling_lever {
                RollingLever::Radius => 0.5 * (ra + rb),
                RollingLever::ReducedRadius => ra * rb / (ra + rb),
            };
            let key = pair_key(ia, ib);
            let mut c = PairContact {
                a: sa as u32,
                b: sb as u32,
                nx,
                ny,
                ra,
                rb,
                rhs_n: gap.max(0.0) / dt,
                shift,
                inv_wnn: 1.0 / wnn,
                inv_wtt: 1.0 / wtt,
                inv_wrr: 1.0 / wrr,
                wnn,
                wtt,
                wrr,
                wtr,
                mu: law.friction,
                roll: law.rolling_friction * lever,
                roll_normal_only: law.rolling_load == RollingLoad::NormalOnly,
                pn: 0.0,
                pt: 0.0,
                mr: 0.0,
                inv_rm: 2.0 / (ra + rb),
                key,
                gap,
            };
            if let Some(p) = self.lookup_pair(ia, key) {
                (c.pn, c.pt, c.mr) = warm_start(p, shift, c.mu, c.roll, c.roll_normal_only);
            }
            let inside = |s: usize| (b0..b1).contains(&s);
            if inside(sa) && inside(sb) {
                out.interior.push(c);
            } else {
                out.boundary.push(c);
            }
        });

        // Disc–wall candidates, wall by wall (pistons apart when there are several strips).
        for kw in 0..self.walls.len() {
            if self.single || self.solver_walls[kw].inv_m == 0.0 {
                self.wall_contacts(kw, b0, b1, &mut out.walls);
            }
        }
    }

    /// Every disc's contacts with the pistons (several strips: they are swept on one thread).
    pub fn pistons(&self, out: &mut Vec<WallContact>) {
        out.clear();
        for kw in 0..self.walls.len() {
            if self.solver_walls[kw].inv_m > 0.0 {
                self.wall_contacts(kw, 0, self.bodies.len(), out);
            }
        }
    }

    /// Candidate contacts of wall `kw` with solver bodies `[b0, b1)`.
    fn wall_contacts(&self, kw: usize, b0: usize, b1: usize, list: &mut Vec<WallContact>) {
        let d = self.discs;
        let law = self.law;
        let wl = self.wall_law;
        let dt = self.dt;
        let w = &self.walls[kw];
        let nrm = w.side.normal();
        let n_axis = if w.side.is_vertical() { nrm[0] } else { nrm[1] };
        let sw = self.solver_walls[kw];
        for s in b0..b1 {
            let i = self.cells.order[s] as usize;
            let (x, y, r) = (d.x[i], d.y[i], d.radius[i]);
            let gap = w.side.gap(w.position, x, y, r);
            if gap >= self.alert {
                continue;
            }
            let b = &self.bodies[s];
            let wnn = b.inv_m() + sw.inv_m;
            let chi = wl.cohesive && gap <= law.cohesion_range && law.cohesion_force > 0.0;
            let shift = if chi { law.cohesion_force * dt } else { 0.0 };
            let point = if w.side.is_vertical() {
                [w.position, y]
            } else {
                [x, w.position]
            };
            let key = wall_key(kw, i);
            let mut c = WallContact {
                disc: s as u32,
                wall: kw as u32,
                nx: nrm[0],
                ny: nrm[1],
                n_axis,
                r,
                rhs_n: gap.max(0.0) / dt,
                shift,
                wnn,
                wtt: b.inv_m() + r * r * b.inv_i(),
                wrr: b.inv_i(),
                wtr: -r * b.inv_i(),
                mu: wl.friction,
                roll: wl.rolling_friction * r,
                roll_normal_only: law.rolling_load == RollingLoad::NormalOnly,
                pn: 0.0,
                pt: 0.0,
                mr: 0.0,
                key,
                point,
            };
            if let Some(p) = self.lookup_wall(key) {
                (c.pn, c.pt, c.mr) = warm_start(p, shift, c.mu, c.roll, c.roll_normal_only);
            }
            list.push(c);
        }
    }
}
