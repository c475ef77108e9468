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
//! and the DEM sweep's ε against F_C/(σ r) ([`sweep_svg`], `biax dem sweep`), drawn the same
//! way, so the DEM crate needs no plotting of its own.
//!
//! **Why resvg for PNG.** plotters' bitmap backend draws text only with its `ab_glyph` or
//! `ttf` feature, and either one replaces the text layout of every plotters figure in the
//! build by one that needs a registered font. Rasterising the SVG instead keeps one drawing
//! for both formats. No font is bundled or downloaded: the
//! system's are loaded at run time (Debian: `fonts-dejavu-core`), and with none the PNG fails
//! with a message saying so (the SVGs are still written).
//!
//! **Text a physicist reads.** Log axes are labelled 10³, 2×10³ (no `1e3`), linear ones with
//! the decimals their step needs; the legend sits below the plotting area, so it never covers
//! a curve, and the figure widens rather than clip a long entry; verdicts are in words.

mod chart;
mod png;
mod sweep;
mod ticks;

use std::path::{Path, PathBuf};

use plotters::style::{BLACK, RGBColor};

use super::error::AnalysisError;
use super::{
    AnalysisReport, CollapseScore, CurveReport, DerivativePoint, LoadingPoint, PressureScale,
    Verdict,
};
use chart::{Band, Chart, Mark, Series, chart_svg, color};
#[cfg(test)]
use chart::{LEGEND_FONT, Layout, POINT_RADIUS_PX, TITLE_FONT, text_px};
pub use png::PngRenderer;
pub use sweep::{SweepCaption, SweepCurve, SweepPoint, sweep_svg};
pub use ticks::scientific;
use ticks::superscript;
#[cfg(test)]
use ticks::{lin_ticks, log_ticks};

