//! The paper's evaluation (sections 3.2 and 4) as a library: void ratio curves, their
//! derivative dE/dσ, the rescaling by the particle radius, the collapse score, the fit of
//! −dE/dσ = (λ/(r σ_l)) g(σ/σ_l), the history offset, and for simulations the porosity
//! against F_C/(σ r^(d−1)). Used by `biax analyze`, `GET /api/v1/analysis` and the
//! dashboard's compare view, on rig runs and twin runs alike (both are stored runs; curves
//! from elsewhere enter as [`Curve`]s).
//!
//! | module | job |
//! |---|---|
//! | [`curve`] | [`Curve`]: a loading branch E(σ) with its radius and history; points given or binned |
//! | [`run`] | a stored run → its loading branch (holds, unloading, reloading left out) |
//! | [`smooth`] | local quadratic regression in ln σ: E, dE/dσ and their standard errors |
//! | [`fit`] | the relation's fit (λ, σ_l, a) with confidence intervals |
//! | [`collapse`] | the collapse score of rescaled derivatives and its threshold |
//! | [`history`] | the offset in E between preparations and where it becomes constant |
//! | [`figures`] | the paper's Fig. 4 and Fig. 5 as SVG and PNG |
//! | [`stats`] | normal and t quantiles, a deterministic normal source |
//! | [`sweep`] | a DEM sweep's CSV (ε against F_C/(σ r)) as curves |
//! | [`synthetic`] | curves from a known relation, for tests |

pub mod collapse;
pub mod curve;
pub mod error;
pub mod figures;
pub mod fit;
pub mod history;
pub mod run;
pub mod smooth;
pub mod stats;
pub mod sweep;
pub mod synthetic;

#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};

pub use collapse::{CollapseScore, Verdict};
pub use curve::{Curve, CurvePoint, Dropped};
pub use error::AnalysisError;
pub use fit::{Estimate, Fit, GFamily};
pub use history::HistoryOffset;
pub use run::{StressAxis, curve_from_run};
pub use smooth::{Smooth, SmoothPoint};

use crate::store::{RunId, Store};

/// How σ is rescaled for the collapse (the abscissa), besides the r on the derivative.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum PressureScale {
    /// σ as it is (Pa); the ordinate is r·(−dE/dσ).
    #[default]
    None,
    /// σ/σ* for one given σ* (Pa); the ordinate is r·(−dE/dσ).
    Fixed {
        /// σ* (Pa).
        stress_pa: f64,
    },
    /// σ/σ0 with σ0 = F_C/r^(d−1) per curve (the simulations' scaling); the ordinate is the
    /// dimensionless −σ0·dE/dσ. Needs each curve's cohesion force.
    Sigma0,
}

/// Everything an analysis can be told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default)]
pub struct AnalysisOptions {
    /// Which axis's stress is the abscissa.
    pub axis: StressAxis,
    /// Kernel half-width of the smooth (decades of σ); see [`smooth`].
    pub bandwidth_decades: f64,
    /// Evaluation points of each smooth.
    pub grid_points: usize,
    /// The most points a curve keeps (binned in ln σ beyond that); see [`Curve::binned`].
    pub max_points: usize,
    /// The g family of the fit.
    pub family: GFamily,
    /// The abscissa's rescaling.
    pub pressure_scale: PressureScale,
    /// Only σ at or above this enters the collapse score and the fit (Pa): the paper's "high
    /// pressures". `None`: the whole common range.
    pub min_stress_pa: Option<f64>,
    /// The space dimension d of F_C/(σ r^(d−1)): 3 for the rig, 2 for a 2D twin.
    pub dimension: u8,
    /// F_C (N) for the curves that do not carry their own (Fig. 4's abscissa, σ0).
    pub cohesion_force_n: Option<f64>,
    /// The collapse threshold (relative spread); see [`collapse`].
    pub collapse_threshold: f64,
    /// The absolute allowance in E for a constant offset; see [`history`].
    pub offset_tolerance: f64,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        AnalysisOptions {
            axis: StressAxis::X,
            bandwidth_decades: smooth::DEFAULT_BANDWIDTH_DECADES,
            grid_points: 60,
            max_points: 400,
            family: GFamily::Inverse,
            pressure_scale: PressureScale::None,
            min_stress_pa: None,
            dimension: 3,
            cohesion_force_n: None,
            collapse_threshold: collapse::DEFAULT_THRESHOLD,
            offset_tolerance: history::DEFAULT_TOLERANCE,
        }
    }
}

