//! The fit of the paper's relation dE/dσ = −(λ/(r σ_l)) · g(σ/σ_l) to one or more curves.
//!
//! **Sign.** E falls as σ grows; the paper writes dE/dσ = λ/(r σ_l) g(σ/σ_l) for the
//! magnitude. Here λ > 0 and g > 0, and the fitted quantity is the compressibility
//! −dE/dσ = (λ/(r σ_l)) g(σ/σ_l).
//!
//! **What is fitted.** Not the smoothed derivative (its points are correlated through the
//! kernel, so least squares on them would give dishonest intervals) but the void ratio itself,
//! integrated: E_k(σ) = C_k − (λ/r_k) G(σ/σ_l), with G′ = g, G(0) = 0. λ (a length, m) and
//! σ_l (Pa), and the exponent a of the rational family, are shared by all curves (the paper:
//! λ does not depend on the history); each curve k has its own offset C_k (where the history
//! shows) and its own radius r_k. The residuals of E are independent, so the least-squares
//! covariance is honest.
//!
//! **Families** ([`GFamily`]):
//! * `inverse`: g(s) = 1/(1 + s), G(s) = ln(1 + s). Two shape parameters (λ, σ_l): for σ ≫ σ_l,
//!   −r dE/dσ → λ/σ (E linear in ln σ, as the paper's high-pressure data).
//! * `rational`: g(s) = (1 + s)^−a, G(s) = ((1 + s)^(1−a) − 1)/(1 − a); a is fitted too (a = 1
//!   is `inverse`).
//! * `exponential`: g(s) = e^−s, G(s) = 1 − e^−s: a compressibility that dies out above σ_l.
//!
//! A pure power law g(s) = s^−a is not offered: λ and σ_l then only appear as λ σ_l^(a−1) and
//! cannot be told apart.
//!
//! **Method.** A grid search over ln σ_l (and a) with the linear parameters (λ, C_k) solved
//! exactly gives the start; Levenberg–Marquardt on all parameters (ln λ, ln σ_l, a, C_k)
//! refines it, by the `levenberg-marquardt` crate (MINPACK's trust-region algorithm, on our
//! nalgebra); the Jacobian is central differences of the model.
//!
//! **Intervals.** The covariance s² (JᵀWJ)⁻¹ at the optimum with s² = RSS/(N − p), and Student t
//! quantiles with N − p degrees of freedom. λ and σ_l are fitted as logarithms, so their
//! intervals are exp(θ ± t·se): asymmetric, always positive, and closer to their nominal
//! coverage than symmetric ones (the test `fit_intervals_cover_the_truth_about_95_percent`
//! measures it over 200 seeds of the default synthetic powder: 93 % for λ and for σ_l, a
//! little under the nominal 95 %, as Wald intervals of a nonlinear fit tend to be). They cover the noise only: if the family is wrong, they are
//! not intervals for anything.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn};
use serde::{Deserialize, Serialize};

use super::curve::Curve;
use super::error::AnalysisError;
use super::stats::t_quantile;

/// The shape g of the relation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum GFamily {
    /// g(s) = 1/(1 + s).
    #[default]
    Inverse,
    /// g(s) = (1 + s)^−a, a fitted.
    Rational,
    /// g(s) = e^−s.
    Exponential,
}

impl GFamily {
    /// The API/CLI key.
    pub fn key(self) -> &'static str {
        match self {
            GFamily::Inverse => "inverse",
            GFamily::Rational => "rational",
            GFamily::Exponential => "exponential",
        }
    }

    /// g(s) for exponent `a` (used by `rational` only).
    pub fn g(self, s: f64, a: f64) -> f64 {
        match self {
            GFamily::Inverse => 1.0 / (1.0 + s),
            GFamily::Rational => (1.0 + s).powf(-a),
            GFamily::Exponential => (-s).exp(),
        }
    }

    /// G(s) = ∫₀ˢ g.
    pub fn antiderivative(self, s: f64, a: f64) -> f64 {
        match self {
            GFamily::Inverse => s.ln_1p(),
            GFamily::Rational => {
                let b = 1.0 - a;
                if b.abs() < 1e-9 {
                    s.ln_1p()
                } else {
                    // ((1+s)^b − 1)/b, written with exp_m1 so it stays exact as b → 0.
                    (b * s.ln_1p()).exp_m1() / b
                }
            }
            GFamily::Exponential => -(-s).exp_m1(),
        }
    }

    fn has_exponent(self) -> bool {
        matches!(self, GFamily::Rational)
    }
}

