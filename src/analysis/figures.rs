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

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::error::AnalysisError;
use super::{AnalysisReport, PressureScale};

const SIZE: (u32, u32) = (760, 560);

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

fn chart_svg(
    name: &str,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    bands: &[(RGBColor, Vec<(f64, f64)>)],
    log_y: bool,
) -> Result<String, AnalysisError> {
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let (x0, x1) = log_range(xs).ok_or_else(|| figure_err(name, "no positive abscissa to plot"))?;
    let ys = series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let (y0, y1) = if log_y { log_range(ys) } else { lin_range(ys) }
        .ok_or_else(|| figure_err(name, "no value to plot"))?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| figure_err(name, e))?;
        let mut builder = ChartBuilder::on(&root);
        builder
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(78);
        macro_rules! draw {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart
                    .configure_mesh()
                    .x_desc(x_label)
                    .y_desc(y_label)
                    .x_label_formatter(&|v| format!("{v:.0e}"))
                    .y_label_formatter(&|v| {
                        if log_y {
                            format!("{v:.0e}")
                        } else {
                            format!("{v:.3}")
                        }
                    })
                    .draw()
                    .map_err(|e| figure_err(name, e))?;
                for (c, polygon) in bands {
                    chart
                        .draw_series(std::iter::once(Polygon::new(
                            polygon.clone(),
                            c.mix(0.18).filled(),
                        )))
                        .map_err(|e| figure_err(name, e))?;
                }
                for s in series {
                    let style = s.color.stroke_width(2);
                    if s.line {
                        chart
                            .draw_series(LineSeries::new(s.points.iter().copied(), style))
                            .map_err(|e| figure_err(name, e))?
                            .label(s.label.clone())
                            .legend(move |(x, y)| {
                                PathElement::new(vec![(x, y), (x + 18, y)], style)
                            });
                    } else {
                        let c = s.color;
                        chart
                            .draw_series(s.points.iter().map(|&p| Circle::new(p, 2, c.filled())))
                            .map_err(|e| figure_err(name, e))?
                            .label(s.label.clone())
                            .legend(move |(x, y)| Circle::new((x + 9, y), 3, c.filled()));
                    }
                }
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 12))
                    .draw()
                    .map_err(|e| figure_err(name, e))?;
            }};
        }
        if log_y {
            draw!(
                builder
                    .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                    .map_err(|e| figure_err(name, e))?
            );
        } else {
            draw!(
                builder
                    .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
                    .map_err(|e| figure_err(name, e))?
            );
        }
        root.present().map_err(|e| figure_err(name, e))?;
    }
    Ok(svg)
}

/// The four figures as SVG text, by file stem.
pub fn figures_svg(report: &AnalysisReport) -> Result<Vec<(&'static str, String)>, AnalysisError> {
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
                "fit ({}): λ = {:.3e} m, σ_l = {:.3e} Pa{a}",
                fit.family.key(),
                fit.lambda_m.value,
                fit.sigma_l_pa.value
            ),
            points,
            line: true,
            color: BLACK,
        });
    }
    let (x5, y5) = match report.options.pressure_scale {
        PressureScale::None => ("σ (Pa)", "r · (−dE/dσ) (m/Pa)"),
        PressureScale::Fixed { .. } => ("σ/σ*", "r · (−dE/dσ) (m/Pa)"),
        PressureScale::Sigma0 => ("σ/σ0", "−σ0 · dE/dσ"),
    };
    let axis = report.options.axis.key();
    let x4 = if with_force {
        format!("F_C/(σ r^{})", d - 1)
    } else {
        format!("1/(σ r^{}) (1/N; F_C unknown)", d - 1)
    };
    let score = report
        .collapse
        .as_ref()
        .map(|c| format!(" — collapse score {:.3} ({:?})", c.score, c.verdict))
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
                x5,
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
}