impl AnalysisOptions {
    /// Checks every option's range; the error names the option.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let positive = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(AnalysisError::parameter(
                    name,
                    format!("{v}: must be finite and > 0"),
                ))
            }
        };
        if !(self.bandwidth_decades.is_finite()
            && self.bandwidth_decades > 0.0
            && self.bandwidth_decades <= 3.0)
        {
            return Err(AnalysisError::parameter(
                "bandwidth_decades",
                format!(
                    "{}: must lie in (0, 3] decades of stress",
                    self.bandwidth_decades
                ),
            ));
        }
        if !(10..=2000).contains(&self.grid_points) {
            return Err(AnalysisError::parameter(
                "grid_points",
                format!("{}: must lie in 10 ..= 2000", self.grid_points),
            ));
        }
        if !(curve::MIN_CURVE_POINTS..=20_000).contains(&self.max_points) {
            return Err(AnalysisError::parameter(
                "max_points",
                format!(
                    "{}: must lie in {} ..= 20000",
                    self.max_points,
                    curve::MIN_CURVE_POINTS
                ),
            ));
        }
        // Bounds wide enough for any rig or simulation, narrow enough that every rescaled
        // number stays finite (a report never carries an infinity).
        let within = |name: &'static str, v: f64, lo: f64, hi: f64| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(AnalysisError::parameter(
                    name,
                    format!("{v}: must lie in [{lo:e}, {hi:e}]"),
                ))
            }
        };
        if let PressureScale::Fixed { stress_pa } = self.pressure_scale {
            within("characteristic_pressure_pa", stress_pa, 1e-9, 1e12)?;
        }
        if let Some(s) = self.min_stress_pa {
            positive("min_stress_pa", s)?;
        }
        curve::check_dimension(self.dimension)?;
        if let Some(f) = self.cohesion_force_n {
            within("cohesion_force_n", f, 1e-15, 1e6)?;
        }
        if !(self.collapse_threshold.is_finite()
            && self.collapse_threshold > 0.0
            && self.collapse_threshold < 5.0)
        {
            return Err(AnalysisError::parameter(
                "collapse_threshold",
                format!("{}: must lie in (0, 5)", self.collapse_threshold),
            ));
        }
        if !(self.offset_tolerance.is_finite() && self.offset_tolerance >= 0.0) {
            return Err(AnalysisError::parameter(
                "offset_tolerance",
                format!("{}: must be finite and ≥ 0", self.offset_tolerance),
            ));
        }
        Ok(())
    }
}

/// One point of a curve's derivative, raw and rescaled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct DerivativePoint {
    /// σ (Pa).
    pub stress_pa: f64,
    /// Smoothed E.
    pub void_ratio: f64,
    /// Its standard error.
    pub void_ratio_se: f64,
    /// dE/dσ (1/Pa).
    pub de_dsigma_per_pa: f64,
    /// Its standard error (1/Pa).
    pub de_dsigma_se_per_pa: f64,
    /// The rescaled abscissa: σ, σ/σ* or σ/σ0 (see `pressure_scale`).
    pub scaled_stress: f64,
    /// The rescaled ordinate: r·(−dE/dσ) (m/Pa), or −σ0·dE/dσ with `sigma0`.
    pub scaled_compressibility: f64,
    /// Its standard error.
    pub scaled_compressibility_se: f64,
    /// The fitted relation's value of the same ordinate, where a fit exists.
    pub fitted_scaled_compressibility: Option<f64>,
}

/// A loading point as reported (binned).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct LoadingPoint {
    /// σ (Pa).
    pub stress_pa: f64,
    /// E.
    pub void_ratio: f64,
    /// ε = E/(1 + E).
    pub porosity: f64,
    /// F_C/(σ r^(d−1)), when F_C and r are known (Fig. 4's abscissa).
    pub cohesion_ratio: Option<f64>,
    /// Samples averaged into this point.
    pub samples: f64,
}

