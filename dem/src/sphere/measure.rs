//! Measurements of a 3D world: solid fraction of the box, coordination, sliding / rolling /
//! twisting fractions, the contact stress tensor; the wall forces are on the world.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::error::{DemError, Result, positive};
use crate::measure::Packing;
use crate::sphere::boundary::Face;
use crate::sphere::impulses::pair_key;
use crate::sphere::world::SphereWorld;

/// Relative tolerance of "at the bound" (sliding, rolling, twisting).
const AT_BOUND: f64 = 1e-6;

/// One sphere–sphere contact of the last step, as measurements see it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphereContactRecord {
    /// First sphere (lower index).
    pub i: u32,
    /// Second sphere.
    pub j: u32,
    /// Gap at the start of the step (length; negative = overlap).
    pub gap: f64,
    /// Branch vector from i to j (minimal image; length).
    pub branch: [f64; 3],
    /// Force on j along the normal (force; negative = cohesive tension).
    pub normal_force: f64,
    /// Tangential force on j (force), in the tangent plane.
    pub tangential_force: [f64; 3],
    /// Rolling torque on j (force × length), in the tangent plane.
    pub rolling_torque: [f64; 3],
    /// Torsion torque on j about the normal (force × length).
    pub torsion_torque: f64,
    /// The tangential impulse sits on the Coulomb circle `μ P'` (and `P' > 0`).
    pub sliding: bool,
    /// The rolling impulse sits on its bound (and the bound is > 0).
    pub rolling: bool,
    /// The torsion impulse sits on its bound (and the bound is > 0).
    pub twisting: bool,
    /// Cohesion was active (gap ≤ d_c at the step start).
    pub cohesive: bool,
    /// The non-penetration constraint was active (`P' > 0`): the spheres touch, rather than
    /// feel each other's pull at a distance.
    pub touching: bool,
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl SphereWorld {
    /// Sphere–sphere contacts of the last step (all candidates, with their forces), built on
    /// demand from the solver's scratch (empty after loading until the next step).
    pub fn contacts(&self) -> Vec<SphereContactRecord> {
        let sc = &self.scratch;
        let dt = sc.last_dt;
        let k = self.law.coefficients(dt);
        sc.pair_lists()
            .flatten()
            .map(|c| {
                let (a, b) = (sc.cells.order[c.a as usize], sc.cells.order[c.b() as usize]);
                let shift = c.shift(&k);
                let key = pair_key(a as usize, b as usize);
                let load = if k.normal_only {
                    (c.pn - shift).max(0.0)
                } else {
                    c.pn
                };
                let at = |x: f64, bound: f64| bound > 0.0 && x >= bound * (1.0 - AT_BOUND);
                let dist = c.gap + c.ra + c.rb;
                SphereContactRecord {
                    i: (key >> 32) as u32,
                    j: (key & 0xFFFF_FFFF) as u32,
                    gap: c.gap,
                    branch: c.n.map(|v| v * dist),
                    normal_force: (c.pn - shift) / dt,
                    tangential_force: c.pt.map(|v| v / dt),
                    rolling_torque: c.mr.map(|v| v / dt),
                    torsion_torque: c.mtor / dt,
                    sliding: at(norm(c.pt), k.mu * c.pn),
                    rolling: at(norm(c.mr), k.roll * k.lever(c.ra, c.rb) * load),
                    twisting: at(c.mtor.abs(), k.twist * k.lever(c.ra, c.rb) * load),
                    cohesive: c.cohesive(),
                    touching: c.pn > 0.0,
                }
            })
            .collect()
    }
}

