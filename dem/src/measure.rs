//! Measurements: solid fraction / porosity / void ratio, coordination, sliding and rolling
//! fractions, the contact stress tensor, and the "static" detector.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::discs::Discs;
use crate::error::{DemError, Result, positive};
use crate::wall::Side;
use crate::world::World;

pub use crate::settle::{
    Settling, StaticCriteria, StaticDetector, touching_kinetic_energy_per_disc, watched_height,
};

/// Solid fraction φ with the derived porosity ε = 1 − φ and void ratio e = ε / (1 − ε), all
/// dimensionless.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Packing {
    /// Solid fraction φ.
    pub solid_fraction: f64,
    /// Porosity ε = 1 − φ.
    pub porosity: f64,
    /// Void ratio e = ε / (1 − ε).
    pub void_ratio: f64,
}

impl Packing {
    /// From a solid fraction.
    pub fn from_solid_fraction(phi: f64) -> Self {
        let eps = 1.0 - phi;
        Self {
            solid_fraction: phi,
            porosity: eps,
            void_ratio: eps / phi,
        }
    }
}

/// Area of the part of a disc (centre height `yc`, radius `r`) between heights `y0 < y1`.
pub fn disc_area_in_slab(yc: f64, r: f64, y0: f64, y1: f64) -> f64 {
    // Area of the disc below height h (relative to the centre), by the circular segment formula.
    let below = |h: f64| -> f64 {
        let u = (h / r).clamp(-1.0, 1.0);
        r * r * (u * (1.0 - u * u).sqrt() + u.asin() + PI / 2.0)
    };
    (below(y1 - yc) - below(y0 - yc)).max(0.0)
}

/// Solid fraction of the horizontal slab `[y0, y1]` of a box of `width` (exact disc areas).
pub fn slab_solid_fraction(discs: &Discs, width: f64, y0: f64, y1: f64) -> Result<f64> {
    positive("slab.width", width)?;
    positive("slab.height", y1 - y0)?;
    let area: f64 = (0..discs.len())
        .map(|i| disc_area_in_slab(discs.y[i], discs.radius[i], y0, y1))
        .sum();
    Ok(area / (width * (y1 - y0)))
}

/// Rules that cut the bulk slab out of a deposit (DEM.md section 6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlabRules {
    /// Excluded layer above the floor (length). Default 10 (≈ 10 r).
    pub bottom_margin: f64,
    /// Excluded layer below the mean surface height (length), on top of
    /// `roughness_factor ×` the rms surface roughness. Default 10.
    pub top_margin: f64,
    /// Multiple of the rms column-height roughness also excluded at the top. Default 2.
    pub roughness_factor: f64,
    /// Width of the columns that define the surface profile (length). Default 2 (one diameter).
    pub column_width: f64,
}

impl Default for SlabRules {
    fn default() -> Self {
        Self {
            bottom_margin: 10.0,
            top_margin: 10.0,
            roughness_factor: 2.0,
            column_width: 2.0,
        }
    }
}

/// The bulk slab of a deposit on a floor at `floor` in a box `[x_min, x_min + width)`:
/// returns `(y0, y1)`, or an error when the deposit is too thin for the margins.
pub fn bulk_slab(
    discs: &Discs,
    x_min: f64,
    width: f64,
    floor: f64,
    rules: &SlabRules,
) -> Result<(f64, f64)> {
    positive("slab.width", width)?;
    positive("slab.column_width", rules.column_width)?;
    if discs.is_empty() {
        return Err(DemError::InvalidConfiguration("no discs to measure".into()));
    }
    let ncol = ((width / rules.column_width).floor() as usize).max(1);
    let mut top = vec![floor; ncol];
    for i in 0..discs.len() {
        let u = (discs.x[i] - x_min).rem_euclid(width) / width;
        let c = ((u * ncol as f64) as usize).min(ncol - 1);
        top[c] = top[c].max(discs.y[i] + discs.radius[i]);
    }
    let mean = top.iter().sum::<f64>() / ncol as f64;
    let rms = (top.iter().map(|h| (h - mean).powi(2)).sum::<f64>() / ncol as f64).sqrt();
    let y0 = floor + rules.bottom_margin;
    let y1 = mean - rules.top_margin - rules.roughness_factor * rms;
    if y1 <= y0 + 1.0 {
        return Err(DemError::InvalidConfiguration(format!(
            "deposit too thin for a bulk slab: slab would be [{y0:.2}, {y1:.2}] (mean surface {mean:.2}, roughness {rms:.2})"
        )));
    }
    Ok((y0, y1))
}

/// Solid fraction of the box between the bottom wall and the top wall (the piston), the
/// definition of DEM.md section 1: `φ = Σ π r² / (L · H)`. Without a top wall H reaches the
/// highest disc top.
pub fn box_packing(world: &World) -> Result<Packing> {
    let width = world.box_width().ok_or_else(|| {
        DemError::InvalidConfiguration("box width undefined (no period, no side walls)".into())
    })?;
    let bottom = world
        .wall_on(Side::Bottom)
        .map(|k| world.walls[k].position)
        .ok_or_else(|| DemError::InvalidConfiguration("no bottom wall".into()))?;
    let d = &world.discs;
    let top = match world.wall_on(Side::Top) {
        Some(k) => world.walls[k].position,
        None => (0..d.len())
            .map(|i| d.y[i] + d.radius[i])
            .fold(bottom, f64::max),
    };
    positive("box height", top - bottom)?;
    let area: f64 = d.radius.iter().map(|r| PI * r * r).sum();
    Ok(Packing::from_solid_fraction(
        area / (width * (top - bottom)),
    ))
}

