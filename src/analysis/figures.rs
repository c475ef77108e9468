//! The paper's figures from an [`AnalysisReport`], as SVG (plotters) and PNG (the same SVG
//! rasterised by resvg with the system's fonts):
//!
//! | file | like the paper's | shows |
//! |---|---|---|
//! | `fig4-left` | Fig. 4 left | porosity ε against σ (the raw axis: sizes apart) |
//! | `fig4-right` | Fig. 4 right | ε against F_C/(σ r^(d−1)) (the rescaled axis; without F_C, 1/(σ r^(d−1)) in 1/N) |
//! | `fig5-left` | Fig. 5 left | void ratio E against σ: the loading branch and its smooth |
//! | `fig5-right` | Fig. 5 right | r·(−dE/dσ) against σ with the 95 % band, and the fitted relation |
//!
//! **Why resvg for PNG.** plotters' bitmap backend draws text only with its `ab_glyph` or
//! `ttf` feature, and either one replaces the text layout of every plotters figure in the
//! build (the DEM sweep's SVG included) by one that needs a registered font. Rasterising the
//! SVG instead keeps one drawing for both formats. No font is bundled or downloaded: the
//! system's are loaded at run time (Debian: `fonts-dejavu-core`), and with none the PNG fails
//! with a message saying so (the SVGs are still written).
//!
//! **Text a physicist reads.** Log axes are labelled 10³, 2×10³ (no `1e3`), linear ones with
//! the decimals their step needs; the legend sits below the plotting area, so it never covers
//! a curve, and the figure widens rather than clip a long entry; verdicts are in words.

use std::path::{Path, PathBuf};

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::error::AnalysisError;
use super::{AnalysisReport, CollapseScore, PressureScale, Verdict};

/// The chart's size without its legend (px); the legend goes below it and the figure grows.
const SIZE: (u32, u32) = (760, 560);

/// Text sizes in plotters' unit (the SVG's px are these / 1.24).
const TITLE_FONT: f64 = 18.0;
const AXIS_FONT: f64 = 15.0;
const TICK_FONT: f64 = 14.0;
const LEGEND_FONT: f64 = 14.0;

/// Legend geometry (px): a row per entry, the marker's width, the gap between columns.
const LEGEND_ROW_PX: i32 = 20;
const LEGEND_MARKER_PX: i32 = 26;
const LEGEND_GAP_PX: i32 = 24;
const LEGEND_PAD_PX: i32 = 8;

/// The radius of a data point (px); the legend's markers use another, so the two can be told
/// apart in the SVG.
const POINT_RADIUS_PX: i32 = 2;
const LEGEND_POINT_RADIUS_PX: i32 = 3;

/// The families tried, in order, for the figures' sans-serif text.
const SANS_FAMILIES: [&str; 4] = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans"];

fn figure_err(name: &str, e: impl std::fmt::Display) -> AnalysisError {
    AnalysisError::Figure {
        name: name.to_string(),
        message: e.to_string(),
    }
}

/// A log-axis range with a little margin, for positive values.
fn log_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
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

fn lin_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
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
fn superscript(n: i32) -> String {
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

/// m × 10ⁿ with `digits` significant digits ("1.92×10⁻⁷"), for the numbers in legends.
fn scientific(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return "n/a".to_string();
    }
    let text = format!("{:.*e}", digits.saturating_sub(1), v);
    let (mantissa, exponent) = text.split_once('e').unwrap_or((&text, "0"));
    let mantissa = mantissa.replace('-', "−");
    match exponent.parse::<i32>().unwrap_or(0) {
        0 => mantissa,
        n => format!("{mantissa}×10{}", superscript(n)),
    }
}

/// One axis's ticks: the labelled values (`bold`), the lighter grid lines (`light`), and the
/// text at each bold value. Computed here rather than by plotters so every label is known
/// before drawing (plotters' log axis repeats a decade and labels nothing below one decade).
#[derive(Debug, Clone, PartialEq)]
struct Ticks {
    bold: Vec<f64>,
    light: Vec<f64>,
    labels: Vec<String>,
}