/// Solid fraction of the box, `φ = Σ (4/3) π r³ / (L_x L_y H)` with H the distance from the
/// bottom wall to the top wall (or to the highest sphere top without a top wall).
pub fn box_packing(world: &SphereWorld) -> Result<Packing> {
    let ext = |axis: usize| {
        world.extent(axis).ok_or_else(|| {
            DemError::InvalidConfiguration(format!(
                "box extent along axis {axis} undefined (no period, no opposite walls)"
            ))
        })
    };
    let (lx, ly) = (ext(0)?, ext(1)?);
    let bottom = world
        .wall_on(Face::Bottom)
        .map(|k| world.walls[k].position)
        .ok_or_else(|| DemError::InvalidConfiguration("no bottom wall".into()))?;
    let s = &world.spheres;
    let top = match world.wall_on(Face::Top) {
        Some(k) => world.walls[k].position,
        None => (0..s.len())
            .map(|i| s.z[i] + s.radius[i])
            .fold(bottom, f64::max),
    };
    positive("box height", top - bottom)?;
    let volume: f64 = s.radius.iter().map(|r| 4.0 / 3.0 * PI * r * r * r).sum();
    Ok(Packing::from_solid_fraction(
        volume / (lx * ly * (top - bottom)),
    ))
}

/// Contact statistics of the last step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphereContactStats {
    /// Mean coordination number (contacts per sphere; sphere–wall contacts count once).
    pub coordination: f64,
    /// Sphere–sphere contacts "in contact" (gap ≤ max(d_c, 1e-9) at the step start).
    pub contacts: usize,
    /// Fraction of those on the Coulomb bound (dimensionless).
    pub sliding_fraction: f64,
    /// Fraction of those on the rolling bound (dimensionless).
    pub rolling_fraction: f64,
    /// Fraction of those on the torsion bound (dimensionless).
    pub twisting_fraction: f64,
}

/// Coordination and sliding / rolling / twisting fractions of the last step's contacts.
pub fn contact_stats(world: &SphereWorld) -> SphereContactStats {
    let tol = world.law.cohesion_range.max(1e-9);
    let (mut c, mut sl, mut ro, mut tw) = (0usize, 0usize, 0usize, 0usize);
    for r in world.contacts().iter().filter(|r| r.gap <= tol) {
        c += 1;
        sl += r.sliding as usize;
        ro += r.rolling as usize;
        tw += r.twisting as usize;
    }
    let walls = world.wall_contact_forces().len();
    let n = world.spheres.len().max(1) as f64;
    let f = |k: usize| if c > 0 { k as f64 / c as f64 } else { 0.0 };
    SphereContactStats {
        coordination: (2 * c + walls) as f64 / n,
        contacts: c,
        sliding_fraction: f(sl),
        rolling_fraction: f(ro),
        twisting_fraction: f(tw),
    }
}

/// Contact stress tensor `σ_ab = (1/V) Σ f_a l_b` (force per area; compression > 0) of the
/// last step over the box volume `L_x L_y H`: pair contacts with their branch vectors, wall
/// contacts with the vector from the sphere centre to the contact point. In a static packing
/// under a piston σ, `σ_zz = σ`.
pub fn stress_tensor(world: &SphereWorld) -> Result<[[f64; 3]; 3]> {
    let volume = match (world.extent(0), world.extent(1), world.extent(2)) {
        (Some(a), Some(b), Some(c)) => a * b * c,
        _ => {
            return Err(DemError::InvalidConfiguration(
                "box volume undefined".into(),
            ));
        }
    };
    positive("box volume", volume)?;
    let mut s = [[0.0; 3]; 3];
    for c in world.contacts() {
        let dist = norm(c.branch);
        let n = c.branch.map(|v| v / dist);
        let f: [f64; 3] = std::array::from_fn(|a| c.normal_force * n[a] + c.tangential_force[a]);
        for a in 0..3 {
            for b in 0..3 {
                s[a][b] += f[a] * c.branch[b];
            }
        }
    }
    let sp = &world.spheres;
    for c in world.wall_contact_forces() {
        let centre = sp.centre(c.sphere);
        let l: [f64; 3] = std::array::from_fn(|k| c.point[k] - centre[k]);
        for a in 0..3 {
            for b in 0..3 {
                s[a][b] += c.force[a] * l[b];
            }
        }
    }
    for row in s.iter_mut() {
        for v in row.iter_mut() {
            *v /= volume;
        }
    }
    Ok(s)
}