fn figure_err(name: &str, e: impl std::fmt::Display) -> AnalysisError {
    AnalysisError::Figure {
        name: name.to_string(),
        message: e.to_string(),
    }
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

/// The series of the four figures: what each one draws, curve by curve.
#[derive(Default)]
struct FigureSeries {
    fig4_left: Vec<Series>,
    fig4_right: Vec<Series>,
    fig5_left: Vec<Series>,
    fig5_right: Vec<Series>,
    bands: Vec<Band>,
}

impl FigureSeries {
    /// Every curve's series, then the fit's.
    fn of(report: &AnalysisReport, with_force: bool) -> Self {
        let mut out = FigureSeries::default();
        for (k, c) in report.curves.iter().enumerate() {
            out.push_curve(c, color(k), report.options.dimension, with_force);
        }
        if let Some(fit) = fit_series(report) {
            out.fig5_right.push(fit);
        }
        out
    }

    /// The series of curve `c`, in colour `col`, in `d` dimensions.
    fn push_curve(&mut self, c: &CurveReport, col: RGBColor, d: u8, with_force: bool) {
        let label = match &c.preparation {
            Some(p) => format!("{} ({p})", c.label),
            None => c.label.clone(),
        };
        let series = |label: &String, points: Vec<(f64, f64)>, mark| Series {
            label: label.clone(),
            points,
            mark,
            color: col,
        };
        let loading = |f: &dyn Fn(&LoadingPoint) -> (f64, f64)| c.loading.iter().map(f).collect();
        self.fig4_left.push(series(
            &label,
            loading(&|p| (p.stress_pa, p.porosity)),
            Mark::Points,
        ));
        if let Some(r) = c.radius_m {
            let f = if with_force {
                c.cohesion_force_n.unwrap_or(1.0)
            } else {
                1.0
            };
            let scale = f / r.powi(i32::from(d) - 1);
            self.fig4_right.push(series(
                &label,
                loading(&|p| (scale / p.stress_pa, p.porosity)),
                Mark::Points,
            ));
        }
        self.fig5_left.push(series(
            &label,
            loading(&|p| (p.stress_pa, p.void_ratio)),
            Mark::Points,
        ));
        self.fig5_left.push(series(
            &format!("{} smoothed", c.label),
            c.derivative
                .iter()
                .map(|p| (p.stress_pa, p.void_ratio))
                .collect(),
            Mark::Line,
        ));
        let positive: Vec<_> = c
            .derivative
            .iter()
            .filter(|p| p.scaled_compressibility > 0.0)
            .collect();
        self.fig5_right.push(series(
            &label,
            positive
                .iter()
                .map(|p| (p.scaled_stress, p.scaled_compressibility))
                .collect(),
            Mark::Line,
        ));
        let polygon = band(&positive);
        if !polygon.is_empty() {
            self.bands.push((col, polygon));
        }
    }
}

/// The 95 % band of a curve's positive compressibilities, clipped at a tenth of the value so
/// the log axis can show it.
fn band(positive: &[&DerivativePoint]) -> Vec<(f64, f64)> {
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
    polygon
}

/// The fitted relation on the first curve's axes, with its parameters in the legend.
fn fit_series(report: &AnalysisReport) -> Option<Series> {
    let (fit, first) = (report.fit.as_ref()?, report.curves.first()?);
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
    Some(Series {
        label: format!(
            "fit ({}): λ = {} m, σₗ = {} Pa{a}",
            fit.family.key(),
            scientific(fit.lambda_m.value, 3),
            scientific(fit.sigma_l_pa.value, 3)
        ),
        points,
        mark: Mark::Line,
        color: BLACK,
    })
}

/// The axis titles that depend on the options: σ's axis, the rescaling, F_C.
struct AxisTitles {
    stress: String,
    x4: String,
    x5: String,
    y5: &'static str,
}

impl AxisTitles {
    fn of(report: &AnalysisReport, with_force: bool) -> Self {
        let axis = report.options.axis.key();
        // r^(d−1) as written: r² in 3D, r in 2D (not r¹).
        let r_power = match i32::from(report.options.dimension) - 1 {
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
        AxisTitles {
            stress: format!("σ{axis} (Pa)"),
            x4,
            x5,
            y5,
        }
    }
}

/// The four charts, by file stem.
fn figures(report: &AnalysisReport) -> Result<Vec<(&'static str, Chart)>, AnalysisError> {
    let with_force = report.curves.iter().all(|c| c.cohesion_force_n.is_some());
    let s = FigureSeries::of(report, with_force);
    let titles = AxisTitles::of(report, with_force);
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
                &titles.stress,
                "porosity ε",
                &s.fig4_left,
                &[],
                false,
            )?,
        ),
        (
            "fig5-left",
            chart_svg(
                "fig5-left",
                "Void ratio against pressure",
                &titles.stress,
                "void ratio E",
                &s.fig5_left,
                &[],
                false,
            )?,
        ),
        (
            "fig5-right",
            chart_svg(
                "fig5-right",
                &format!("Differentiated and rescaled{score}"),
                &titles.x5,
                titles.y5,
                &s.fig5_right,
                &s.bands,
                true,
            )?,
        ),
    ];
    if !s.fig4_right.is_empty() {
        out.insert(
            1,
            (
                "fig4-right",
                chart_svg(
                    "fig4-right",
                    "Porosity against cohesion/pressure",
                    &titles.x4,
                    "porosity ε",
                    &s.fig4_right,
                    &[],
                    false,
                )?,
            ),
        );
    }
    Ok(out)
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

    /// The DEM sweep's figure (moved here from biax-dem's plotters wrapper): both series in
    /// the legend below the plot, x ticks as powers of ten, ε as plain numbers; the as-built
    /// levels dashed, a point that never became static ringed, the notes below the legend.
    #[test]
    fn sweep_figure_is_drawn_like_the_analysis_figures() {
        let p = |x: f64, porosity: f64| SweepPoint {
            x,
            porosity,
            reached_static: true,
        };
        let curves = [
            SweepCurve {
                label: "independent".into(),
                points: vec![p(100.0, 0.31), p(1.0, 0.22), p(10.0, 0.27)],
                as_built: Some(0.33),
            },
            SweepCurve {
                label: "ramp".into(),
                points: vec![
                    p(100.0, 0.31),
                    SweepPoint {
                        reached_static: false,
                        ..p(10.0, 0.26)
                    },
                    p(1.0, 0.2),
                ],
                as_built: Some(0.33),
            },
        ];
        let caption = SweepCaption {
            title: "test".into(),
            x_label: "Fc/(σ r)".into(),
            notes: vec!["ε: box porosity, floor to piston".into()],
        };
        let svg = sweep_svg(&curves, &caption).unwrap();
        assert!(svg.starts_with("<svg"), "{svg}");
        let texts = svg_texts(&svg);
        let entries: Vec<_> = texts
            .iter()
            .filter(|t| t.anchor == "start")
            .map(|t| t.text.as_str())
            .collect();
        assert_eq!(
            entries,
            [
                "independent",
                "ramp",
                "as built (before loading)",
                "not static (step budget reached)",
                "ε: box porosity, floor to piston"
            ]
        );
        for t in &texts {
            assert!(!has_e_notation(&t.text), "{:?}", t.text);
        }
        let (x, y) = tick_labels(&svg);
        assert!(
            x.len() >= 2 && x.iter().all(|l| is_power_of_ten(l)),
            "{x:?}"
        );
        assert!(
            y.len() >= 2 && y.iter().all(|l| l.parse::<f64>().is_ok()),
            "{y:?}"
        );
        // Six dots of the data and a line per series, and the legend's marker of each; one
        // ring around the point that never became static, and the legend's ring.
        let circles: Vec<&str> = svg.split("<circle ").skip(1).collect();
        let data_dots = circles
            .iter()
            .filter(|tag| number(tag, "r") == POINT_RADIUS_PX)
            .count();
        assert_eq!(data_dots, 6);
        let rings = circles
            .iter()
            .filter(|tag| number(tag, "r") == chart::OPEN_POINT_RADIUS_PX)
            .count();
        assert_eq!(rings, 2);
        assert_eq!(circles.len(), 10);
        // Two as-built levels (dashes) at ε = 0.33 and the legend's dashes.
        assert!(svg.matches("<polyline").count() >= 4, "{svg}");
        let empty = SweepCaption {
            title: "empty".into(),
            x_label: "Fc/(σ r)".into(),
            notes: Vec::new(),
        };
        assert!(
            sweep_svg(&[], &empty).is_err(),
            "nothing to plot is an error"
        );
    }
}