impl Ticks {
    /// The label of a bold value (plotters hands back exactly the values it was given).
    fn label_at(&self, v: f64) -> String {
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
fn log_ticks(lo: f64, hi: f64) -> Ticks {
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
fn lin_ticks(lo: f64, hi: f64) -> Ticks {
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
struct LinearAxis {
    inner: RangedCoordf64,
    ticks: Ticks,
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

/// One series of points or a line, in a chart with a log x axis.
struct Series {
    label: String,
    points: Vec<(f64, f64)>,
    line: bool,
    color: RGBColor,
}

fn color(k: usize) -> RGBColor {
    let c = Palette99::pick(k).to_rgba();
    RGBColor(c.0, c.1, c.2)
}

/// A pixel rectangle: x from `x0` to `x1`, y from `y0` (top) to `y1`, ends included.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PixelRect {
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
}

#[cfg_attr(not(test), allow(dead_code))] // used by the placement tests
impl PixelRect {
    fn contains(&self, (x, y): (i32, i32)) -> bool {
        (self.x0..=self.x1).contains(&x) && (self.y0..=self.y1).contains(&y)
    }

    fn overlaps(&self, o: &PixelRect) -> bool {
        self.x0 <= o.x1 && o.x0 <= self.x1 && self.y0 <= o.y1 && o.y0 <= self.y1
    }
}

/// Where a figure's parts are, in pixels: what the legend's placement is checked against.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(not(test), allow(dead_code))] // read by the placement tests
struct Layout {
    size_px: (u32, u32),
    /// The plotting area: every data mark lies in it (the ranges cover all points; the bands
    /// are cut at them).
    plot: PixelRect,
    /// The legend, below the chart: outside the plotting area, so it can cover no data.
    legend: PixelRect,
}

/// A generous estimate of a text's width (px) at `font` (plotters' unit): DejaVu Sans
/// averages under 0.6 em a glyph in such text (digits 0.64, lower case about 0.56, spaces
/// 0.32). Over-estimating only widens a column or the figure; the column gap and the margin
/// take what an under-estimate leaves over.
fn text_px(text: &str, font: f64) -> i32 {
    let em_px = font / 1.24;
    (text.chars().count() as f64 * 0.62 * em_px).ceil() as i32
}

/// The legend's grid below the chart: equal columns as wide as the longest entry, as many
/// as fit, filled row by row (so a curve and its smooth share a row), the figure widened
/// when one entry is longer than the chart is wide (never clipped).
struct LegendGrid {
    columns: usize,
    column_px: i32,
    height_px: i32,
    width_px: u32,
}

fn legend_grid(series: &[Series], left_px: i32) -> LegendGrid {
    let longest = series
        .iter()
        .map(|s| text_px(&s.label, LEGEND_FONT))
        .max()
        .unwrap_or(0);
    let column_px = LEGEND_MARKER_PX + longest + LEGEND_GAP_PX;
    let width_px = SIZE.0.max((left_px + column_px + LEGEND_PAD_PX) as u32);
    let usable = width_px as i32 - left_px - LEGEND_PAD_PX;
    let columns = usize::try_from(usable / column_px)
        .unwrap_or(1)
        .clamp(1, series.len().max(1));
    let rows = series.len().div_ceil(columns) as i32;
    LegendGrid {
        columns,
        column_px,
        height_px: rows * LEGEND_ROW_PX + 2 * LEGEND_PAD_PX,
        width_px,
    }
}

/// One chart: SVG text and where its parts went.
struct Chart {
    svg: String,
    #[cfg_attr(not(test), allow(dead_code))] // read by the placement tests
    layout: Layout,
}

fn chart_svg(
    name: &str,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    bands: &[(RGBColor, Vec<(f64, f64)>)],
    log_y: bool,
) -> Result<Chart, AnalysisError> {
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let (x0, x1) = log_range(xs).ok_or_else(|| figure_err(name, "no positive abscissa to plot"))?;
    let ys = series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let (y0, y1) = if log_y { log_range(ys) } else { lin_range(ys) }
        .ok_or_else(|| figure_err(name, "no value to plot"))?;
    let x_ticks = log_ticks(x0, x1);
    let y_ticks = if log_y {
        log_ticks(y0, y1)
    } else {
        lin_ticks(y0, y1)
    };
    const MARGIN_PX: i32 = 12;
    const Y_LABEL_AREA_PX: i32 = 84;
    let legend_left_px = MARGIN_PX + Y_LABEL_AREA_PX;
    let grid = legend_grid(series, legend_left_px);
    // Wide enough for the title too: a long verdict must not run off the edge.
    let title_px = (text_px(title, TITLE_FONT) + 2 * MARGIN_PX) as u32;
    let size_px = (grid.width_px.max(title_px), SIZE.1 + grid.height_px as u32);
    let mut svg = String::new();
    let plot;
    {
        let root = SVGBackend::with_string(&mut svg, size_px).into_drawing_area();
        root.fill(&WHITE).map_err(|e| figure_err(name, e))?;
        let (upper, _) = root.split_vertically(SIZE.1);
        let mut builder = ChartBuilder::on(&upper);
        builder
            .caption(title, ("sans-serif", TITLE_FONT))
            .margin(MARGIN_PX)
            .x_label_area_size(52)
            .y_label_area_size(Y_LABEL_AREA_PX);
        macro_rules! draw {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart
                    .configure_mesh()
                    .x_desc(x_label)
                    .y_desc(y_label)
                    .label_style(("sans-serif", TICK_FONT))
                    .axis_desc_style(("sans-serif", AXIS_FONT))
                    .x_label_formatter(&|v| x_ticks.label_at(*v))
                    .y_label_formatter(&|v| y_ticks.label_at(*v))
                    .draw()
                    .map_err(|e| figure_err(name, e))?;
                for (c, polygon) in bands {
                    // Cut at the axes: plotters does not clip, and a band that widened the
                    // range would squeeze the curves.
                    let inside = polygon.iter().map(|&(x, y)| (x, y.clamp(y0, y1)));
                    chart
                        .draw_series(std::iter::once(Polygon::new(
                            inside.collect::<Vec<_>>(),
                            c.mix(0.18).filled(),
                        )))
                        .map_err(|e| figure_err(name, e))?;
                }
                for s in series {
                    let style = s.color.stroke_width(2);
                    if s.line {
                        chart
                            .draw_series(LineSeries::new(s.points.iter().copied(), style))
                            .map_err(|e| figure_err(name, e))?;
                    } else {
                        let c = s.color;
                        chart
                            .draw_series(
                                s.points
                                    .iter()
                                    .map(|&p| Circle::new(p, POINT_RADIUS_PX, c.filled())),
                            )
                            .map_err(|e| figure_err(name, e))?;
                    }
                }
                let (xr, yr) = chart.plotting_area().get_pixel_range();
                PixelRect {
                    x0: xr.start,
                    y0: yr.start,
                    x1: xr.end - 1,
                    y1: yr.end - 1,
                }
            }};
        }
        let x_axis = (x0..x1)
            .log_scale()
            .with_key_points(x_ticks.bold.clone())
            .with_light_points(x_ticks.light.clone());
        plot = if log_y {
            draw!(
                builder
                    .build_cartesian_2d(
                        x_axis,
                        (y0..y1)
                            .log_scale()
                            .with_key_points(y_ticks.bold.clone())
                            .with_light_points(y_ticks.light.clone())
                    )
                    .map_err(|e| figure_err(name, e))?
            )
        } else {
            draw!(
                builder
                    .build_cartesian_2d(
                        x_axis,
                        LinearAxis {
                            inner: (y0..y1).into(),
                            ticks: y_ticks.clone(),
                        }
                    )
                    .map_err(|e| figure_err(name, e))?
            )
        };
        // The legend is drawn by hand below the chart (plotters' own box sits inside the
        // plotting area, over the curves).
        let top = SIZE.1 as i32 + LEGEND_PAD_PX;
        let font = ("sans-serif", LEGEND_FONT)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Left, VPos::Center));
        for (k, s) in series.iter().enumerate() {
            let x = legend_left_px + (k % grid.columns) as i32 * grid.column_px;
            let y = top + (k / grid.columns) as i32 * LEGEND_ROW_PX + LEGEND_ROW_PX / 2;
            if s.line {
                root.draw(&PathElement::new(
                    vec![(x, y), (x + 18, y)],
                    s.color.stroke_width(2),
                ))
            } else {
                root.draw(&Circle::new(
                    (x + 9, y),
                    LEGEND_POINT_RADIUS_PX,
                    s.color.filled(),
                ))
            }
            .map_err(|e| figure_err(name, e))?;
            root.draw(&Text::new(
                s.label.clone(),
                (x + LEGEND_MARKER_PX, y),
                font.clone(),
            ))
            .map_err(|e| figure_err(name, e))?;
        }
        root.present().map_err(|e| figure_err(name, e))?;
    }
    let columns_used = grid.columns.min(series.len()) as i32;
    let legend = PixelRect {
        x0: legend_left_px,
        y0: SIZE.1 as i32,
        x1: legend_left_px + columns_used * grid.column_px - LEGEND_GAP_PX,
        y1: SIZE.1 as i32 + grid.height_px - 1,
    };
    Ok(Chart {
        svg,
        layout: Layout {
            size_px,
            plot,
            legend,
        },
    })
}

