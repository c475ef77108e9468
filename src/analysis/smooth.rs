//! The derivative dE/dσ of a noisy curve: local quadratic regression in u = ln σ.
//!
//! At each evaluation point u₀ the samples within a half-width h of u₀ (h =
//! `bandwidth_decades` · ln 10) are fitted with E ≈ b₀ + b₁ (u − u₀) + b₂ (u − u₀)², weighted
//! by the tricube kernel (1 − |u − u₀|³/h³)³ times each point's sample count. Then
//! E(σ₀) = b₀, dE/du = b₁ and dE/dσ = b₁/σ₀.
//!
//! * **Why ln σ.** The tests span two to three decades of stress and E is close to linear in
//!   ln σ: a fixed window in ln σ gives every decade the same resolution, where a window in σ
//!   would be far too wide at low stress and needlessly narrow at high stress.
//! * **Why local quadratic, not linear.** For a first derivative an odd degree difference
//!   (p − ν = 1) makes the bias at the ends the same order as inside: the one-sided windows at
//!   the ends do not bend the slope towards zero as a local linear fit would.
//! * **Bandwidth.** Default 0.2 decades (the window spans 0.4 decades, ±0.2 around u₀): wide
//!   enough that a 1 kHz ramp with amplifier noise gives a derivative whose relative standard
//!   error is a few percent, narrow enough that the curvature of E(ln σ) of the paper's curves
//!   (a change of slope over about a decade) is followed. Wider is smoother and more biased.
//! * **Uncertainty band.** b = L y is linear in the data, so Var(b₁) = s² Σᵢ Lᵢ²/nᵢ, with s² the
//!   per-sample noise variance estimated from the residuals of the smooth at the data points
//!   (s² = Σ nᵢ rᵢ² / (m − 2 tr H + tr HᵀH), the usual equivalent degrees of freedom). The band
//!   is ±1.96 standard errors: it covers the noise, not the smoothing bias (which grows with
//!   the bandwidth and the curvature).
//! * **Ends.** The window stays the same width and becomes one-sided; the standard error grows
//!   there (fewer points, extrapolated slope) and the band shows it. A point is reported only
//!   where the window holds at least [`MIN_WINDOW_POINTS`] points; none is extrapolated past
//!   the data.
//! * **Non-monotone data.** The smoother needs σ sorted and nothing else: E may rise, fall or
//!   plateau. A curve from a run is its loading branch (σ strictly increasing, see
//!   [`super::run`]); points given by a caller must already increase in σ
//!   ([`super::curve::Curve::from_points`] refuses them otherwise).

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::curve::Curve;
use super::error::AnalysisError;

/// The fewest points a window must hold for an estimate at its centre.
pub const MIN_WINDOW_POINTS: usize = 6;

/// The default kernel half-width (decades of σ).
pub const DEFAULT_BANDWIDTH_DECADES: f64 = 0.2;

/// One evaluation point of the smooth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SmoothPoint {
    /// Where (Pa).
    pub stress_pa: f64,
    /// Smoothed void ratio E(σ).
    pub void_ratio: f64,
    /// Its standard error.
    pub void_ratio_se: f64,
    /// dE/dσ (1/Pa): negative on a compaction curve.
    pub de_dsigma_per_pa: f64,
    /// Its standard error (1/Pa).
    pub de_dsigma_se_per_pa: f64,
    /// Points in the window (with nonzero weight).
    pub window_points: usize,
}

/// The smooth of one curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Smooth {
    /// The kernel half-width used (decades).
    pub bandwidth_decades: f64,
    /// The estimated noise of one sample's void ratio (standard deviation).
    pub noise_sd: f64,
    /// Equivalent residual degrees of freedom of the noise estimate.
    pub residual_dof: f64,
    /// The evaluation points, σ increasing.
    pub points: Vec<SmoothPoint>,
}

/// The local fit at `u0`: (b, the rows of L that give b₀ and b₁, points in window).
struct Local {
    b: Vector3<f64>,
    l0: Vec<(usize, f64)>,
    l1: Vec<(usize, f64)>,
    n: usize,
}

