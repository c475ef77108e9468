//! One chart of the figures: a log x axis, a log or linear y axis, points, lines and 95 % bands,
//! and the legend below the plotting area (so it covers no data), as SVG text.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::figure_err;
use super::ticks::{LinearAxis, Ticks, lin_range, lin_ticks, log_range, log_ticks};
use crate::analysis::error::AnalysisError;

/// The chart's size without its legend (px); the legend goes below it and the figure grows.
const SIZE: (u32, u32) = (760, 560);

/// Text sizes in plotters' unit (the SVG's px are these / 1.24).
pub(super) const TITLE_FONT: f64 = 18.0;
const AXIS_FONT: f64 = 15.0;
const TICK_FONT: f64 = 14.0;
pub(super) const LEGEND_FONT: f64 = 14.0;

/// Legend geometry (px): a row per entry, the marker's width, the gap between columns.
const LEGEND_ROW_PX: i32 = 20;
const LEGEND_MARKER_PX: i32 = 26;
const LEGEND_GAP_PX: i32 = 24;
const LEGEND_PAD_PX: i32 = 8;

/// The radius of a data point (px); the legend's markers use another, so the two can be told
/// apart in the SVG.
pub(super) const POINT_RADIUS_PX: i32 = 2;
const LEGEND_POINT_RADIUS_PX: i32 = 3;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Mark {
    /// A dot at each point.
    Points,
    /// A line through the points.
    Line,
    /// A line through the points and a dot at each (a few measured points, such as a DEM
    /// sweep's, joined to guide the eye).
    LineAndPoints,
    /// A thin dashed line through the points: a reference level, such as a sweep's as-built
    /// porosity.
    Dashed,
    /// An open circle around each point: points to read with care (a DEM run that never
    /// became static), drawn over the series they belong to.
    OpenPoints,
}

impl Mark {
    fn line(self) -> bool {
        matches!(self, Mark::Line | Mark::LineAndPoints)
    }

    fn points(self) -> bool {
        matches!(self, Mark::Points | Mark::LineAndPoints)
    }
}

/// The radius of an open circle (px): larger than a data dot, so the dot stays visible in it.
pub(super) const OPEN_POINT_RADIUS_PX: i32 = 5;

/// One series of points or a line, in a chart with a log x axis. A series with an empty
/// label has no legend entry (one entry can then explain several series).
pub(super) struct Series {
    pub(super) label: String,
    pub(super) points: Vec<(f64, f64)>,
    pub(super) mark: Mark,
    pub(super) color: RGBColor,
}

/// A 95 % band: its colour and its outline (the upper edge, then the lower one backwards).
pub(super) type Band = (RGBColor, Vec<(f64, f64)>);

/// The `k`-th colour of the figures' palette.
pub(super) fn color(k: usize) -> RGBColor {
    let c = Palette99::pick(k).to_rgba();
    RGBColor(c.0, c.1, c.2)
}

/// A pixel rectangle: x from `x0` to `x1`, y from `y0` (top) to `y1`, ends included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct PixelRect {
    pub(super) x0: i32,
    pub(super) y0: i32,
    pub(super) x1: i32,
    pub(super) y1: i32,
}

#[cfg_attr(not(test), allow(dead_code))] // used by the placement tests
impl PixelRect {
    pub(super) fn contains(&self, (x, y): (i32, i32)) -> bool {
        (self.x0..=self.x1).contains(&x) && (self.y0..=self.y1).contains(&y)
    }

    pub(super) fn overlaps(&self, o: &PixelRect) -> bool {
        self.x0 <= o.x1 && o.x0 <= self.x1 && self.y0 <= o.y1 && o.y0 <= self.y1
    }
}

/// Where a figure's parts are, in pixels: what the legend's placement is checked against.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(not(test), allow(dead_code))] // read by the placement tests
pub(super) struct Layout {
    pub(super) size_px: (u32, u32),
    /// The plotting area: every data mark lies in it (the ranges cover all points; the bands
    /// are cut at them).
    pub(super) plot: PixelRect,
    /// The legend, below the chart: outside the plotting area, so it can cover no data.
    pub(super) legend: PixelRect,
}