/// The collapse verdict for a title, in words with the comparison it rests on (" — not
/// collapsed (score 0.430 ≥ 0.10)"), not the enum's Debug name.
fn collapse_words(c: &CollapseScore) -> String {
    let because = match c.verdict {
        // Noise alone reaches the threshold: that, not the score, decides.
        Verdict::Inconclusive => format!(
            "noise floor {:.3} ≥ {:.2}, score {:.3}",
            c.noise_floor, c.threshold, c.score
        ),
        Verdict::Collapsed => format!("score {:.3} < {:.2}", c.score, c.threshold),
        Verdict::NotCollapsed => format!("score {:.3} ≥ {:.2}", c.score, c.threshold),
    };
    format!(" — {} ({because})", c.verdict.words())
}

/// The four figures as SVG text, by file stem.
pub fn figures_svg(report: &AnalysisReport) -> Result<Vec<(&'static str, String)>, AnalysisError> {
    Ok(figures(report)?
        .into_iter()
        .map(|(stem, chart)| (stem, chart.svg))
        .collect())
}

/// The four charts, by file stem.
fn figures(report: &AnalysisReport) -> Result<Vec<(&'static str, Chart)>, AnalysisError> {
    let d = report.options.dimension;
    let mut fig4_left = Vec::new();
    let mut fig4_right = Vec::new();
    let mut fig5_left = Vec::new();
    let mut fig5_right = Vec::new();
    let mut bands = Vec::new();
    let with_force = report.curves.iter().all(|c| c.cohesion_force_n.is_some());
    for (k, c) in report.curves.iter().enumerate() {
        let col = color(k);
        let label = match &c.preparation {
            Some(p) => format!("{} ({p})", c.label),
            None => c.label.clone(),
        };
        fig4_left.push(Series {
            label: label.clone(),
            points: c
                .loading
                .iter()
                .map(|p| (p.stress_pa, p.porosity))
                .collect(),
            line: false,
            color: col,
        });
        if let Some(r) = c.radius_m {
            let f = if with_force {
                c.cohesion_force_n.unwrap_or(1.0)
            } else {
                1.0
            };
            let scale = f / r.powi(i32::from(d) - 1);
            fig4_right.push(Series {
                label: label.clone(),
                points: c
                    .loading
                    .iter()
                    .map(|p| (scale / p.stress_pa, p.porosity))
                    .collect(),
                line: false,
                color: col,
            });
        }
        fig5_left.push(Series {
            label: label.clone(),
            points: c
                .loading
                .iter()
                .map(|p| (p.stress_pa, p.void_ratio))
                .collect(),
            line: false,
            color: col,
        });
        fig5_left.push(Series {
            label: format!("{} smoothed", c.label),
            points: c
                .derivative
                .iter()
                .map(|p| (p.stress_pa, p.void_ratio))
                .collect(),
            line: true,
            color: col,
        });
        let positive: Vec<_> = c
            .derivative
            .iter()
            .filter(|p| p.scaled_compressibility > 0.0)
            .collect();
        fig5_right.push(Series {
            label: label.clone(),
            points: positive
                .iter()
                .map(|p| (p.scaled_stress, p.scaled_compressibility))
                .collect(),
            line: true,
            color: col,
        });
        // The 95 % band, clipped at a tenth of the value so the log axis can show it.
        let mut polygon: Vec<(f64, f64)> = positive
            .iter()
            .map(|p| {
                (
                    p.scaled_stress,
                    p.scaled_compressibility + 1.96 * p.scaled_compressibility_se,
                )
            })
            .collect();
        polygon.extend(positive.iter().rev().map(|p| {
            let low = p.scaled_compressibility - 1.96 * p.scaled_compressibility_se;
            (p.scaled_stress, low.max(0.1 * p.scaled_compressibility))
        }));
        if !polygon.is_empty() {
            bands.push((col, polygon));
        }
    }
    if let (Some(fit), Some(first)) = (&report.fit, report.curves.first()) {
        let points: Vec<(f64, f64)> = first
            .derivative
            .iter()
            .filter_map(|p| {
                p.fitted_scaled_compressibility
                    .map(|y| (p.scaled_stress, y))
            })
            .collect();
        let a = fit
            .exponent
            .map(|e| format!(", a = {:.2}", e.value))
            .unwrap_or_default();
        fig5_right.push(Series {
            label: format!(
                "fit ({}): λ = {} m, σₗ = {} Pa{a}",
                fit.family.key(),
                scientific(fit.lambda_m.value, 3),
                scientific(fit.sigma_l_pa.value, 3)
            ),
            points,
            line: true,
            color: BLACK,
        });
    }
    let axis = report.options.axis.key();
    // r^(d−1) as written: r² in 3D, r in 2D (not r¹).
    let r_power = match i32::from(d) - 1 {
        1 => "r".to_string(),
        n => format!("r{}", superscript(n)),
    };
    // The rescaled abscissa and ordinate: σ/σ*, σ/σ₀ and −σ₀·dE/dσ are dimensionless, so
    // they carry no unit; σ* is printed, as the axis cannot be read without it.
    let (x5, y5) = match report.options.pressure_scale {
        PressureScale::None => (format!("σ{axis} (Pa)"), "r · (−dE/dσ) (m/Pa)"),
        PressureScale::Fixed { stress_pa } => (
            format!("σ{axis}/σ* (σ* = {} Pa)", scientific(stress_pa, 3)),
            "r · (−dE/dσ) (m/Pa)",
        ),
        PressureScale::Sigma0 => (format!("σ{axis}/σ₀ (σ₀ = Fc/{r_power})"), "−σ₀ · dE/dσ"),
    };
    let x4 = if with_force {
        format!("Fc/(σ{axis} {r_power})")
    } else {
        format!("1/(σ{axis} {r_power}) (1/N; cohesion force Fc not given)")
    };
    let score = report
        .collapse
        .as_ref()
        .map(collapse_words)
        .unwrap_or_default();
    let mut out = vec![
        (
            "fig4-left",
            chart_svg(
                "fig4-left",
                "Porosity against pressure",
                &format!("σ{axis} (Pa)"),
                "porosity ε",
                &fig4_left,
                &[],
                false,
            )?,
        ),
        (
            "fig5-left",
            chart_svg(
                "fig5-left",
                "Void ratio against pressure",
                &format!("σ{axis} (Pa)"),
                "void ratio E",
                &fig5_left,
                &[],
                false,
            )?,
        ),
        (
            "fig5-right",
            chart_svg(
                "fig5-right",
                &format!("Differentiated and rescaled{score}"),
                &x5,
                y5,
                &fig5_right,
                &bands,
                true,
            )?,
        ),
    ];
    if !fig4_right.is_empty() {
        out.insert(
            1,
            (
                "fig4-right",
                chart_svg(
                    "fig4-right",
                    "Porosity against cohesion/pressure",
                    &x4,
                    "porosity ε",
                    &fig4_right,
                    &[],
                    false,
                )?,
            ),
        );
    }
    Ok(out)
}

