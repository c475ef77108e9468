//! Ballistic deposition with a capture radius (DEM.md section 6).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Configuration, Sides};
use crate::error::{DemError, Result, positive};

/// Parameters of a ballistic deposit.
///
/// Discs fall one by one on vertical lines at uniformly random x (periodic box). A falling disc is
/// captured at the first height where its centre comes within `capture_radius × radius` of a
/// deposited disc's centre, or where it reaches the floor; it is then moved along the line
/// joining it to the capturing disc until it touches something, and sticks. `capture_radius = 2`
/// is plain ballistic deposition (stick on contact); larger values give looser deposits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BallisticDeposition {
    /// Number of discs (≥ 1).
    pub count: usize,
    /// Width of the periodic box (length, ≥ 2 radius). Typical 50–200.
    pub width: f64,
    /// Disc radius (length). Default 1.
    pub radius: f64,
    /// Capture radius r_capt, centre to centre, in units of the radius (dimensionless, ≥ 2).
    /// Typical 2–4; larger is looser.
    pub capture_radius: f64,
    /// Random seed.
    pub seed: u64,
}

impl Default for BallisticDeposition {
    fn default() -> Self {
        Self {
            count: 2000,
            width: 60.0,
            radius: 1.0,
            capture_radius: 2.0,
            seed: 1,
        }
    }
}

impl BallisticDeposition {
    /// Check the parameters.
    pub fn validate(&self) -> Result<()> {
        positive("deposit.radius", self.radius)?;
        positive("deposit.width", self.width)?;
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
        if self.width < 2.0 * self.radius {
            return Err(DemError::InvalidParameter {
                name: "deposit.width",
                value: self.width,
                requirement: "must be at least one diameter",
            });
        }
        Ok(())
    }

    /// Build the deposit (floor at y = 0, box `[0, width)` periodic).
    pub fn generate(&self) -> Result<Configuration> {
        self.validate()?;
        let r = self.radius;
        let l = self.width;
        let rc = self.capture_radius * r;
        let d2 = 2.0 * r;
        let bin_w = rc.max(d2);
        let nbins = ((l / bin_w).floor() as usize).max(1);
        let bin_w = l / nbins as f64;
        let mut bins: Vec<Vec<u32>> = vec![Vec::new(); nbins];
        let mut xs: Vec<f64> = Vec::with_capacity(self.count);
        let mut ys: Vec<f64> = Vec::with_capacity(self.count);
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let min_image = |dx: f64| dx - l * (dx / l).round();
        // Bins whose discs may lie within `reach` of x (each bin once).
        let bins_near = |x: f64, reach: f64| -> Vec<usize> {
            let lo = ((x - reach) / bin_w).floor() as i64;
            let hi = ((x + reach) / bin_w).floor() as i64;
            if (hi - lo + 1) as usize >= nbins {
                return (0..nbins).collect();
            }
            (lo..=hi)
                .map(|b| b.rem_euclid(nbins as i64) as usize)
                .collect()
        };
        for _ in 0..self.count {
            let x0 = rng.random::<f64>() * l;
            // Capture: the highest height where the centre comes within rc of a deposited disc.
            let mut best_y = r;
            let mut target: Option<usize> = None;
            for b in bins_near(x0, rc) {
                for &k in &bins[b] {
                    let k = k as usize;
                    let dx = min_image(xs[k] - x0);
                    if dx.abs() < rc {
                        let y = ys[k] + (rc * rc - dx * dx).sqrt();
                        if y > best_y {
                            best_y = y;
                            target = Some(k);
                        }
                    }
                }
            }
            let (mut px, mut py) = (x0, best_y);
            if let Some(k) = target {
                // Move along the line towards the capturing disc until the first contact.
                let tx = x0 + min_image(xs[k] - x0);
                let (ux, uy) = (tx - x0, ys[k] - best_y);
                let len = (ux * ux + uy * uy).sqrt();
                let (ux, uy) = (ux / len, uy / len);
                let mut s_hit = (len - d2).max(0.0);
                if uy < 0.0 {
                    s_hit = s_hit.min((r - py) / uy);
                }
                for b in bins_near(x0, rc + d2) {
                    for &q in &bins[b] {
                        let q = q as usize;
                        let qx = x0 + min_image(xs[q] - x0);
                        let (wx, wy) = (px - qx, py - ys[q]);
                        let bq = ux * wx + uy * wy;
                        let cq = wx * wx + wy * wy - d2 * d2;
                        let disc = bq * bq - cq;
                        if disc >= 0.0 {
                            let s = -bq - disc.sqrt();
                            if s >= -1e-12 && s < s_hit {
                                s_hit = s.max(0.0);
                            }
                        }
                    }
                }
                px += s_hit * ux;
                py += s_hit * uy;
                // Exact touching with the hit disc is up to rounding; never below the floor.
                py = py.max(r);
            }
            let px = px.rem_euclid(l);
            let b = ((px / bin_w) as usize).min(nbins - 1);
            bins[b].push(xs.len() as u32);
            xs.push(px);
            ys.push(py);
        }
        Ok(Configuration {
            description: format!(
                "ballistic deposit: {} discs, width {}, radius {}, capture radius {} r, seed {}",
                self.count, self.width, self.radius, self.capture_radius, self.seed
            ),
            radius: vec![r; xs.len()],
            x: xs,
            y: ys,
            x_min: 0.0,
            width: l,
            sides: Sides::Periodic,
            floor: 0.0,
        })
    }
}
