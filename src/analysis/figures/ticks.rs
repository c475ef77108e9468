//! Axis ranges and ticks computed before drawing, and the number formats of the figures' text
//! (10³, 2×10³, 1.92×10⁻⁷; linear labels with the decimals their step needs).

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// A log-axis range with a little margin, for positive values.
pub(super) fn log_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo.is_finite() && hi > 0.0).then(|| {
        let (lo, hi) = if hi > lo {
            (lo, hi)
        } else {
            (lo / 2.0, hi * 2.0)
        };
        (lo / 1.15, hi * 1.15)
    })
}

pub(super) fn lin_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    lo.is_finite().then(|| {
        let pad = ((hi - lo) * 0.05).max(1e-3);
        (lo - pad, hi + pad)
    })
}

/// An integer as Unicode superscript digits, with the superscript minus: 10⁻² reads as a
/// physicist writes it, where plotters' `{:e}` gives "1e-2".
pub(super) fn superscript(n: i32) -> String {
    n.to_string()
        .chars()
        .map(|c| match c {
            '-' => '⁻',
            '0' => '⁰',
            '1' => '¹',
            '2' => '²',
            '3' => '³',
            '4' => '⁴',
            '5' => '⁵',
            '6' => '⁶',
            '7' => '⁷',
            '8' => '⁸',
            '9' => '⁹',
            other => other,
        })
        .collect()
}

/// m × 10ⁿ with `digits` significant digits ("1.92×10⁻⁷"; a power of ten alone, "10⁻⁴"), for
/// the numbers in legends.
pub fn scientific(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return "n/a".to_string();
    }
    let text = format!("{:.*e}", digits.saturating_sub(1), v);
    let (mantissa, exponent) = text.split_once('e').unwrap_or((&text, "0"));
    let mantissa = mantissa.replace('-', "−");
    match (exponent.parse::<i32>().unwrap_or(0), mantissa.as_str()) {
        (0, _) => mantissa,
        // A power of ten is written as one, as a physicist does: 10⁻⁴, not 1×10⁻⁴.
        (n, "1") => format!("10{}", superscript(n)),
        (n, "−1") => format!("−10{}", superscript(n)),
        (n, _) => format!("{mantissa}×10{}", superscript(n)),
    }
}

/// One axis's ticks: the labelled values (`bold`), the lighter grid lines (`light`), and the
/// text at each bold value. Computed here rather than by plotters so every label is known
/// before drawing (plotters' log axis repeats a decade and labels nothing below one decade).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Ticks {
    pub(super) bold: Vec<f64>,
    pub(super) light: Vec<f64>,
    pub(super) labels: Vec<String>,
}

impl Ticks {
    /// The label of a bold value (plotters hands back exactly the values it was given).
    pub(super) fn label_at(&self, v: f64) -> String {
        self.bold
            .iter()
            .zip(&self.labels)
            .min_by(|a, b| (a.0 - v).abs().total_cmp(&(b.0 - v).abs()))
            .map(|(_, l)| l.clone())
            .unwrap_or_default()
    }
}

/// The label of (tenths/10) × 10ᵉ on a log axis: "10³" at a decade, "2×10³" or "1.5×10³"
/// between.
fn log_label(tenths: u32, e: i32) -> String {
    let power = format!("10{}", superscript(e));
    match (tenths / 10, tenths % 10) {
        (1, 0) => power,
        (m, 0) => format!("{m}×{power}"),
        (m, t) => format!("{m}.{t}×{power}"),
    }
}