/// Rasterises SVG figures with the system's fonts (loaded once per renderer).
#[derive(Debug)]
pub struct PngRenderer {
    options: resvg::usvg::Options<'static>,
}

impl PngRenderer {
    /// Loads the system fonts; fails when there is none to draw text with.
    pub fn new() -> Result<Self, AnalysisError> {
        let mut options = resvg::usvg::Options::default();
        let db = options.fontdb_mut();
        db.load_system_fonts();
        let families: Vec<String> = db
            .faces()
            .flat_map(|f| f.families.iter().map(|(name, _)| name.clone()))
            .collect();
        let family = SANS_FAMILIES
            .iter()
            .find(|want| families.iter().any(|f| f == *want))
            .map(|f| f.to_string())
            .or_else(|| families.first().cloned())
            .ok_or_else(|| {
                figure_err(
                    "png",
                    "no system font found to draw the text of the PNG figures; install one \
                     (Debian: apt-get install fonts-dejavu-core) or use the SVG figures",
                )
            })?;
        db.set_sans_serif_family(family.clone());
        options.font_family = family;
        Ok(PngRenderer { options })
    }

    /// The PNG of an SVG document.
    pub fn render(&self, name: &str, svg: &str) -> Result<Vec<u8>, AnalysisError> {
        let tree =
            resvg::usvg::Tree::from_str(svg, &self.options).map_err(|e| figure_err(name, e))?;
        let size = tree.size().to_int_size();
        let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
            .ok_or_else(|| figure_err(name, "empty figure"))?;
        pixmap.fill(resvg::tiny_skia::Color::WHITE);
        resvg::render(
            &tree,
            resvg::tiny_skia::Transform::identity(),
            &mut pixmap.as_mut(),
        );
        pixmap.encode_png().map_err(|e| figure_err(name, e))
    }
}