impl std::str::FromStr for GFamily {
    type Err = AnalysisError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "inverse" => Ok(GFamily::Inverse),
            "rational" => Ok(GFamily::Rational),
            "exponential" => Ok(GFamily::Exponential),
            other => Err(AnalysisError::parameter(
                "family",
                format!("unknown g family `{other}`: expected inverse, rational or exponential"),
            )),
        }
    }
}

/// An estimate with its standard error and 95 % confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Estimate {
    /// The estimate.
    pub value: f64,
    /// Its standard error (for λ and σ_l: of the natural logarithm).
    pub se: f64,
    /// Lower end of the 95 % interval.
    pub ci_low: f64,
    /// Upper end of the 95 % interval.
    pub ci_high: f64,
}

impl Estimate {
    /// True when the interval holds `x`.
    pub fn covers(&self, x: f64) -> bool {
        self.ci_low <= x && x <= self.ci_high
    }
}

/// The fitted relation.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Fit {
    /// The family of g.
    pub family: GFamily,
    /// λ (m).
    pub lambda_m: Estimate,
    /// σ_l (Pa).
    pub sigma_l_pa: Estimate,
    /// The exponent a (`rational` only).
    pub exponent: Option<Estimate>,
    /// The offset C_k of each curve, in the order given.
    pub offsets: Vec<Estimate>,
    /// The stress range fitted (Pa).
    pub stress_range_pa: (f64, f64),
    /// Standard deviation of one sample's void ratio about the fit.
    pub residual_sd: f64,
    /// Points (after binning) and samples fitted.
    pub points: usize,
    /// Samples those points stand for.
    pub samples: f64,
    /// Residual degrees of freedom (samples − parameters).
    pub dof: f64,
    /// Residual evaluations Levenberg–Marquardt took (the start's grid not counted).
    pub iterations: usize,
    /// Whether Levenberg–Marquardt converged: the relative decrease of the residual sum of
    /// squares fell below 1e-10, or no step could lower it any more.
    pub converged: bool,
}

impl Fit {
    /// The model's −r dE/dσ at `stress_pa` (m/Pa).
    pub fn rescaled_compressibility(&self, stress_pa: f64) -> f64 {
        let a = self.exponent.map_or(1.0, |e| e.value);
        let sl = self.sigma_l_pa.value;
        self.lambda_m.value / sl * self.family.g(stress_pa / sl, a)
    }
}

struct Data {
    curve: Vec<usize>,
    stress_pa: Vec<f64>,
    y: Vec<f64>,
    sqrt_w: Vec<f64>,
    inv_radius: Vec<f64>,
    curves: usize,
}

impl Data {
    fn model(&self, family: GFamily, theta: &[f64], i: usize) -> f64 {
        let lambda = theta[0].exp();
        let sl = theta[1].exp();
        let (a, c0) = if family.has_exponent() {
            (theta[2], 3)
        } else {
            (1.0, 2)
        };
        let k = self.curve[i];
        theta[c0 + k]
            - lambda * self.inv_radius[k] * family.antiderivative(self.stress_pa[i] / sl, a)
    }

    fn residuals(&self, family: GFamily, theta: &[f64]) -> DVector<f64> {
        DVector::from_iterator(
            self.y.len(),
            (0..self.y.len()).map(|i| self.sqrt_w[i] * (self.y[i] - self.model(family, theta, i))),
        )
    }
}

