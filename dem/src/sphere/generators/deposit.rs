//! Ballistic deposition of spheres from above with a capture radius (DEM.md sections 6 and 9):
//! the 3D analogue of [`crate::generators::BallisticDeposition`], periodic in x and y.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::SphereConfiguration;
use crate::error::{DemError, Result, positive};
use crate::generators::Sides;

/// Parameters of a 3D ballistic deposit.
///
/// Spheres fall one by one along vertical lines at uniformly random (x, y) in a box periodic in
/// x and y. A falling sphere is captured at the first height where its centre comes within
/// `capture_radius × radius` of a deposited sphere's centre, or where it reaches the floor; it
/// is then moved along the line joining it to the capturing sphere until it touches something,
/// and sticks. `capture_radius = 2` is plain ballistic deposition (stick on first contact),
/// whose bulk solid fraction is about 0.15 (Lubachevsky, Privman and Roy, Phys. Rev. E 47, 48
/// (1993)); larger values give looser deposits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SphereDeposition {
    /// Number of spheres (≥ 1).
    pub count: usize,
    /// Extent of the periodic box in x (length, ≥ 2 capture radii). Typical 16–50.
    pub lx: f64,
    /// Extent of the periodic box in y (length, ≥ 2 capture radii).
    pub ly: f64,
    /// Sphere radius (length). Default 1.
    pub radius: f64,
    /// Capture radius r_capt, centre to centre, in units of the radius (dimensionless, ≥ 2).
    pub capture_radius: f64,
    /// Random seed.
    pub seed: u64,
}

impl Default for SphereDeposition {
    fn default() -> Self {
        Self {
            count: 2000,
            lx: 16.0,
            ly: 16.0,
            radius: 1.0,
            capture_radius: 2.0,
            seed: 1,
        }
    }
}

/// A square grid of columns over the periodic (x, y) cell holding the deposited spheres.
struct Columns {
    n: [usize; 2],
    size: [f64; 2],
    cells: Vec<Vec<u32>>,
}

impl Columns {
    fn new(l: [f64; 2], min_size: f64) -> Self {
        let n = l.map(|l| ((l / min_size).floor() as usize).max(1));
        Self {
            n,
            size: [l[0] / n[0] as f64, l[1] / n[1] as f64],
            cells: vec![Vec::new(); n[0] * n[1]],
        }
    }

    fn index(&self, p: [f64; 2]) -> [usize; 2] {
        [0, 1].map(|k| ((p[k] / self.size[k]) as usize).min(self.n[k] - 1))
    }

    fn push(&mut self, p: [f64; 2], id: usize) {
        let [i, j] = self.index(p);
        self.cells[j * self.n[0] + i].push(id as u32);
    }

    /// Every sphere in the columns that may hold a centre within `reach` of `p` horizontally
    /// (each column once).
    fn near(&self, p: [f64; 2], reach: f64, mut visit: impl FnMut(usize)) {
        let range = |k: usize| -> Vec<usize> {
            let lo = ((p[k] - reach) / self.size[k]).floor() as i64;
            let hi = ((p[k] + reach) / self.size[k]).floor() as i64;
            if (hi - lo + 1) as usize >= self.n[k] {
                return (0..self.n[k]).collect();
            }
            (lo..=hi)
                .map(|b| b.rem_euclid(self.n[k] as i64) as usize)
                .collect()
        };
        let xs = range(0);
        for j in range(1) {
            for &i in &xs {
                for &s in &self.cells[j * self.n[0] + i] {
                    visit(s as usize);
                }
            }
        }
    }
}

impl SphereDeposition {
    /// Check the parameters.
    pub fn validate(&self) -> Result<()> {
        positive("deposit.radius", self.radius)?;
        positive("deposit.lx", self.lx)?;
        positive("deposit.ly", self.ly)?;
        if !(self.capture_radius >= 2.0 && self.capture_radius.is_finite()) {
            return Err(DemError::InvalidParameter {
                name: "deposit.capture_radius",
                value: self.capture_radius,
                requirement: "must be finite and >= 2 (centre-to-centre, in radii)",
            });
        }
        if self.count == 0 {
            return Err(DemError::InvalidParameter {
                name: "deposit.count",
                value: 0.0,
                requirement: "must be >= 1 (an empty box)",
            });
        }
        // The minimal image must be the only image within a capture radius.
        let least = 2.0 * self.capture_radius * self.radius;
        for (name, l) in [("deposit.lx", self.lx), ("deposit.ly", self.ly)] {
            if l < least {
                return Err(DemError::InvalidParameter {
                    name,
                    value: l,
                    requirement: "must be at least two capture radii (2 r_capt r)",
                });
            }
        }
        Ok(())
    }