/// Writes every figure as `<stem>.svg` and `<stem>.png` into `dir`; returns the paths.
/// The SVGs are written first, so a missing font costs only the PNGs.
pub fn write_figures(report: &AnalysisReport, dir: &Path) -> Result<Vec<PathBuf>, AnalysisError> {
    std::fs::create_dir_all(dir).map_err(|e| figure_err(&dir.display().to_string(), e))?;
    let figures = figures_svg(report)?;
    let mut written = Vec::new();
    for (stem, svg) in &figures {
        let path = dir.join(format!("{stem}.svg"));
        std::fs::write(&path, svg).map_err(|e| figure_err(&path.display().to_string(), e))?;
        written.push(path);
    }
    let renderer = PngRenderer::new()?;
    for (stem, svg) in &figures {
        let png = renderer.render(stem, svg)?;
        let path = dir.join(format!("{stem}.png"));
        std::fs::write(&path, png).map_err(|e| figure_err(&path.display().to_string(), e))?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::synthetic::{Powder, synthetic_curve};
    use crate::analysis::{AnalysisOptions, analyze_curves};

    #[test]
    fn figures_are_written_as_svg_and_png() {
        let curves = vec![
            synthetic_curve(&Powder::default(), 1, "r").unwrap(),
            synthetic_curve(
                &Powder {
                    radius_m: 2e-6,
                    ..Powder::default()
                },
                2,
                "2r",
            )
            .unwrap(),
        ];
        let report = analyze_curves(curves, &AnalysisOptions::default()).unwrap();
        let dir = crate::store::synthetic::ScratchDir::new("figures").unwrap();
        let written = write_figures(&report, dir.path()).unwrap();
        assert_eq!(written.len(), 8, "{written:?}");
        let svg = std::fs::read_to_string(dir.path().join("fig5-right.svg")).unwrap();
        assert!(
            svg.contains("fit (inverse)"),
            "the fitted relation is in the legend"
        );
        let png = std::fs::read(dir.path().join("fig5-right.png")).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert!(
            png.len() > 10_000,
            "a PNG with content, {} bytes",
            png.len()
        );
    }

    /// Reports over the cases the figures must handle: two sizes over three decades with
    /// long legend entries; a range under a decade (plotters labelled nothing there); σ/σ*
    /// with a known F_C; a history that keeps the curves apart.
    fn reports() -> Vec<AnalysisReport> {
        let powder = Powder::default();
        let twice = Powder {
            radius_m: 2e-6,
            ..powder
        };
        let mut long = synthetic_curve(&powder, 1, "run 12").unwrap();
        long.preparation = Some("precompacted in z by 50000 Pa".into());
        let mut apart = synthetic_curve(
            &Powder {
                history: Some(crate::analysis::synthetic::History {
                    offset: 0.05,
                    constant_above_pa: 2e4,
                    excess: 0.01,
                }),
                ..twice
            },
            2,
            "run 13",
        )
        .unwrap();
        apart.preparation = Some("not precompacted".into());
        let short = |p: Powder| Powder {
            min_stress_pa: 2e4,
            max_stress_pa: 9e4,
            points: 120,
            ..p
        };
        let defaults = AnalysisOptions::default();
        vec![
            analyze_curves(vec![long, apart], &defaults).unwrap(),
            analyze_curves(
                vec![
                    synthetic_curve(&short(powder), 3, "short r").unwrap(),
                    synthetic_curve(&short(twice), 4, "short 2r").unwrap(),
                ],
                &defaults,
            )
            .unwrap(),
            analyze_curves(
                vec![
                    synthetic_curve(&powder, 5, "r").unwrap(),
                    synthetic_curve(&twice, 6, "2r").unwrap(),
                ],
                &AnalysisOptions {
                    pressure_scale: PressureScale::Fixed { stress_pa: 2e4 },
                    cohesion_force_n: Some(1e-7),
                    ..AnalysisOptions::default()
                },
            )
            .unwrap(),
        ]
    }

    /// A `<text>` of plotters' SVG: where, how anchored, whether turned, what it says.
    #[derive(Debug)]
    struct SvgText {
        x: i32,
        y: i32,
        anchor: String,
        rotated: bool,
        text: String,
    }

    fn attribute<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
        // `tag` is what follows the element's name: its first attribute has no space before.
        let key = format!("{name}=\"");
        let at = if tag.starts_with(&key) {
            0
        } else {
            tag.find(&format!(" {key}"))? + 1
        };
        tag[at + key.len()..].split('"').next()
    }

    fn number(tag: &str, name: &str) -> i32 {
        attribute(tag, name)
            .unwrap()
            .parse::<f64>()
            .unwrap()
            .round() as i32
    }

    fn svg_texts(svg: &str) -> Vec<SvgText> {
        svg.split("<text ")
            .skip(1)
            .map(|rest| {
                let (tag, body) = rest.split_once('>').unwrap();
                SvgText {
                    x: number(tag, "x"),
                    y: number(tag, "y"),
                    anchor: attribute(tag, "text-anchor").unwrap().to_string(),
                    rotated: tag.contains("rotate("),
                    text: body.split("</text>").next().unwrap().trim().to_string(),
                }
            })
            .collect()
    }

    /// The tick labels of each axis, in drawing order: the y axis's are right-aligned; the
    /// x axis's are the centred, unturned texts that share one baseline.
    fn tick_labels(svg: &str) -> (Vec<String>, Vec<String>) {
        let texts = svg_texts(svg);
        let centred: Vec<_> = texts
            .iter()
            .filter(|t| t.anchor == "middle" && !t.rotated)
            .collect();
        let x = centred
            .iter()
            .filter(|t| centred.iter().filter(|u| u.y == t.y).count() > 1)
            .map(|t| t.text.clone())
            .collect();
        let y = texts
            .iter()
            .filter(|t| t.anchor == "end")
            .map(|t| t.text.clone())
            .collect();
        (x, y)
    }

    /// "1e3", "2.5e-2": a digit, an `e`, an optional sign, a digit.
    fn has_e_notation(text: &str) -> bool {
        let c: Vec<char> = text.chars().collect();
        (1..c.len()).any(|i| {
            let digit_after = |j: usize| c.get(j).is_some_and(|d| d.is_ascii_digit());
            c[i] == 'e'
                && c[i - 1].is_ascii_digit()
                && (digit_after(i + 1)
                    || (matches!(c.get(i + 1), Some('-' | '+')) && digit_after(i + 2)))
        })
    }

    /// "10³", "2×10⁻¹²", "1.5×10⁴": what a log axis may print.
    fn is_power_of_ten(label: &str) -> bool {
        let sup = |s: &str| !s.is_empty() && s.chars().all(|c| "⁻⁰¹²³⁴⁵⁶⁷⁸⁹".contains(c));
        match label.split_once("10") {
            Some(("", e)) => sup(e),
            Some((m, e)) => {
                let mantissa = |m: &str| {
                    let (units, tenths) = m.split_once('.').unwrap_or((m, "0"));
                    [units, tenths]
                        .iter()
                        .all(|d| d.len() == 1 && d.chars().all(|c| c.is_ascii_digit()))
                };
                m.strip_suffix('×').is_some_and(mantissa) && sup(e)
            }
            None => false,
        }
    }

    fn assert_no_repeats(labels: &[String], what: &str) {
        for pair in labels.windows(2) {
            assert_ne!(
                pair[0], pair[1],
                "{what}: two neighbouring ticks read the same"
            );
        }
    }

    #[test]
    fn tick_labels_are_powers_of_ten_on_log_axes_and_plain_numbers_on_linear_ones() {
        for report in reports() {
            for (stem, chart) in figures(&report).unwrap() {
                for t in svg_texts(&chart.svg) {
                    assert!(!has_e_notation(&t.text), "{stem}: {:?}", t.text);
                }
                let (x, y) = tick_labels(&chart.svg);
                assert!(x.len() >= 2, "{stem}: x ticks {x:?}");
                assert!(y.len() >= 2, "{stem}: y ticks {y:?}");
                assert!(x.iter().all(|l| is_power_of_ten(l)), "{stem}: {x:?}");
                assert!(
                    x.iter().any(|l| l.starts_with("10")),
                    "{stem}: a decade {x:?}"
                );
                if stem == "fig5-right" {
                    assert!(y.iter().all(|l| is_power_of_ten(l)), "{stem}: {y:?}");
                } else {
                    for l in &y {
                        // Plain numbers with the step's decimals: "0.64", never "0.6400000001".
                        assert!(l.parse::<f64>().is_ok() && l.len() <= 5, "{stem}: {l:?}");
                    }
                }
                assert_no_repeats(&x, stem);
                assert_no_repeats(&y, stem);
            }
        }
    }

    #[test]
    fn ticks_over_any_range_are_distinct_and_exactly_printed() {
        assert_eq!(log_ticks(0.9e3, 1.1e6).labels, ["10³", "10⁴", "10⁵", "10⁶"]);
        assert_eq!(log_ticks(0.9e-12, 2e-11).labels[0], "10⁻¹²");
        assert_eq!(
            log_ticks(1.5e4, 3e5).labels,
            ["2×10⁴", "5×10⁴", "10⁵", "2×10⁵"]
        );
        assert_eq!(log_ticks(1.5e4, 4.5e4).labels, ["2×10⁴", "3×10⁴", "4×10⁴"]);
        assert_eq!(lin_ticks(0.1, 0.45).labels[..3], ["0.10", "0.15", "0.20"]);
        assert_eq!(lin_ticks(-0.25, 0.05).labels[4..6], ["−0.05", "0.00"]);
        for k in 0..200 {
            let lo = 10f64.powf(-14.0 + 0.1 * f64::from(k));
            // log_range pads by 1.15 each way: no axis spans less than 1.32.
            for span in [1.32, 1.9, 3.0, 12.0, 1e3, 1e12] {
                let t = log_ticks(lo, lo * span);
                assert!(t.labels.len() >= 2, "{lo:e}×{span}: {:?}", t.labels);
                assert!(
                    t.labels.iter().all(|l| is_power_of_ten(l)),
                    "{:?}",
                    t.labels
                );
                assert_no_repeats(&t.labels, "log");
                assert!(t.bold.iter().all(|v| (lo..=lo * span).contains(v)));
            }
            let lo = -5.0 + 0.0731 * f64::from(k);
            for span in [1e-3, 0.0123, 0.3, 1.0, 7.7] {
                let t = lin_ticks(lo, lo + span);
                assert!(t.labels.len() >= 4, "{lo}+{span}: {:?}", t.labels);
                assert_no_repeats(&t.labels, "linear");
                for (v, l) in t.bold.iter().zip(&t.labels) {
                    let read: f64 = l.replace('−', "-").parse().unwrap();
                    assert!((read - v).abs() < 1e-9, "{v} printed {l}");
                    assert!(l.chars().count() <= 8, "{l}");
                }
            }
        }
    }

    #[test]
    fn figure_text_has_words_not_enum_names() {
        const DEBUG_NAMES: [&str; 9] = [
            "NotCollapsed",
            "Collapsed",
            "Inconclusive",
            "Inverse",
            "Rational",
            "Exponential",
            "Sigma0",
            "Fixed",
            "Some(",
        ];
        for report in reports() {
            for (stem, svg) in figures_svg(&report).unwrap() {
                for t in svg_texts(&svg) {
                    for name in DEBUG_NAMES {
                        assert!(!t.text.contains(name), "{stem}: {:?}", t.text);
                    }
                }
            }
        }
        let score = |verdict| CollapseScore {
            score: 0.04,
            threshold: 0.1,
            noise_floor: 0.12,
            verdict,
            range: (1e3, 1e6),
            grid_points: 40,
            curves: 2,
        };
        assert_eq!(
            collapse_words(&score(Verdict::Collapsed)),
            " — collapsed (score 0.040 < 0.10)"
        );
        assert_eq!(
            collapse_words(&score(Verdict::NotCollapsed)),
            " — not collapsed (score 0.040 ≥ 0.10)"
        );
        assert_eq!(
            collapse_words(&score(Verdict::Inconclusive)),
            " — inconclusive (noise floor 0.120 ≥ 0.10, score 0.040)"
        );
    }

    #[test]
    fn legends_cover_no_data_and_are_not_clipped() {
        for report in reports() {
            for (stem, chart) in figures(&report).unwrap() {
                let Layout {
                    size_px,
                    plot,
                    legend,
                } = chart.layout;
                assert!(!plot.overlaps(&legend), "{stem}: {plot:?} {legend:?}");
                assert!(
                    legend.x1 < size_px.0 as i32 && legend.y1 < size_px.1 as i32,
                    "{stem}: the legend {legend:?} fits the figure {size_px:?}"
                );
                // Every data mark lies in the plotting area, so none is under the legend.
                let svg = &chart.svg;
                let mut points = 0;
                for tag in svg.split("<circle ").skip(1) {
                    let centre = (number(tag, "cx"), number(tag, "cy"));
                    if number(tag, "r") == POINT_RADIUS_PX {
                        points += 1;
                        assert!(plot.contains(centre), "{stem}: point {centre:?}");
                    } else {
                        assert!(legend.contains(centre), "{stem}: marker {centre:?}");
                    }
                }
                let vertices = |tag: &str| -> Vec<(i32, i32)> {
                    attribute(tag, "points")
                        .unwrap()
                        .split_whitespace()
                        .map(|p| {
                            let (x, y) = p.split_once(',').unwrap();
                            (x.parse().unwrap(), y.parse().unwrap())
                        })
                        .collect()
                };
                for tag in svg.split("<polygon ").skip(1) {
                    for v in vertices(tag) {
                        assert!(plot.contains(v), "{stem}: band vertex {v:?}");
                    }
                }
                // Curves are 2 px wide; a legend's line marker is too, but lies in the legend.
                for tag in svg.split("<polyline ").skip(1) {
                    if attribute(tag, "stroke-width") == Some("2") {
                        let v = vertices(tag);
                        assert!(
                            v.iter().all(|&p| plot.contains(p))
                                || v.iter().all(|&p| legend.contains(p)),
                            "{stem}: {v:?}"
                        );
                    }
                }
                if stem != "fig5-right" {
                    assert!(points > 0, "{stem}: the points were checked");
                }
                // Each entry's text in the legend, and within the figure by the estimate the
                // layout was made with; the title too.
                let texts = svg_texts(svg);
                let entries: Vec<_> = texts.iter().filter(|t| t.anchor == "start").collect();
                assert!(!entries.is_empty(), "{stem}: a legend");
                for t in entries {
                    assert!(legend.contains((t.x, t.y)), "{stem}: {t:?} in {legend:?}");
                    let right = t.x + text_px(&t.text, LEGEND_FONT);
                    assert!(right <= size_px.0 as i32, "{stem}: {t:?} clipped");
                }
                let title = &texts[0];
                let half = text_px(&title.text, TITLE_FONT) / 2;
                assert!(
                    title.x - half >= 0 && title.x + half <= size_px.0 as i32,
                    "{stem}: {title:?} clipped in {size_px:?}"
                );
            }
        }
    }
}