/// Fits the relation to `curves` (each with its radius) over σ ≥ `min_stress_pa` (if given).
pub fn fit(
    curves: &[Curve],
    family: GFamily,
    min_stress_pa: Option<f64>,
) -> Result<Fit, AnalysisError> {
    if curves.is_empty() {
        return Err(AnalysisError::parameter("runs", "no curve to fit"));
    }
    let mut data = Data {
        curve: Vec::new(),
        stress_pa: Vec::new(),
        y: Vec::new(),
        sqrt_w: Vec::new(),
        inv_radius: Vec::new(),
        curves: curves.len(),
    };
    let floor = min_stress_pa.unwrap_or(0.0);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    let mut samples = 0.0;
    for (k, c) in curves.iter().enumerate() {
        let r = c.require_radius_m()?;
        data.inv_radius.push(1.0 / r);
        let mut n = 0;
        for p in c.points.iter().filter(|p| p.stress_pa >= floor) {
            data.curve.push(k);
            data.stress_pa.push(p.stress_pa);
            data.y.push(p.void_ratio);
            data.sqrt_w.push(p.weight.sqrt());
            samples += p.weight;
            lo = lo.min(p.stress_pa);
            hi = hi.max(p.stress_pa);
            n += 1;
        }
        if n < 4 {
            return Err(AnalysisError::TooFewPoints {
                curve: c.label.clone(),
                found: n,
                needed: 4,
                context: format!("at or above min_stress_pa = {floor} Pa, for the fit"),
            });
        }
    }
    let p = 2 + usize::from(family.has_exponent()) + data.curves;
    let n = data.y.len();
    if n <= p + 2 {
        return Err(AnalysisError::TooFewPoints {
            curve: curves[0].label.clone(),
            found: n,
            needed: p + 3,
            context: "in all curves together, for the fit".into(),
        });
    }

    let start = grid_start(&data, family, lo, hi).ok_or_else(|| {
        AnalysisError::FitFailed(format!(
            "no start for the `{}` family: no λ > 0 fits (the curves do not fall with σ?)",
            family.key()
        ))
    })?;
    let (theta, iterations, converged) = levenberg_marquardt(&data, family, start);

    let r = data.residuals(family, &theta);
    let rss = r.norm_squared();
    let dof = samples - p as f64;
    let variance = rss / dof;
    let jac = jacobian(&data, family, &theta);
    let jtj = jac.transpose() * &jac;
    let cov = invert_scaled(&jtj).ok_or_else(|| {
        AnalysisError::FitFailed(format!(
            "the `{}` fit is degenerate (its parameters cannot be told apart on \
                 {:.3e}–{:.3e} Pa); widen the stress range or choose another family",
            family.key(),
            lo,
            hi
        ))
    })? * variance;
    let t = t_quantile(0.975, dof);
    let log_estimate = |j: usize| {
        let se = cov[(j, j)].max(0.0).sqrt();
        Estimate {
            value: theta[j].exp(),
            se,
            ci_low: (theta[j] - t * se).exp(),
            ci_high: (theta[j] + t * se).exp(),
        }
    };
    let linear_estimate = |j: usize| {
        let se = cov[(j, j)].max(0.0).sqrt();
        Estimate {
            value: theta[j],
            se,
            ci_low: theta[j] - t * se,
            ci_high: theta[j] + t * se,
        }
    };
    let c0 = 2 + usize::from(family.has_exponent());
    let fit = Fit {
        family,
        lambda_m: log_estimate(0),
        sigma_l_pa: log_estimate(1),
        exponent: family.has_exponent().then(|| linear_estimate(2)),
        offsets: (0..data.curves).map(|k| linear_estimate(c0 + k)).collect(),
        stress_range_pa: (lo, hi),
        residual_sd: variance.sqrt(),
        points: n,
        samples,
        dof,
        iterations,
        converged,
    };
    // An interval that overflows (a parameter the data barely constrain) is no interval: the
    // fit is degenerate as surely as when JᵀJ cannot be inverted. (Levenberg–Marquardt's trust
    // region stops where a flat direction stops paying, often before JᵀJ is singular to
    // rounding, so a curve that fixes only λ/σ_l ends here.)
    let estimates = [Some(fit.lambda_m), Some(fit.sigma_l_pa), fit.exponent]
        .into_iter()
        .flatten()
        .chain(fit.offsets.iter().copied());
    for e in estimates {
        if ![e.value, e.se, e.ci_low, e.ci_high]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(AnalysisError::FitFailed(format!(
                "the `{}` fit is degenerate: it leaves a parameter unbounded on {lo:.3e}–{hi:.3e} \
                 Pa (its interval is not finite); widen the stress range or choose another family",
                family.key()
            )));
        }
    }
    Ok(fit)
}