    /// Build the deposit (floor at z = 0, box `[0, lx) × [0, ly)` periodic in x and y).
    pub fn generate(&self) -> Result<SphereConfiguration> {
        self.validate()?;
        let r = self.radius;
        let l = [self.lx, self.ly];
        let rc = self.capture_radius * r;
        let d2 = 2.0 * r;
        let mut columns = Columns::new(l, rc.max(d2));
        let mut c: Vec<[f64; 3]> = Vec::with_capacity(self.count);
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let image = |d: f64, k: usize| d - l[k] * (d / l[k]).round();
        for _ in 0..self.count {
            let p0 = [rng.random::<f64>() * l[0], rng.random::<f64>() * l[1]];
            // Capture: the highest height where the centre comes within rc of a deposited one.
            let mut best_z = r;
            let mut target: Option<usize> = None;
            columns.near(p0, rc, |k| {
                let (dx, dy) = (image(c[k][0] - p0[0], 0), image(c[k][1] - p0[1], 1));
                let rho2 = dx * dx + dy * dy;
                if rho2 < rc * rc {
                    let z = c[k][2] + (rc * rc - rho2).sqrt();
                    if z > best_z {
                        best_z = z;
                        target = Some(k);
                    }
                }
            });
            let mut p = [p0[0], p0[1], best_z];
            if let Some(k) = target {
                // Move along the line towards the capturing centre until the first contact.
                let t = [
                    p0[0] + image(c[k][0] - p0[0], 0),
                    p0[1] + image(c[k][1] - p0[1], 1),
                    c[k][2],
                ];
                let u = [t[0] - p[0], t[1] - p[1], t[2] - p[2]];
                let len = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
                let u = u.map(|v| v / len);
                let mut s_hit = (len - d2).max(0.0);
                if u[2] < 0.0 {
                    s_hit = s_hit.min((r - p[2]) / u[2]);
                }
                columns.near(p0, rc + d2, |q| {
                    let w = [
                        p[0] - (p0[0] + image(c[q][0] - p0[0], 0)),
                        p[1] - (p0[1] + image(c[q][1] - p0[1], 1)),
                        p[2] - c[q][2],
                    ];
                    let b = u[0] * w[0] + u[1] * w[1] + u[2] * w[2];
                    let cq = w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - d2 * d2;
                    let disc = b * b - cq;
                    if disc >= 0.0 {
                        let s = -b - disc.sqrt();
                        if s >= -1e-12 && s < s_hit {
                            s_hit = s.max(0.0);
                        }
                    }
                });
                for k in 0..3 {
                    p[k] += s_hit * u[k];
                }
                // Exact touching is up to rounding; never below the floor.
                p[2] = p[2].max(r);
            }
            // rem_euclid of a tiny negative number rounds up to the period itself.
            let wrap = |v: f64, l: f64| {
                let w = v.rem_euclid(l);
                if w >= l { 0.0 } else { w }
            };
            let p = [wrap(p[0], l[0]), wrap(p[1], l[1]), p[2]];
            columns.push([p[0], p[1]], c.len());
            c.push(p);
        }
        let n = c.len();
        Ok(SphereConfiguration {
            description: format!(
                "3D ballistic deposit: {} spheres, box {} x {}, radius {}, capture radius {} r, seed {}",
                self.count, self.lx, self.ly, self.radius, self.capture_radius, self.seed
            ),
            x: c.iter().map(|p| p[0]).collect(),
            y: c.iter().map(|p| p[1]).collect(),
            z: c.iter().map(|p| p[2]).collect(),
            radius: vec![r; n],
            x_min: 0.0,
            y_min: 0.0,
            lx: self.lx,
            ly: self.ly,
            sides_x: Sides::Periodic,
            sides_y: Sides::Periodic,
            floor: 0.0,
        })
    }
}