fn local_fit(u: &[f64], y: &[f64], w: &[f64], u0: f64, h: f64) -> Option<Local> {
    let mut a = Matrix3::<f64>::zeros();
    let mut rows = Vec::new();
    for i in 0..u.len() {
        let d = u[i] - u0;
        let t = d.abs() / h;
        if t >= 1.0 {
            continue;
        }
        let k = (1.0 - t * t * t).powi(3) * w[i];
        if k <= 0.0 {
            continue;
        }
        let x = Vector3::new(1.0, d, d * d);
        a += k * x * x.transpose();
        rows.push((i, k, x));
    }
    if rows.len() < MIN_WINDOW_POINTS {
        return None;
    }
    // Scale columns so the 3×3 system is well conditioned (d ~ h, d² ~ h²).
    let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0 / h, 1.0 / (h * h)));
    let inv = (s * a * s).try_inverse()?;
    let inv = s * inv * s;
    let mut b = Vector3::zeros();
    let mut l0 = Vec::with_capacity(rows.len());
    let mut l1 = Vec::with_capacity(rows.len());
    for (i, k, x) in &rows {
        let li = inv * (*k * x);
        b += li * y[*i];
        l0.push((*i, li[0]));
        l1.push((*i, li[1]));
    }
    Some(Local {
        b,
        l0,
        l1,
        n: rows.len(),
    })
}

/// Smooths `curve` and evaluates it at `grid_points` points equally spaced in ln σ over its
/// stress range (skipping those whose window holds too few points).
pub fn smooth(
    curve: &Curve,
    bandwidth_decades: f64,
    grid_points: usize,
) -> Result<Smooth, AnalysisError> {
    if !(bandwidth_decades.is_finite() && bandwidth_decades > 0.0 && bandwidth_decades <= 3.0) {
        return Err(AnalysisError::parameter(
            "bandwidth_decades",
            format!("{bandwidth_decades}: must lie in (0, 3] decades of stress"),
        ));
    }
    curve.check_enough("before smoothing")?;
    let h = bandwidth_decades * std::f64::consts::LN_10;
    let u: Vec<f64> = curve.points.iter().map(|p| p.stress_pa.ln()).collect();
    let y: Vec<f64> = curve.points.iter().map(|p| p.void_ratio).collect();
    let w: Vec<f64> = curve.points.iter().map(|p| p.weight).collect();
    let m = u.len();

    // The noise: residuals of the smooth at the data points, with the equivalent degrees of
    // freedom m − 2 tr H + tr HᵀH (H the hat matrix of the smooth at the data points).
    let mut rss = 0.0;
    let mut trace_h = 0.0;
    let mut trace_hth = 0.0;
    let mut fitted = 0usize;
    for i in 0..m {
        let Some(local) = local_fit(&u, &y, &w, u[i], h) else {
            continue;
        };
        fitted += 1;
        rss += w[i] * (y[i] - local.b[0]).powi(2);
        for &(j, l) in &local.l0 {
            if j == i {
                trace_h += l;
            }
            trace_hth += l * l;
        }
    }
    let dof = fitted as f64 - 2.0 * trace_h + trace_hth;
    if fitted < MIN_WINDOW_POINTS || dof < 1.0 {
        return Err(AnalysisError::TooFewPoints {
            curve: curve.label.clone(),
            found: m,
            needed: MIN_WINDOW_POINTS * 2,
            context: format!(
                "the {bandwidth_decades}-decade window leaves no degrees of freedom for the noise; \
                 widen `bandwidth_decades` or record more points"
            ),
        });
    }
    let variance = rss / dof;

    let grid_points = grid_points.max(2);
    let (ulo, uhi) = (u[0], u[m - 1]);
    let mut points = Vec::with_capacity(grid_points);
    for g in 0..grid_points {
        let u0 = ulo + (uhi - ulo) * g as f64 / (grid_points - 1) as f64;
        let Some(local) = local_fit(&u, &y, &w, u0, h) else {
            continue;
        };
        let var_b0: f64 = local.l0.iter().map(|&(i, l)| l * l / w[i]).sum::<f64>() * variance;
        let var_b1: f64 = local.l1.iter().map(|&(i, l)| l * l / w[i]).sum::<f64>() * variance;
        let sigma0 = u0.exp();
        points.push(SmoothPoint {
            stress_pa: sigma0,
            void_ratio: local.b[0],
            void_ratio_se: var_b0.sqrt(),
            de_dsigma_per_pa: local.b[1] / sigma0,
            de_dsigma_se_per_pa: var_b1.sqrt() / sigma0,
            window_points: local.n,
        });
    }
    if points.len() < 2 {
        return Err(AnalysisError::TooFewPoints {
            curve: curve.label.clone(),
            found: m,
            needed: MIN_WINDOW_POINTS,
            context: format!(
                "no {bandwidth_decades}-decade window holds {MIN_WINDOW_POINTS} points; widen \
                 `bandwidth_decades`"
            ),
        });
    }
    Ok(Smooth {
        bandwidth_decades,
        noise_sd: variance.sqrt(),
        residual_dof: dof,
        points,
    })
}

