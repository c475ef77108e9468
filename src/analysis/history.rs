//! The history offset: curves of one powder prepared differently differ, at high pressure,
//! only by an offset in E (the paper's Fig. 5 left). For each curve against the first of its
//! powder, D(σ) = E(σ) − E_ref(σ) on the smoothed curves over their common range:
//!
//! * the **offset** is the mean of D over the top [`HIGH_FRACTION`] of that range (in ln σ),
//!   weighted by 1/se²;
//! * the stress **above which it stays constant** is the lowest grid stress from which on
//!   upwards every |D − offset| stays within 3 standard errors of D plus `tolerance` (an
//!   absolute allowance in E, default [`DEFAULT_TOLERANCE`], for differences too small to
//!   matter that the standard error alone would call real). `None` when even the top of the
//!   range is not constant (only the topmost points agree).
//!
//! Curves belong to one powder when their radii agree within 0.1 % and their `powder`
//! fields (if both given) are equal.

use serde::Serialize;

use super::curve::Curve;
use super::smooth::{Smooth, interpolate};

/// The share of the common ln σ range (its top) the offset is averaged over.
pub const HIGH_FRACTION: f64 = 0.2;

/// The default absolute allowance in E for "constant".
pub const DEFAULT_TOLERANCE: f64 = 0.002;

const GRID: usize = 60;

/// One curve's offset against the reference of its powder.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct HistoryOffset {
    /// The curve (its label).
    pub curve: String,
    /// The reference curve (the first of its powder).
    pub reference: String,
    /// E − E_ref at high pressure.
    pub offset: f64,
    /// Its standard error.
    pub offset_se: f64,
    /// The stress above which the offset stays constant (Pa).
    pub constant_above_pa: Option<f64>,
    /// The common stress range compared (Pa).
    pub range_pa: (f64, f64),
}

fn same_powder(a: &Curve, b: &Curve) -> bool {
    let radii = match (a.radius_m, b.radius_m) {
        (Some(x), Some(y)) => (x - y).abs() <= 1e-3 * x.abs().max(y.abs()),
        (None, None) => true,
        _ => false,
    };
    let names = match (&a.powder, &b.powder) {
        (Some(x), Some(y)) => x == y,
        _ => true,
    };
    radii && names
}

/// Offsets of every curve against the first curve of its powder (curves and smooths in the
/// same order). Curves alone in their powder, or without a common range, give none.
pub fn offsets(curves: &[Curve], smooths: &[Smooth], tolerance: f64) -> Vec<HistoryOffset> {
    let mut out = Vec::new();
    for k in 0..curves.len() {
        let Some(r) = (0..k).find(|&r| same_powder(&curves[r], &curves[k])) else {
            continue;
        };
        // Only against the first of the powder: skip curves whose reference has one itself.
        if (0..r).any(|q| same_powder(&curves[q], &curves[r])) {
            continue;
        }
        if let Some(o) = offset(
            &curves[k].label,
            &curves[r].label,
            &smooths[k],
            &smooths[r],
            tolerance,
        ) {
            out.push(o);
        }
    }
    out
}

fn columns(s: &Smooth) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    (
        s.points.iter().map(|p| p.stress_pa.ln()).collect(),
        s.points.iter().map(|p| p.void_ratio).collect(),
        s.points.iter().map(|p| p.void_ratio_se).collect(),
    )
}

fn offset(
    label: &str,
    reference: &str,
    s: &Smooth,
    r: &Smooth,
    tolerance: f64,
) -> Option<HistoryOffset> {
    let (su, se, sse) = columns(s);
    let (ru, re, rse) = columns(r);
    let lo = su.first()?.max(*ru.first()?);
    let hi = su.last()?.min(*ru.last()?);
    if hi <= lo {
        return None;
    }
    let mut grid = Vec::with_capacity(GRID);
    for g in 0..GRID {
        let u = lo + (hi - lo) * g as f64 / (GRID - 1) as f64;
        let d = interpolate(&su, &se, u)? - interpolate(&ru, &re, u)?;
        let sd = interpolate(&su, &sse, u)?.hypot(interpolate(&ru, &rse, u)?);
        grid.push((u, d, sd.max(1e-12)));
    }
    let top = hi - HIGH_FRACTION * (hi - lo);
    let (mut sw, mut swd) = (0.0, 0.0);
    let mut top_points = 0usize;
    for &(u, d, sd) in &grid {
        if u >= top {
            let w = 1.0 / (sd * sd);
            sw += w;
            swd += w * d;
            top_points += 1;
        }
    }
    if top_points == 0 {
        return None;
    }
    let mean = swd / sw;
    // Neighbouring smoothed points share most of their data: the mean of the top points is
    // no better known than one of them, so its standard error is the smallest pointwise one,
    // not 1/√(Σw).
    let mean_se = grid
        .iter()
        .filter(|g| g.0 >= top)
        .map(|g| g.2)
        .fold(f64::INFINITY, f64::min);
    let mut constant_above = None;
    for &(u, d, sd) in grid.iter().rev() {
        if (d - mean).abs() <= 3.0 * sd.hypot(mean_se) + tolerance {
            constant_above = Some(u.exp());
        } else {
            break;
        }
    }
    // A run of agreement shorter than the averaging window says nothing about constancy.
    if constant_above.is_some_and(|c: f64| c.ln() > top) {
        constant_above = None;
    }
    Some(HistoryOffset {
        curve: label.to_string(),
        reference: reference.to_string(),
        offset: mean,
        offset_se: mean_se,
        constant_above_pa: constant_above,
        range_pa: (lo.exp(), hi.exp()),
    })
}