/// The best (ln λ, ln σ_l, a, C_k) on a grid of σ_l (and a), λ and C_k solved linearly.
fn grid_start(data: &Data, family: GFamily, lo: f64, hi: f64) -> Option<Vec<f64>> {
    let exponents: &[f64] = if family.has_exponent() {
        &[0.5, 0.8, 1.0, 1.3, 1.7, 2.2, 3.0]
    } else {
        &[1.0]
    };
    let (ulo, uhi) = (
        lo.ln() - 2.0 * std::f64::consts::LN_10,
        hi.ln() + std::f64::consts::LN_10,
    );
    let mut best: Option<(f64, Vec<f64>)> = None;
    for &a in exponents {
        for g in 0..=60 {
            let ln_sl = ulo + (uhi - ulo) * g as f64 / 60.0;
            let sl = ln_sl.exp();
            // Columns: −G/r_k (for λ), then one indicator per curve (for C_k).
            let cols = 1 + data.curves;
            let mut x = DMatrix::<f64>::zeros(data.y.len(), cols);
            let mut y = DVector::<f64>::zeros(data.y.len());
            for i in 0..data.y.len() {
                let k = data.curve[i];
                let w = data.sqrt_w[i];
                x[(i, 0)] =
                    -w * data.inv_radius[k] * family.antiderivative(data.stress_pa[i] / sl, a);
                x[(i, 1 + k)] = w;
                y[i] = w * data.y[i];
            }
            let Ok(beta) = x.clone().svd(true, true).solve(&y, 1e-14) else {
                continue;
            };
            if beta[0].is_nan() || beta[0] <= 0.0 {
                continue;
            }
            let rss = (&x * &beta - &y).norm_squared();
            if best.as_ref().is_none_or(|(b, _)| rss < *b) {
                let mut theta = vec![beta[0].ln(), ln_sl];
                if family.has_exponent() {
                    theta.push(a);
                }
                theta.extend((0..data.curves).map(|k| beta[1 + k]));
                best = Some((rss, theta));
            }
        }
    }
    best.map(|(_, t)| t)
}

/// Forward-difference Jacobian of the residuals' negation (∂f/∂θ, weighted).
fn jacobian(data: &Data, family: GFamily, theta: &[f64]) -> DMatrix<f64> {
    let n = data.y.len();
    let mut jac = DMatrix::<f64>::zeros(n, theta.len());
    let mut t = theta.to_vec();
    for j in 0..theta.len() {
        // Central differences: the covariance comes from this matrix, so it must be accurate.
        let h = 1e-6 * theta[j].abs().max(1e-2);
        t[j] = theta[j] + h;
        let up: Vec<f64> = (0..n).map(|i| data.model(family, &t, i)).collect();
        t[j] = theta[j] - h;
        for i in 0..n {
            let down = data.model(family, &t, i);
            jac[(i, j)] = data.sqrt_w[i] * (up[i] - down) / (2.0 * h);
        }
        t[j] = theta[j];
    }
    jac
}

/// (JᵀJ)⁻¹ through a diagonal scaling (the parameters differ by many orders of magnitude).
fn invert_scaled(jtj: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let d: Vec<f64> = (0..jtj.nrows())
        .map(|j| jtj[(j, j)].max(1e-300).sqrt().recip())
        .collect();
    let s = DMatrix::from_diagonal(&DVector::from_vec(d));
    let scaled = &s * jtj * &s;
    let chol = scaled.cholesky()?;
    let inv = chol.inverse();
    let out = &s * inv * &s;
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// The fit as a least-squares problem for the `levenberg-marquardt` crate: θ, and the
/// weighted residuals √w (y − f(θ)) with their Jacobian.
struct Problem<'a> {
    data: &'a Data,
    family: GFamily,
    theta: DVector<f64>,
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, theta: &DVector<f64>) {
        self.theta.copy_from(theta);
        if self.family.has_exponent() {
            // The exponent stays where g is a compressibility that can be computed: a trial
            // step beyond is evaluated at the bound.
            self.theta[2] = self.theta[2].clamp(0.05, 20.0);
        }
    }

    fn params(&self) -> DVector<f64> {
        self.theta.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        Some(self.data.residuals(self.family, self.theta.as_slice()))
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        // The residual is y − f: its derivative is −∂f/∂θ.
        Some(-jacobian(self.data, self.family, self.theta.as_slice()))
    }
}