/// Linear interpolation of `(x, y)` (x increasing) at `x0`; `None` outside.
pub fn interpolate(xs: &[f64], ys: &[f64], x0: f64) -> Option<f64> {
    if xs.is_empty() || x0 < xs[0] || x0 > xs[xs.len() - 1] {
        return None;
    }
    let k = xs.partition_point(|&x| x < x0);
    if k == 0 {
        return Some(ys[0]);
    }
    let (x1, x2) = (xs[k - 1], xs[k]);
    if x2 == x1 {
        return Some(ys[k]);
    }
    let t = (x0 - x1) / (x2 - x1);
    Some(ys[k - 1] + t * (ys[k] - ys[k - 1]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::stats::Normal;

    fn noisy(seed: u64, sd: f64) -> Curve {
        // E = 2 − 0.2 ln(σ/1 kPa) − 0.01 ln²(σ/1 kPa): dE/dσ = (−0.2 − 0.02 ln(σ/1 kPa))/σ.
        let mut n = Normal::new(seed);
        let s: Vec<f64> = (0..600)
            .map(|i| 1e3 * 10f64.powf(i as f64 / 200.0))
            .collect();
        let e: Vec<f64> = s
            .iter()
            .map(|s| {
                let v = (s / 1e3).ln();
                2.0 - 0.2 * v - 0.01 * v * v + sd * n.sample()
            })
            .collect();
        Curve::from_points("t", &s, &e).unwrap()
    }

    fn truth(s: f64) -> f64 {
        (-0.2 - 0.02 * (s / 1e3).ln()) / s
    }

    #[test]
    fn derivative_of_a_known_curve_within_its_band() {
        let c = noisy(1, 0.01);
        let sm = smooth(&c, 0.2, 40).unwrap();
        assert!((sm.noise_sd - 0.01).abs() < 0.0015, "noise {}", sm.noise_sd);
        let mut inside = 0;
        for p in &sm.points {
            let z = (p.de_dsigma_per_pa - truth(p.stress_pa)) / p.de_dsigma_se_per_pa;
            if z.abs() < 1.96 {
                inside += 1;
            }
        }
        // A quadratic in u has no local-quadratic bias: the band is the whole error.
        assert!(
            inside as f64 >= 0.85 * sm.points.len() as f64,
            "{inside}/{}",
            sm.points.len()
        );
        // And the end points exist (one-sided windows), with a wider band than the middle.
        assert!((sm.points[0].stress_pa - 1e3).abs() < 1e-6);
        let mid = sm.points[sm.points.len() / 2];
        assert!(sm.points[0].de_dsigma_se_per_pa * 1e3 > mid.de_dsigma_se_per_pa * mid.stress_pa);
    }

    #[test]
    fn binning_leaves_the_derivative_and_its_error() {
        let c = noisy(2, 0.01);
        let full = smooth(&c, 0.25, 20).unwrap();
        let binned = smooth(&c.binned(150), 0.25, 20).unwrap();
        let bs: Vec<f64> = binned.points.iter().map(|p| p.stress_pa.ln()).collect();
        let bd: Vec<f64> = binned
            .points
            .iter()
            .map(|p| p.de_dsigma_per_pa * p.stress_pa)
            .collect();
        let be: Vec<f64> = binned
            .points
            .iter()
            .map(|p| p.de_dsigma_se_per_pa * p.stress_pa)
            .collect();
        let mut compared = 0;
        for a in &full.points {
            let u = a.stress_pa.ln();
            let (Some(d), Some(se)) = (interpolate(&bs, &bd, u), interpolate(&bs, &be, u)) else {
                continue;
            };
            compared += 1;
            let a_d = a.de_dsigma_per_pa * a.stress_pa;
            let a_se = a.de_dsigma_se_per_pa * a.stress_pa;
            let off = (a_d - d).abs() / a_se;
            assert!(off < 0.5, "binned derivative off by {off} standard errors");
            let ratio = se / a_se;
            assert!((0.8..1.25).contains(&ratio), "standard error ratio {ratio}");
        }
        assert!(compared >= 15, "{compared} points compared");
    }

    #[test]
    fn bad_bandwidth_is_refused() {
        let c = noisy(3, 0.01);
        let err = smooth(&c, 0.0, 20).unwrap_err();
        assert!(err.to_string().contains("bandwidth_decades"), "{err}");
        assert!(smooth(&c, f64::NAN, 20).is_err());
    }
}