/// One curve's part of the report.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct CurveReport {
    /// Its label.
    pub label: String,
    /// The run, if it came from one.
    #[schema(value_type = Option<i64>)]
    pub run: Option<RunId>,
    /// The run's backend (`kinematic`, `twin`, `real`).
    pub backend: Option<String>,
    /// The powder.
    pub powder: Option<String>,
    /// The preparation history, in short.
    pub preparation: Option<String>,
    /// r (m).
    pub radius_m: Option<f64>,
    /// F_C (N) used for this curve, if any.
    pub cohesion_force_n: Option<f64>,
    /// σ0 = F_C/r^(d−1) (Pa), if F_C and r are known.
    pub sigma0_pa: Option<f64>,
    /// The loading branch's stress range (Pa).
    pub stress_range_pa: (f64, f64),
    /// Loading samples used.
    pub samples: usize,
    /// Samples left out, by reason.
    pub dropped: Dropped,
    /// Noise of one sample's E, from the smooth.
    pub noise_sd: f64,
    /// E at the highest stress reached (smoothed).
    pub final_void_ratio: f64,
    /// The loading branch (binned to `max_points`).
    pub loading: Vec<LoadingPoint>,
    /// The smooth and its derivative.
    pub derivative: Vec<DerivativePoint>,
}

/// The whole analysis of a set of curves.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct AnalysisReport {
    /// The options used.
    pub options: AnalysisOptions,
    /// One entry per curve, in the order given.
    pub curves: Vec<CurveReport>,
    /// The collapse score of the raw derivatives −dE/dσ (no rescaling).
    pub raw_collapse: Option<CollapseScore>,
    /// The collapse score of the rescaled derivatives.
    pub collapse: Option<CollapseScore>,
    /// Why there is no collapse score, if there is none.
    pub collapse_note: Option<String>,
    /// The fit of the relation to all curves together.
    pub fit: Option<Fit>,
    /// Why there is no fit, if there is none.
    pub fit_note: Option<String>,
    /// The history offsets between preparations of one powder.
    pub history: Vec<HistoryOffset>,
}

/// Analyses stored runs: loads each run's loading branch, then [`analyze_curves`].
pub fn analyze_runs(
    store: &Store,
    runs: &[RunId],
    options: &AnalysisOptions,
) -> Result<AnalysisReport, AnalysisError> {
    options.validate()?;
    if runs.is_empty() {
        return Err(AnalysisError::parameter("runs", "no run given"));
    }
    let mut curves = Vec::with_capacity(runs.len());
    for &run in runs {
        curves.push(curve_from_run(store, run, options.axis)?);
    }
    analyze_curves(curves, options)
}

/// Analyses curves from any source (runs, twin runs, given points).
pub fn analyze_curves(
    curves: Vec<Curve>,
    options: &AnalysisOptions,
) -> Result<AnalysisReport, AnalysisError> {
    options.validate()?;
    if curves.is_empty() {
        return Err(AnalysisError::parameter("runs", "no curve given"));
    }
    let d = i32::from(options.dimension);
    let mut binned = Vec::with_capacity(curves.len());
    let mut smooths = Vec::with_capacity(curves.len());
    for mut c in curves {
        if c.cohesion_force_n.is_none() {
            c.cohesion_force_n = options.cohesion_force_n;
        }
        let b = c.binned(options.max_points);
        smooths.push(smooth::smooth(
            &b,
            options.bandwidth_decades,
            options.grid_points,
        )?);
        binned.push(b);
    }
    // The rescaling factor (ordinate) and divisor (abscissa) of each curve.
    let mut scales = Vec::with_capacity(binned.len());
    for c in &binned {
        let sigma0 = match (c.cohesion_force_n, c.radius_m) {
            (Some(f), Some(r)) => Some(f / r.powi(d - 1)),
            _ => None,
        };
        scales.push(match options.pressure_scale {
            PressureScale::None => c.radius_m.map(|r| (r, 1.0)),
            PressureScale::Fixed { stress_pa } => c.radius_m.map(|r| (r, stress_pa)),
            PressureScale::Sigma0 => sigma0.map(|s0| (s0, s0)),
        });
    }

    let (fit, fit_note) = match fit::fit(&binned, options.family, options.min_stress_pa) {
        Ok(f) => (Some(f), None),
        Err(e) => (None, Some(e.to_string())),
    };

    let raw: Vec<_> = smooths
        .iter()
        .map(|s| collapse::Scaled {
            smooth: s,
            factor: 1.0,
            divisor: 1.0,
        })
        .collect();
    let raw_collapse =
        collapse::score(&raw, options.min_stress_pa, options.collapse_threshold).ok();
    let (collapse, collapse_note) = match scales.iter().position(Option::is_none) {
        Some(k) => (
            None,
            Some(match options.pressure_scale {
                PressureScale::Sigma0 => format!(
                    "curve `{}` has no σ0: it needs a particle radius and a cohesion force \
                     (`cohesion_force_n`)",
                    binned[k].label
                ),
                _ => AnalysisError::MissingRadius {
                    curve: binned[k].label.clone(),
                }
                .to_string(),
            }),
        ),
        None => {
            let scaled: Vec<_> = smooths
                .iter()
                .zip(&scales)
                .map(|(s, sc)| {
                    let (factor, divisor) = sc.unwrap_or((1.0, 1.0));
                    collapse::Scaled {
                        smooth: s,
                        factor,
                        divisor,
                    }
                })
                .collect();
            // `min_stress_pa` is a stress; on a rescaled axis it applies per curve, so it is
            // only used where the divisor is common to all.
            let min_x = match options.pressure_scale {
                PressureScale::None => options.min_stress_pa,
                PressureScale::Fixed { stress_pa } => options.min_stress_pa.map(|m| m / stress_pa),
                PressureScale::Sigma0 => None,
            };
            match collapse::score(&scaled, min_x, options.collapse_threshold) {
                Ok(s) => (Some(s), None),
                Err(e) => (None, Some(e)),
            }
        }
    };

    let history = history::offsets(&binned, &smooths, options.offset_tolerance);

    let reports = binned
        .iter()
        .zip(&smooths)
        .zip(&scales)
        .map(|((c, s), sc)| curve_report(c, s, *sc, fit.as_ref(), d))
        .collect();
    Ok(AnalysisReport {
        options: options.clone(),
        curves: reports,
        raw_collapse,
        collapse,
        collapse_note,
        fit,
        fit_note,
        history,
    })
}

