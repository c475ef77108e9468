//! The DEM sweep's figure (`biax dem sweep`'s sweep.svg): porosity ε against
//! x = F_C/(σ r), one series per configuration and mode, drawn like the analysis figures
//! (log x axis labelled in powers of ten, the legend below the plotting area). Each series
//! has its as-built porosity as a dashed line of its colour, points that never became static
//! are ringed, and the notes below the legend give the parameters and which porosity it is.

use super::chart::{AxisLabels, Mark, Series, color, noted_chart_svg};
use crate::analysis::error::AnalysisError;

/// One point of a sweep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepPoint {
    /// x = F_C/(σ r) (dimensionless).
    pub x: f64,
    /// Porosity ε after the compaction (dimensionless).
    pub porosity: f64,
    /// Whether the run met the static criteria (else it stopped at its step budget, and its
    /// ε is a snapshot of a packing still moving).
    pub reached_static: bool,
}

/// One series of a sweep: its legend label, its points in any order, and the porosity of its
/// configuration as built (before any load), measured the same way as the points.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepCurve {
    /// Legend label (the configuration, and the mode when both were run).
    pub label: String,
    /// The points.
    pub points: Vec<SweepPoint>,
    /// ε of the configuration as built, drawn as a dashed line; `None` draws none.
    pub as_built: Option<f64>,
}

/// What the figure says about itself: its title and the lines of notes below the legend
/// (parameters, which porosity).
#[derive(Debug, Clone, PartialEq)]
pub struct SweepCaption {
    /// The title.
    pub title: String,
    /// The x axis label: `Fc/(σ r)` in 2D, `Fc/(σ r²)` in 3D.
    pub x_label: String,
    /// One line each.
    pub notes: Vec<String>,
}

/// The neutral colour of the legend entries that explain marks of every series.
const KEY: plotters::style::RGBColor = plotters::style::RGBColor(60, 60, 60);

/// The sweep's figure as SVG text: each series a line through its points (sorted by x), its
/// as-built level dashed, its points that never became static ringed.
pub fn sweep_svg(curves: &[SweepCurve], caption: &SweepCaption) -> Result<String, AnalysisError> {
    let mut series = Vec::new();
    let x_span = |c: &SweepCurve| {
        let xs = c.points.iter().map(|p| p.x).filter(|x| *x > 0.0);
        let lo = xs.clone().fold(f64::INFINITY, f64::min);
        let hi = xs.fold(0.0, f64::max);
        (lo.is_finite() && hi > 0.0).then_some((lo, hi))
    };
    let mut any_as_built = false;
    let mut any_unsettled = false;
    for (k, c) in curves.iter().enumerate() {
        let mut points: Vec<(f64, f64)> = c.points.iter().map(|p| (p.x, p.porosity)).collect();
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        series.push(Series {
            label: c.label.clone(),
            points,
            mark: Mark::LineAndPoints,
            color: color(k),
        });
        if let (Some(e0), Some((lo, hi))) = (c.as_built, x_span(c)) {
            any_as_built = true;
            series.push(Series {
                label: String::new(),
                points: vec![(lo, e0), (hi, e0)],
                mark: Mark::Dashed,
                color: color(k),
            });
        }
        let unsettled: Vec<(f64, f64)> = c
            .points
            .iter()
            .filter(|p| !p.reached_static)
            .map(|p| (p.x, p.porosity))
            .collect();
        if !unsettled.is_empty() {
            any_unsettled = true;
            series.push(Series {
                label: String::new(),
                points: unsettled,
                mark: Mark::OpenPoints,
                color: color(k),
            });
        }
    }
    // One legend entry for each kind of mark, in neutral colour, after the configurations.
    if any_as_built {
        series.push(Series {
            label: "as built (before loading)".into(),
            points: Vec::new(),
            mark: Mark::Dashed,
            color: KEY,
        });
    }
    if any_unsettled {
        series.push(Series {
            label: "not static (step budget reached)".into(),
            points: Vec::new(),
            mark: Mark::OpenPoints,
            color: KEY,
        });
    }
    let labels = AxisLabels {
        x: &caption.x_label,
        y: "porosity ε",
    };
    let chart = noted_chart_svg(
        "sweep",
        &caption.title,
        labels,
        &series,
        &[],
        false,
        &caption.notes,
    )?;
    Ok(chart.svg)
}