/// Contact statistics of the last step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactStats {
    /// Mean coordination number (contacts per disc, disc–wall contacts count once).
    pub coordination: f64,
    /// Disc–disc contacts "in contact" (gap ≤ max(d_c, 1e-9 r) at the step start).
    pub contacts: usize,
    /// Fraction of those at the Coulomb bound (dimensionless).
    pub sliding_fraction: f64,
    /// Fraction of those at the rolling-friction bound (dimensionless).
    pub rolling_fraction: f64,
}

/// Coordination and sliding/rolling fractions from the last step's contacts. A disc–disc pair is
/// in contact when its gap is within the cohesion range (or touching when F_C = 0).
pub fn contact_stats(world: &World) -> ContactStats {
    let tol = world.contact_law.cohesion_range.max(1e-9);
    let mut c = 0usize;
    let mut sl = 0usize;
    let mut ro = 0usize;
    for r in world.contacts() {
        if r.gap <= tol {
            c += 1;
            sl += r.sliding as usize;
            ro += r.rolling as usize;
        }
    }
    let walls = world.wall_contact_forces().len();
    let n = world.discs.len().max(1) as f64;
    let f = |k: usize| if c > 0 { k as f64 / c as f64 } else { 0.0 };
    ContactStats {
        coordination: (2 * c + walls) as f64 / n,
        contacts: c,
        sliding_fraction: f(sl),
        rolling_fraction: f(ro),
    }
}

/// Mean geometric coordination number of the discs whose centre lies in `[y0, y1]`: pairs with a
/// gap ≤ `tolerance` (length), plus touching walls. For as-built configurations (no step yet).
pub fn geometric_coordination(world: &World, tolerance: f64, y0: f64, y1: f64) -> f64 {
    let d = &world.discs;
    let n = d.len();
    let period = world.periodic.map(|p| crate::broadphase::Period {
        x_min: p.x_min,
        length: p.length,
    });
    let rmax = d.radius.iter().cloned().fold(0.0, f64::max);
    let mut cells = crate::broadphase::CellList::default();
    cells.build(&d.x, &d.y, 2.0 * rmax + tolerance, period);
    let mut count = vec![0u32; n];
    cells.for_each_pair(&d.x, &d.y, 2.0 * rmax + tolerance, period, |c| {
        let (i, j) = (
            cells.order[c.a as usize] as usize,
            cells.order[c.b as usize] as usize,
        );
        if c.dist - d.radius[i] - d.radius[j] <= tolerance {
            count[i] += 1;
            count[j] += 1;
        }
    });
    for w in &world.walls {
        for i in 0..n {
            if w.side.gap(w.position, d.x[i], d.y[i], d.radius[i]) <= tolerance {
                count[i] += 1;
            }
        }
    }
    let (mut s, mut m) = (0u64, 0u64);
    for i in 0..n {
        if d.y[i] >= y0 && d.y[i] <= y1 {
            s += count[i] as u64;
            m += 1;
        }
    }
    if m == 0 { 0.0 } else { s as f64 / m as f64 }
}

/// Contact stress tensor `σ_ab = (1/A) Σ f_a l_b` (force per length in 2D; compression > 0) of
/// the last step over the box area `L · H`: disc–disc contacts with their branch vectors, plus
/// disc–wall contacts with the vector from the disc centre to the contact point. In a static
/// packing under a piston σ, `σ_yy = σ` (the virial theorem).
pub fn stress_tensor(world: &World) -> Result<[[f64; 2]; 2]> {
    let width = world
        .box_width()
        .ok_or_else(|| DemError::InvalidConfiguration("box width undefined".into()))?;
    let height = world.box_height().ok_or_else(|| {
        DemError::InvalidConfiguration("box height undefined (no top wall)".into())
    })?;
    positive("box area", width * height)?;
    let mut s = [[0.0; 2]; 2];
    for c in world.contacts() {
        let dist = (c.branch[0].powi(2) + c.branch[1].powi(2)).sqrt();
        let (nx, ny) = (c.branch[0] / dist, c.branch[1] / dist);
        let f = [
            c.normal_force * nx - c.tangential_force * ny,
            c.normal_force * ny + c.tangential_force * nx,
        ];
        for a in 0..2 {
            for b in 0..2 {
                s[a][b] += f[a] * c.branch[b];
            }
        }
    }
    let d = &world.discs;
    for c in world.wall_contact_forces() {
        let l = [c.point[0] - d.x[c.disc], c.point[1] - d.y[c.disc]];
        for a in 0..2 {
            for b in 0..2 {
                s[a][b] += c.force[a] * l[b];
            }
        }
    }
    let area = width * height;
    for row in s.iter_mut() {
        for v in row.iter_mut() {
            *v /= area;
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slab_area_of_a_whole_disc_is_pi_r2() {
        assert!((disc_area_in_slab(0.0, 1.0, -5.0, 5.0) - PI).abs() < 1e-12);
        assert!((disc_area_in_slab(0.0, 1.0, 0.0, 5.0) - PI / 2.0).abs() < 1e-12);
        assert_eq!(disc_area_in_slab(10.0, 1.0, 0.0, 5.0), 0.0);
    }

    #[test]
    fn packing_relations() {
        let p = Packing::from_solid_fraction(0.4);
        assert!((p.porosity - 0.6).abs() < 1e-15);
        assert!((p.void_ratio - 1.5).abs() < 1e-12);
    }
}