/// Log-axis ticks over [lo, hi] (lo > 0): decades, every k-th one when there are more than
/// eight; below three decades 1, 2 and 5 × 10ᵉ instead, then all of 1–9, then 1.0–9.9 (each
/// step only while the one before labels fewer than three), so a short range is still
/// labelled. The light lines are 1–9 × 10ᵉ.
pub(super) fn log_ticks(lo: f64, hi: f64) -> Ticks {
    let e_lo = lo.log10().floor() as i32;
    let e_hi = hi.log10().ceil() as i32;
    // Mantissas in tenths, so 1.5 × 10³ is exact integers until the one multiplication.
    let points = |tenths: &mut dyn Iterator<Item = u32>| -> Vec<(f64, u32, i32)> {
        let tenths: Vec<u32> = tenths.collect();
        (e_lo..=e_hi)
            .flat_map(|e| {
                tenths
                    .iter()
                    .map(move |&t| (f64::from(t) / 10.0 * 10f64.powi(e), t, e))
            })
            .filter(|p| p.0 >= lo && p.0 <= hi)
            .collect()
    };
    let decades = points(&mut std::iter::once(10));
    let labelled = if decades.len() >= 3 {
        // Every k-th decade, k chosen so at most eight are labelled, on multiples of k.
        let k = decades.len().div_ceil(8) as i32;
        decades
            .into_iter()
            .filter(|p| p.2.rem_euclid(k) == 0)
            .collect()
    } else {
        let finer: [&mut dyn Iterator<Item = u32>; 3] = [
            &mut [10, 20, 50].into_iter(),
            &mut (10..=90).step_by(10),
            &mut (10..=99),
        ];
        let mut chosen = Vec::new();
        for tenths in finer {
            chosen = points(tenths);
            if chosen.len() >= 3 {
                break;
            }
        }
        chosen
    };
    Ticks {
        bold: labelled.iter().map(|p| p.0).collect(),
        light: points(&mut (10..=90).step_by(10))
            .iter()
            .map(|p| p.0)
            .collect(),
        labels: labelled.iter().map(|p| log_label(p.1, p.2)).collect(),
    }
}

/// Linear-axis ticks over [lo, hi]: about eight at multiples of a step of 1, 2 or 5 × 10ᵖ,
/// each label with the decimals the step needs (0.63, 0.64: no 0.30000000004, and two
/// neighbours never read the same).
pub(super) fn lin_ticks(lo: f64, hi: f64) -> Ticks {
    let raw_step = ((hi - lo) / 8.0).max(f64::MIN_POSITIVE);
    let mut p = raw_step.log10().floor() as i32;
    let mut nice = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .find(|n| n * 10f64.powi(p) >= raw_step)
        .unwrap_or(10.0);
    if nice >= 10.0 {
        nice = 1.0;
        p += 1;
    }
    let step = nice * 10f64.powi(p);
    let decimals = usize::try_from(-p).unwrap_or(0);
    let (k_lo, k_hi) = ((lo / step).ceil() as i64, (hi / step).floor() as i64);
    // k · step from an integer k: positions exact to rounding, labels from the fixed decimals.
    let bold: Vec<f64> = (k_lo..=k_hi).map(|k| k as f64 * step).collect();
    let labels = bold
        .iter()
        .map(|&v| {
            let v = if v.abs() < step / 2.0 { 0.0 } else { v };
            format!("{v:.decimals$}").replace('-', "−")
        })
        .collect();
    Ticks {
        light: (k_lo * 5..=k_hi * 5)
            .map(|k| k as f64 * step / 5.0)
            .filter(|v| *v >= lo && *v <= hi)
            .collect(),
        bold,
        labels,
    }
}

/// A linear axis with the given ticks. plotters' own f64 axis cannot take them:
/// `with_key_points` on it loses the formatter the mesh needs (its `NoDefaultFormatting`).
pub(super) struct LinearAxis {
    pub(super) inner: RangedCoordf64,
    pub(super) ticks: Ticks,
}

impl Ranged for LinearAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.ticks.light.clone()
        } else {
            self.ticks.bold.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
}

#[cfg(test)]
mod tests {
    use super::scientific;

    #[test]
    fn scientific_writes_powers_of_ten_alone_and_other_mantissas_with_them() {
        assert_eq!(scientific(1e-4, 1), "10⁻⁴");
        assert_eq!(scientific(-1e3, 1), "−10³");
        assert_eq!(scientific(1.92e-7, 3), "1.92×10⁻⁷");
        assert_eq!(scientific(1e-4, 3), "1.00×10⁻⁴");
        assert_eq!(scientific(2.5, 2), "2.5");
    }
}