/// Refines `start` by Levenberg–Marquardt; returns θ, the residual evaluations it took, and
/// whether it converged: the relative decrease of the sum of squares fell below 1e-10 (or the
/// parameters' step or the gradient to nothing), or no step could lower it any more (a minimum
/// to rounding). Running out of evaluations, or non-finite numbers, is not converged.
fn levenberg_marquardt(data: &Data, family: GFamily, start: Vec<f64>) -> (Vec<f64>, usize, bool) {
    let problem = Problem {
        data,
        family,
        theta: DVector::from_vec(start),
    };
    let (problem, report) = LevenbergMarquardt::new().with_ftol(1e-10).minimize(problem);
    let converged = report.termination.was_successful()
        || matches!(
            report.termination,
            TerminationReason::NoImprovementPossible(_)
        );
    (
        problem.theta.as_slice().to_vec(),
        report.number_of_evaluations,
        converged,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::synthetic::{Powder, synthetic_curve};

    #[test]
    fn antiderivatives_differentiate_to_g() {
        for family in [GFamily::Inverse, GFamily::Rational, GFamily::Exponential] {
            for &a in &[0.7, 1.0, 1.8] {
                for &s in &[0.01, 0.5, 3.0, 40.0] {
                    let h = 1e-6 * s;
                    let num = (family.antiderivative(s + h, a) - family.antiderivative(s - h, a))
                        / (2.0 * h);
                    let g = family.g(s, a);
                    assert!(
                        (num - g).abs() < 1e-6 * g.max(1e-3),
                        "{family:?} a={a} s={s}"
                    );
                }
                assert_eq!(family.antiderivative(0.0, a), 0.0);
            }
        }
    }

    #[test]
    fn recovers_known_parameters_of_each_family() {
        for (family, a) in [
            (GFamily::Inverse, 1.0),
            (GFamily::Rational, 1.6),
            (GFamily::Exponential, 1.0),
        ] {
            let powder = Powder {
                family,
                exponent: a,
                ..Powder::default()
            };
            let c = synthetic_curve(&powder, 11, "t").unwrap();
            let f = fit(&[c], family, None).unwrap();
            assert!(f.converged, "{family:?}");
            assert!(
                f.lambda_m.covers(powder.lambda_m),
                "{family:?}: {:?}",
                f.lambda_m
            );
            assert!(
                f.sigma_l_pa.covers(powder.sigma_l_pa),
                "{family:?}: {:?}",
                f.sigma_l_pa
            );
            if let Some(e) = f.exponent {
                assert!(e.covers(a), "{e:?}");
            }
            assert!((f.residual_sd - powder.noise_sd).abs() < 0.2 * powder.noise_sd);
        }
    }

    #[test]
    fn fit_intervals_cover_the_truth_about_95_percent() {
        let powder = Powder::default();
        let seeds = 200;
        let (mut lambda_in, mut sigma_in) = (0, 0);
        for seed in 0..seeds {
            let c = synthetic_curve(&powder, 1000 + seed, "t").unwrap();
            let f = fit(&[c], GFamily::Inverse, None).unwrap();
            lambda_in += usize::from(f.lambda_m.covers(powder.lambda_m));
            sigma_in += usize::from(f.sigma_l_pa.covers(powder.sigma_l_pa));
        }
        let (l, s) = (
            lambda_in as f64 / seeds as f64,
            sigma_in as f64 / seeds as f64,
        );
        eprintln!("95 % interval coverage over {seeds} seeds: λ {l:.3}, σ_l {s:.3}");
        assert!((0.90..=0.99).contains(&l), "λ coverage {l}");
        assert!((0.90..=0.99).contains(&s), "σ_l coverage {s}");
    }

    #[test]
    fn unknown_family_and_missing_radius_are_named() {
        let err = "power".parse::<GFamily>().unwrap_err();
        assert!(err.to_string().contains("family"), "{err}");
        let mut c = synthetic_curve(&Powder::default(), 1, "no radius").unwrap();
        c.radius_m = None;
        let err = fit(&[c], GFamily::Inverse, None).unwrap_err();
        assert!(err.to_string().contains("no radius"), "{err}");
    }

    /// E linear in σ over a quarter decade (as the kinematic simulator's runs): only λ/σ_l is
    /// determined, σ_l runs off to infinity, and the fit must say it is degenerate rather than
    /// give an interval (the verdict `biax analyze` prints).
    #[test]
    fn a_linear_curve_is_called_degenerate() {
        let curves: Vec<Curve> = [1e-6, 2e-6]
            .iter()
            .enumerate()
            .map(|(k, &r)| {
                let n = 400;
                let (stress, void): (Vec<f64>, Vec<f64>) = (0..n)
                    .map(|i| {
                        let s = 2.0e4 + 1.5e4 * i as f64 / (n - 1) as f64;
                        // A deterministic noise of about 6e-6, as the simulator's.
                        let noise = 6e-6 * (1.7 * i as f64 + k as f64).sin();
                        (s, 6.9 - 3e-6 * s + noise)
                    })
                    .unzip();
                let mut c = Curve::from_points(format!("run {k}"), &stress, &void).unwrap();
                c.radius_m = Some(r);
                c
            })
            .collect();
        let err = fit(&curves, GFamily::Inverse, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("degenerate") && err.contains("Pa"), "{err}");
    }
}
