//! The impulses kept from one step to the next (warm start), keyed by sphere pair or by wall
//! and sphere, sorted by key: the index the next contact update looks them up in.

use serde::{Deserialize, Serialize};

use crate::sphere::capacity::{clear_for_refill, trim_after_refill};
use crate::sphere::local::{Coefficients, SpherePair, SphereWallContact, V3};

/// Impulses of one contact kept for the next step's warm start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphereImpulse {
    /// `(i << 32) | j` with `i < j` for sphere pairs; `(WALL_TAG − wall) << 32 | sphere` for
    /// walls.
    pub key: u64,
    /// True normal impulse `P_n` (impulse; negative = cohesive pull).
    pub normal: f64,
    /// Tangential impulse (impulse), a 3-vector in the last step's tangent plane.
    pub tangential: [f64; 3],
    /// Rolling torque impulse (impulse × length), in the last step's tangent plane.
    pub rolling: [f64; 3],
    /// Torsion impulse about the normal (impulse × length).
    pub torsion: f64,
}

/// The high half of a wall contact's key starts here (counting down per wall).
const WALL_TAG: u64 = 0xFFFF_FFFF;

/// Key of a sphere pair `lo < hi`.
#[inline(always)]
pub(crate) fn pair_key(lo: usize, hi: usize) -> u64 {
    ((lo as u64) << 32) | hi as u64
}

/// Key of a sphere–wall contact.
pub(crate) fn wall_key(wall: usize, sphere: usize) -> u64 {
    ((WALL_TAG - wall as u64) << 32) | sphere as u64
}

/// The impulses as a contact holds them: `(P_n, P_t, M_r, M_tor)`, true normal impulse.
fn impulse_of(key: u64, pn: f64, shift: f64, pt: V3, mr: V3, mtor: f64) -> Option<SphereImpulse> {
    let normal = pn - shift;
    let nonzero = normal != 0.0 || pt != [0.0; 3] || mr != [0.0; 3] || mtor != 0.0;
    nonzero.then_some(SphereImpulse {
        key,
        normal,
        tangential: pt,
        rolling: mr,
        torsion: mtor,
    })
}

/// Replace `stored` by this step's non-zero impulses, sorted by key. `order` maps solver
/// bodies to spheres (the pair contacts name solver bodies).
pub(crate) fn store<'a>(
    pairs: impl Iterator<Item = &'a SpherePair>,
    walls: impl Iterator<Item = &'a SphereWallContact>,
    order: &[u32],
    k: &Coefficients,
    stored: &mut Vec<SphereImpulse>,
) {
    clear_for_refill(stored);
    for c in pairs {
        let (i, j) = (order[c.a as usize] as usize, order[c.b() as usize] as usize);
        let shift = c.shift(k);
        if let Some(p) = impulse_of(pair_key(i, j), c.pn, shift, c.pt, c.mr, c.mtor) {
            stored.push(p);
        }
    }
    for c in walls {
        let key = wall_key(c.wall as usize, order[c.sphere as usize] as usize);
        if let Some(p) = impulse_of(key, c.pn, c.shift, c.pt, c.mr, c.mtor) {
            stored.push(p);
        }
    }
    trim_after_refill(stored);
    stored.sort_unstable_by_key(|p| p.key);
}

/// Where sphere `i`'s pair impulses start in the sorted `impulses` (pair keys sort by their
/// lower sphere): `n + 1` entries, the wall impulses after the last.
pub(crate) fn index(impulses: &[SphereImpulse], n: usize, start: &mut Vec<u32>) {
    start.clear();
    start.resize(n + 2, 0);
    for p in impulses {
        start[((p.key >> 32) as usize).min(n) + 1] += 1;
    }
    for i in 0..=n {
        start[i + 1] += start[i];
    }
    start.truncate(n + 1);
}

/// Looks the last step's impulses up by key.
#[derive(Clone, Copy)]
pub(crate) struct Lookup<'a> {
    pub impulses: &'a [SphereImpulse],
    pub start: &'a [u32],
}

impl Lookup<'_> {
    /// The stored impulse of pair `lo < hi` (a scan of `lo`'s few entries).
    pub fn pair(&self, lo: usize, key: u64) -> Option<&SphereImpulse> {
        let (s0, s1) = (self.start[lo] as usize, self.start[lo + 1] as usize);
        self.impulses[s0..s1].iter().find(|p| p.key == key)
    }

    /// The stored impulse of a wall contact.
    pub fn wall(&self, key: u64) -> Option<&SphereImpulse> {
        let tail = &self.impulses[*self.start.last().unwrap_or(&0) as usize..];
        tail.binary_search_by_key(&key, |p| p.key)
            .ok()
            .map(|k| &tail[k])
    }
}
