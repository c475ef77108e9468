//! How well a set of rescaled derivatives collapse onto one curve.
//!
//! Each curve k gives y_k(σ) = ln(r_k · (−dE/dσ)) from its smooth (with `pressure_scale`
//! `sigma0`: ln(−σ0_k dE/dσ) against σ/σ0_k). On a grid of [`GRID_POINTS`] points equally
//! spaced in ln x over the range all curves share (and above `min_stress_pa`), the spread is
//! the root mean square deviation of the y_k from their mean at each grid point; the **score**
//! is the root mean square of that spread over the grid. It is a relative spread: 0.1 means
//! the curves lie within about ±10 % of their common curve.
//!
//! **Threshold 0.10.** (1) A factor f between two curves gives a score of ln(f)/2: the raw
//! derivatives of powders whose radii differ by 2 (as the paper's 1.94 and 4.03 µm) score
//! 0.35, 3.5 times the threshold, so a real size effect cannot pass as a collapse. (2) The
//! paper calls its r-rescaled collapse "of fair quality" without a number; 0.10 asks for
//! curves within about ±10 % of their common curve, tight enough to tell a factor 1.25
//! between two curves (score 0.11) from none. (3) Noise alone makes curves differ: the
//! **noise floor** is the score expected from the pointwise standard errors alone
//! (√((K−1)/K · mean se²), se the relative standard error of each −dE/dσ). When the noise floor
//! reaches the threshold the data cannot tell a collapse from a 10 % mismatch and the verdict
//! is `inconclusive` rather than a pass.
//!
//! **Where to score.** The relative error of −dE/dσ grows without bound where the curve
//! flattens, and preparations differ at low stress: the paper's collapse is one "at high
//! pressures". Give `min_stress_pa` to score (and fit) only there.

use serde::Serialize;

use super::smooth::{Smooth, interpolate};

/// Grid points over the common range.
pub const GRID_POINTS: usize = 40;

/// The default collapse threshold (relative spread, see the module docs).
pub const DEFAULT_THRESHOLD: f64 = 0.10;

/// The verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Score below the threshold, noise floor below it too.
    Collapsed,
    /// Score at or above the threshold.
    NotCollapsed,
    /// The noise floor reaches the threshold: the data cannot decide.
    Inconclusive,
}

impl Verdict {
    /// The verdict as an operator reads it in a figure ("not collapsed"), where the enum's
    /// Debug name ("NotCollapsed") would read as code.
    pub fn words(self) -> &'static str {
        match self {
            Verdict::Collapsed => "collapsed",
            Verdict::NotCollapsed => "not collapsed",
            Verdict::Inconclusive => "inconclusive",
        }
    }
}

/// The score of a set of curves.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct CollapseScore {
    /// RMS relative spread over the common range.
    pub score: f64,
    /// The threshold it was judged against.
    pub threshold: f64,
    /// The score noise alone would give.
    pub noise_floor: f64,
    /// The verdict.
    pub verdict: Verdict,
    /// The common range of the abscissa (Pa, or σ/σ* when rescaled).
    pub range: (f64, f64),
    /// Grid points used.
    pub grid_points: usize,
    /// Curves compared.
    pub curves: usize,
}

/// One curve for scoring: its smooth, the factor on −dE/dσ (r, or σ0) and the divisor of σ
/// (1, σ*, or σ0).
#[derive(Debug, Clone, Copy)]
pub struct Scaled<'a> {
    /// The smooth.
    pub smooth: &'a Smooth,
    /// y = ln(factor · (−dE/dσ)).
    pub factor: f64,
    /// x = σ / divisor.
    pub divisor: f64,
}

/// The points of a scaled curve where −dE/dσ > 0: (ln x, y, relative se).
fn scaled_points(c: &Scaled<'_>) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut out = (Vec::new(), Vec::new(), Vec::new());
    for p in &c.smooth.points {
        let k = -p.de_dsigma_per_pa;
        if k > 0.0 {
            out.0.push((p.stress_pa / c.divisor).ln());
            out.1.push((c.factor * k).ln());
            out.2.push(p.de_dsigma_se_per_pa / k);
        }
    }
    out
}

/// Scores `curves` over their common range above `min_x` (in the scaled abscissa). `Err`
/// says why no score can be given (fewer than two curves, no common range ...).
pub fn score(
    curves: &[Scaled<'_>],
    min_x: Option<f64>,
    threshold: f64,
) -> Result<CollapseScore, String> {
    if curves.len() < 2 {
        return Err(format!(
            "a collapse needs at least two curves; {} given",
            curves.len()
        ));
    }
    let pts: Vec<_> = curves.iter().map(scaled_points).collect();
    let mut lo = min_x.map_or(f64::NEG_INFINITY, f64::ln);
    let mut hi = f64::INFINITY;
    for (u, _, _) in &pts {
        let (Some(first), Some(last)) = (u.first(), u.last()) else {
            return Err("a curve has no point where E falls with σ".into());
        };
        lo = lo.max(*first);
        hi = hi.min(*last);
    }
    // At least a tenth of a decade in common, or the "collapse" is one point.
    if hi - lo < 0.1 * std::f64::consts::LN_10 {
        return Err(format!(
            "the curves share no stress range of at least 0.1 decades (common {:.3e} – {:.3e})",
            lo.exp(),
            hi.exp()
        ));
    }
    let k = curves.len() as f64;
    let (mut spread2, mut noise2, mut used) = (0.0, 0.0, 0usize);
    for g in 0..GRID_POINTS {
        let u0 = lo + (hi - lo) * g as f64 / (GRID_POINTS - 1) as f64;
        let mut ys = Vec::with_capacity(curves.len());
        let mut ses = Vec::with_capacity(curves.len());
        for (u, y, se) in &pts {
            // A gap (a stretch where E did not fall) leaves this grid point out.
            let (Some(yv), Some(sv)) = (interpolate(u, y, u0), interpolate(u, se, u0)) else {
                break;
            };
            ys.push(yv);
            ses.push(sv);
        }
        if ys.len() < curves.len() {
            continue;
        }
        let mean = ys.iter().sum::<f64>() / k;
        spread2 += ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / k;
        noise2 += (k - 1.0) / k * ses.iter().map(|s| s * s).sum::<f64>() / k;
        used += 1;
    }
    if used < 5 {
        return Err(format!(
            "only {used} common grid points where every curve falls with σ"
        ));
    }
    let score = (spread2 / used as f64).sqrt();
    let noise_floor = (noise2 / used as f64).sqrt();
    let verdict = if noise_floor >= threshold {
        Verdict::Inconclusive
    } else if score < threshold {
        Verdict::Collapsed
    } else {
        Verdict::NotCollapsed
    };
    Ok(CollapseScore {
        score,
        threshold,
        noise_floor,
        verdict,
        range: (lo.exp(), hi.exp()),
        grid_points: used,
        curves: curves.len(),
    })
}