/// A generous estimate of a text's width (px) at `font` (plotters' unit): DejaVu Sans
/// averages under 0.6 em a glyph in such text (digits 0.64, lower case about 0.56, spaces
/// 0.32). Over-estimating only widens a column or the figure; the column gap and the margin
/// take what an under-estimate leaves over.
pub(super) fn text_px(text: &str, font: f64) -> i32 {
    let em_px = font / 1.24;
    (text.chars().count() as f64 * 0.62 * em_px).ceil() as i32
}

/// The legend's grid below the chart: equal columns as wide as the longest entry, as many
/// as fit, filled row by row (so a curve and its smooth share a row), the figure widened
/// when one entry is longer than the chart is wide (never clipped).
struct LegendGrid {
    /// Legend entries: the labelled series.
    entries: usize,
    columns: usize,
    column_px: i32,
    height_px: i32,
    width_px: u32,
}

fn legend_grid(series: &[Series], left_px: i32) -> LegendGrid {
    let entries = series.iter().filter(|s| !s.label.is_empty()).count();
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
        .clamp(1, entries.max(1));
    let rows = entries.div_ceil(columns) as i32;
    LegendGrid {
        entries,
        columns,
        column_px,
        height_px: rows * LEGEND_ROW_PX + 2 * LEGEND_PAD_PX,
        width_px,
    }
}

/// One chart: SVG text and where its parts went.
pub(super) struct Chart {
    pub(super) svg: String,
    #[cfg_attr(not(test), allow(dead_code))] // read by the placement tests
    pub(super) layout: Layout,
}

/// The ranges of both axes (covering every point) and their ticks.
struct Axes {
    x: (f64, f64),
    y: (f64, f64),
    x_ticks: Ticks,
    y_ticks: Ticks,
}

fn axes(name: &str, series: &[Series], log_y: bool) -> Result<Axes, AnalysisError> {
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let x = log_range(xs).ok_or_else(|| figure_err(name, "no positive abscissa to plot"))?;
    let ys = series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let y = if log_y { log_range(ys) } else { lin_range(ys) }
        .ok_or_else(|| figure_err(name, "no value to plot"))?;
    let y_ticks = if log_y {
        log_ticks(y.0, y.1)
    } else {
        lin_ticks(y.0, y.1)
    };
    Ok(Axes {
        x,
        y,
        x_ticks: log_ticks(x.0, x.1),
        y_ticks,
    })
}

/// Draws the legend by hand below the chart (plotters' own box sits inside the plotting
/// area, over the curves), from `left_px`, in `grid`'s columns.
fn draw_legend(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    name: &str,
    series: &[Series],
    grid: &LegendGrid,
    left_px: i32,
) -> Result<(), AnalysisError> {
    let top = SIZE.1 as i32 + LEGEND_PAD_PX;
    let font = ("sans-serif", LEGEND_FONT)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for (k, s) in series.iter().filter(|s| !s.label.is_empty()).enumerate() {
        let x = left_px + (k % grid.columns) as i32 * grid.column_px;
        let y = top + (k / grid.columns) as i32 * LEGEND_ROW_PX + LEGEND_ROW_PX / 2;
        if s.mark == Mark::Dashed {
            for x0 in [x, x + 8, x + 16] {
                root.draw(&PathElement::new(
                    vec![(x0, y), (x0 + 4, y)],
                    s.color.stroke_width(1),
                ))
                .map_err(|e| figure_err(name, e))?;
            }
        }
        if s.mark == Mark::OpenPoints {
            root.draw(&Circle::new(
                (x + 9, y),
                OPEN_POINT_RADIUS_PX,
                s.color.stroke_width(1),
            ))
            .map_err(|e| figure_err(name, e))?;
        }
        if s.mark.line() {
            root.draw(&PathElement::new(
                vec![(x, y), (x + 18, y)],
                s.color.stroke_width(2),
            ))
            .map_err(|e| figure_err(name, e))?;
        }
        if s.mark.points() {
            root.draw(&Circle::new(
                (x + 9, y),
                LEGEND_POINT_RADIUS_PX,
                s.color.filled(),
            ))
            .map_err(|e| figure_err(name, e))?;
        }
        root.draw(&Text::new(
            s.label.clone(),
            (x + LEGEND_MARKER_PX, y),
            font.clone(),
        ))
        .map_err(|e| figure_err(name, e))?;
    }
    Ok(())
}