/// One curve's part of the report: its loading branch, and its smooth with the rescaled
/// ordinate (`factor`) and abscissa (`divisor`) of `scale` and the fit's value, in `d`
/// dimensions.
fn curve_report(
    c: &Curve,
    s: &smooth::Smooth,
    scale: Option<(f64, f64)>,
    fit: Option<&Fit>,
    d: i32,
) -> CurveReport {
    let sigma0 = match (c.cohesion_force_n, c.radius_m) {
        (Some(f), Some(r)) => Some(f / r.powi(d - 1)),
        _ => None,
    };
    let (factor, divisor) = scale.unwrap_or((1.0, 1.0));
    let derivative = s
        .points
        .iter()
        .map(|p| {
            let fitted = match (fit, c.radius_m) {
                (Some(f), Some(r)) => {
                    // The fit gives r·(−dE/dσ); turn it into this curve's ordinate.
                    Some(f.rescaled_compressibility(p.stress_pa) / r * factor)
                }
                _ => None,
            };
            DerivativePoint {
                stress_pa: p.stress_pa,
                void_ratio: p.void_ratio,
                void_ratio_se: p.void_ratio_se,
                de_dsigma_per_pa: p.de_dsigma_per_pa,
                de_dsigma_se_per_pa: p.de_dsigma_se_per_pa,
                scaled_stress: p.stress_pa / divisor,
                scaled_compressibility: -p.de_dsigma_per_pa * factor,
                scaled_compressibility_se: p.de_dsigma_se_per_pa * factor,
                fitted_scaled_compressibility: fitted,
            }
        })
        .collect();
    let loading = c
        .points
        .iter()
        .map(|p| LoadingPoint {
            stress_pa: p.stress_pa,
            void_ratio: p.void_ratio,
            porosity: p.porosity(),
            cohesion_ratio: sigma0.map(|s0| s0 / p.stress_pa),
            samples: p.weight,
        })
        .collect();
    CurveReport {
        label: c.label.clone(),
        run: c.run,
        backend: c.backend.clone(),
        powder: c.powder.clone(),
        preparation: c.preparation.clone(),
        radius_m: c.radius_m,
        cohesion_force_n: c.cohesion_force_n,
        sigma0_pa: sigma0,
        stress_range_pa: c.stress_range_pa(),
        samples: c.points.iter().map(|p| p.weight).sum::<f64>().round() as usize,
        dropped: c.dropped,
        noise_sd: s.noise_sd,
        final_void_ratio: s.points.last().map_or(f64::NAN, |p| p.void_ratio),
        loading,
        derivative,
    }
}
