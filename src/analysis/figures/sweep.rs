//! The DEM sweep's figure (`biax dem sweep`'s sweep.svg): porosity ε against
//! x = F_C/(σ r), one series per configuration and mode, drawn like the analysis figures
//! (log x axis labelled in powers of ten, the legend below the plotting area).

use super::chart::{Mark, Series, chart_svg, color};
use crate::analysis::error::AnalysisError;

/// One series of a sweep: its legend label and its points (x, ε), in any order.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepCurve {
    /// Legend label (the configuration, and the mode when both were run).
    pub label: String,
    /// Points (x = F_C/(σ r), porosity ε).
    pub points: Vec<(f64, f64)>,
}

/// The sweep's figure as SVG text: each series a line through its points, sorted by x.
pub fn sweep_svg(curves: &[SweepCurve], title: &str) -> Result<String, AnalysisError> {
    let series: Vec<Series> = curves
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let mut points = c.points.clone();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            Series {
                label: c.label.clone(),
                points,
                mark: Mark::LineAndPoints,
                color: color(k),
            }
        })
        .collect();
    let chart = chart_svg(
        "sweep",
        title,
        "Fc/(σ r)",
        "porosity ε",
        &series,
        &[],
        false,
    )?;
    Ok(chart.svg)
}