/// One chart as SVG: `series` over `bands` (cut at the axes), a log x axis, a log y axis
/// if `log_y` (else linear), the legend below.
pub(super) fn chart_svg(
    name: &str,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    bands: &[Band],
    log_y: bool,
) -> Result<Chart, AnalysisError> {
    let labels = AxisLabels {
        x: x_label,
        y: y_label,
    };
    noted_chart_svg(name, title, labels, series, bands, log_y, &[])
}

/// The two axis descriptions of a chart.
pub(super) struct AxisLabels<'a> {
    pub(super) x: &'a str,
    pub(super) y: &'a str,
}

/// Height of one line of notes below the legend (px).
const NOTE_ROW_PX: i32 = 18;

/// The figure's size (px): the chart, the legend below it and the notes below that, wide
/// enough for the title and the longest note too (a long verdict must not run off the edge).
fn figure_size(
    title: &str,
    grid: &LegendGrid,
    notes: &[String],
    legend_left_px: i32,
    margin_px: i32,
) -> (u32, u32) {
    let title_px = (text_px(title, TITLE_FONT) + 2 * margin_px) as u32;
    let notes_px = notes
        .iter()
        .map(|n| (legend_left_px + text_px(n, LEGEND_FONT) + margin_px) as u32)
        .max()
        .unwrap_or(0);
    let notes_height_px = notes.len() as i32 * NOTE_ROW_PX;
    (
        grid.width_px.max(title_px).max(notes_px),
        SIZE.1 + (grid.height_px + notes_height_px) as u32,
    )
}

/// The notes, one line each, from `(left, top)` (px).
fn draw_notes(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    name: &str,
    notes: &[String],
    (left, top): (i32, i32),
) -> Result<(), AnalysisError> {
    let font = ("sans-serif", LEGEND_FONT)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for (k, note) in notes.iter().enumerate() {
        let y = top + k as i32 * NOTE_ROW_PX + NOTE_ROW_PX / 2;
        root.draw(&Text::new(note.clone(), (left, y), font.clone()))
            .map_err(|e| figure_err(name, e))?;
    }
    Ok(())
}

/// [`chart_svg`] with lines of notes below the legend: what the figure shows that its axes
/// and legend cannot say (the parameters of a simulation, which quantity exactly).
pub(super) fn noted_chart_svg(
    name: &str,
    title: &str,
    labels: AxisLabels<'_>,
    series: &[Series],
    bands: &[Band],
    log_y: bool,
    notes: &[String],
) -> Result<Chart, AnalysisError> {
    let (x_label, y_label) = (labels.x, labels.y);
    let Axes {
        x: (x0, x1),
        y: (y0, y1),
        x_ticks,
        y_ticks,
    } = axes(name, series, log_y)?;
    const MARGIN_PX: i32 = 12;
    const Y_LABEL_AREA_PX: i32 = 84;
    let legend_left_px = MARGIN_PX + Y_LABEL_AREA_PX;
    let grid = legend_grid(series, legend_left_px);
    let size_px = figure_size(title, &grid, notes, legend_left_px, MARGIN_PX);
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
        // A macro, not a function: the log and the linear y axis make two chart types.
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
                    let thin = s.color.stroke_width(1);
                    let pts = s.points.iter().copied();
                    if s.mark == Mark::Dashed {
                        let dashes = DashedLineSeries::new(pts.clone(), 4, 4, thin);
                        chart.draw_series(dashes).map_err(|e| figure_err(name, e))?;
                    }
                    if s.mark == Mark::OpenPoints {
                        let rings = pts.map(|p| Circle::new(p, OPEN_POINT_RADIUS_PX, thin));
                        chart.draw_series(rings).map_err(|e| figure_err(name, e))?;
                    }
                    if s.mark.line() {
                        chart
                            .draw_series(LineSeries::new(s.points.iter().copied(), style))
                            .map_err(|e| figure_err(name, e))?;
                    }
                    if s.mark.points() {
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
        draw_legend(&root, name, series, &grid, legend_left_px)?;
        let notes_top_px = SIZE.1 as i32 + grid.height_px;
        draw_notes(&root, name, notes, (legend_left_px, notes_top_px))?;
        root.present().map_err(|e| figure_err(name, e))?;
    }
    let columns_used = grid.columns.min(grid.entries) as i32;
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
