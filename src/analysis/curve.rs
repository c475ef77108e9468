//! A compaction curve: the loading branch of one run (or one simulation) as void ratio E
//! against the normal stress σ of one axis, with what the rescaling needs (the particle
//! radius, the cohesion force) and where it came from.
//!
//! Every source (a rig run, a twin run, points given by a caller, a DEM sweep given as
//! (F_C/(σ r^(d−1)), ε)) ends up as a [`Curve`], so the rest of the analysis has one path.

use serde::Serialize;

use super::error::AnalysisError;
use crate::store::RunId;

/// The fewest loading points a curve must keep: the local quadratic fits need several
/// windows of at least [`super::smooth::MIN_WINDOW_POINTS`] points each.
pub const MIN_CURVE_POINTS: usize = 12;

/// One point of a loading branch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Normal stress on the analysed axis, compression positive (Pa).
    pub stress_pa: f64,
    /// Void ratio E = V/V_s − 1.
    pub void_ratio: f64,
    /// How many raw samples this point stands for (1 unless binned).
    pub weight: f64,
}

impl CurvePoint {
    /// Porosity ε = E/(1 + E).
    pub fn porosity(&self) -> f64 {
        self.void_ratio / (1.0 + self.void_ratio)
    }
}

/// Samples left out of the loading branch, by reason (reported so a person can see that
/// holds and unloading were separated, not lost).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Dropped {
    /// Samples outside `compact` steps (approach, hold, unload, move, path steps).
    pub outside_loading_steps: u64,
    /// Samples in a `compact` step whose stress did not exceed the run's highest stress so
    /// far: creep at a stress level, relaxation, reloading after an unload.
    pub below_previous_maximum: u64,
    /// Samples with σ ≤ 0 (before contact): no logarithm.
    pub non_positive_stress: u64,
}

/// A loading branch with its metadata.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Curve {
    /// A name for tables and legends (`run 3`, a file stem ...).
    pub label: String,
    /// The stored run it came from, if any.
    pub run: Option<RunId>,
    /// The rig backend of that run (`kinematic`, `twin`, `real`), if any.
    pub backend: Option<String>,
    /// The powder (the specimen's `powder` field).
    pub powder: Option<String>,
    /// A short description of the preparation history (precompaction ...).
    pub preparation: Option<String>,
    /// Median particle radius r (m): half the specimen's median diameter.
    pub radius_m: Option<f64>,
    /// Cohesion force between two particles F_C (N), when known (simulations).
    pub cohesion_force_n: Option<f64>,
    /// The loading branch, stress strictly increasing.
    pub points: Vec<CurvePoint>,
    /// Samples left out, by reason.
    pub dropped: Dropped,
}

impl Curve {
    /// A curve from points given as they are: `stress_pa` must increase strictly, every value
    /// be finite, σ > 0 and E > −1.
    pub fn from_points(
        label: impl Into<String>,
        stress_pa: &[f64],
        void_ratio: &[f64],
    ) -> Result<Curve, AnalysisError> {
        let label = label.into();
        if stress_pa.len() != void_ratio.len() {
            return Err(AnalysisError::BadPoint {
                curve: label,
                index: stress_pa.len().min(void_ratio.len()),
                message: format!(
                    "{} stresses but {} void ratios",
                    stress_pa.len(),
                    void_ratio.len()
                ),
            });
        }
        let mut points = Vec::with_capacity(stress_pa.len());
        for (index, (&s, &e)) in stress_pa.iter().zip(void_ratio).enumerate() {
            if !s.is_finite() || s <= 0.0 {
                return Err(AnalysisError::BadPoint {
                    curve: label,
                    index,
                    message: format!("stress {s} Pa: must be finite and > 0"),
                });
            }
            if !e.is_finite() || e <= -1.0 {
                return Err(AnalysisError::BadPoint {
                    curve: label,
                    index,
                    message: format!("void ratio {e}: must be finite and > −1"),
                });
            }
            if let Some(prev) = points.last().map(|p: &CurvePoint| p.stress_pa)
                && s <= prev
            {
                return Err(AnalysisError::NonMonotone {
                    curve: label,
                    index,
                    previous_pa: prev,
                    value_pa: s,
                });
            }
            points.push(CurvePoint {
                stress_pa: s,
                void_ratio: e,
                weight: 1.0,
            });
        }
        let curve = Curve {
            label,
            run: None,
            backend: None,
            powder: None,
            preparation: None,
            radius_m: None,
            cohesion_force_n: None,
            points,
            dropped: Dropped::default(),
        };
        curve.check_enough("as given")?;
        Ok(curve)
    }

    /// A simulation's curve given as porosity ε against x = F_C/(σ r^(d−1)) (the paper's
    /// Fig. 4 axes): σ = F_C/(x r^(d−1)), E = ε/(1 − ε). Points may come in any order of x
    /// (x falls as σ grows) but no two may share an x.
    pub fn from_cohesion_ratio(
        label: impl Into<String>,
        cohesion_ratio: &[f64],
        porosity: &[f64],
        radius_m: f64,
        cohesion_force_n: f64,
        dimension: u8,
    ) -> Result<Curve, AnalysisError> {
        let label = label.into();
        check_dimension(dimension)?;
        if !(radius_m.is_finite() && radius_m > 0.0) {
            return Err(AnalysisError::parameter(
                "radius_m",
                format!("{radius_m}: must be finite and > 0"),
            ));
        }
        if !(cohesion_force_n.is_finite() && cohesion_force_n > 0.0) {
            return Err(AnalysisError::parameter(
                "cohesion_force_n",
                format!("{cohesion_force_n}: must be finite and > 0"),
            ));
        }
        let scale = cohesion_force_n / radius_m.powi(i32::from(dimension) - 1);
        let mut pairs = Vec::with_capacity(cohesion_ratio.len());
        for (index, (&x, &eps)) in cohesion_ratio.iter().zip(porosity).enumerate() {
            if !(x.is_finite() && x > 0.0) {
                return Err(AnalysisError::BadPoint {
                    curve: label,
                    index,
                    message: format!("F_C/(σ r^(d−1)) = {x}: must be finite and > 0"),
                });
            }
            if !(eps.is_finite() && eps > 0.0 && eps < 1.0) {
                return Err(AnalysisError::BadPoint {
                    curve: label,
                    index,
                    message: format!("porosity {eps}: must lie in (0, 1)"),
                });
            }
            pairs.push((scale / x, eps / (1.0 - eps)));
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (s, e): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
        let mut curve = Curve::from_points(label, &s, &e)?;
        curve.radius_m = Some(radius_m);
        curve.cohesion_force_n = Some(cohesion_force_n);
        Ok(curve)
    }

    /// Sets the radius (m) from a median diameter (m).
    pub fn with_radius_m(mut self, radius_m: f64) -> Self {
        self.radius_m = Some(radius_m);
        self
    }

    /// The radius, or an error naming the curve.
    pub fn require_radius_m(&self) -> Result<f64, AnalysisError> {
        self.radius_m.ok_or_else(|| AnalysisError::MissingRadius {
            curve: self.label.clone(),
        })
    }

    /// Fails with [`AnalysisError::TooFewPoints`] below [`MIN_CURVE_POINTS`].
    pub fn check_enough(&self, context: &str) -> Result<(), AnalysisError> {
        if self.points.len() < MIN_CURVE_POINTS {
            return Err(AnalysisError::TooFewPoints {
                curve: self.label.clone(),
                found: self.points.len(),
                needed: MIN_CURVE_POINTS,
                context: context.to_string(),
            });
        }
        Ok(())
    }

    /// The stress range (Pa).
    pub fn stress_range_pa(&self) -> (f64, f64) {
        let first = self.points.first().map_or(f64::NAN, |p| p.stress_pa);
        let last = self.points.last().map_or(f64::NAN, |p| p.stress_pa);
        (first, last)
    }

    /// The curve reduced to at most `max_points` points by averaging in equal bins of ln σ
    /// (each bin's mean ln σ and mean E, weighted by the samples it holds). A 1 kHz run has
    /// far more samples than the smoother needs; binning keeps the cost bounded and, as each
    /// bin mean carries its sample count as a weight, leaves the least-squares estimates and
    /// their standard errors as they were (up to the curvature within a bin).
    pub fn binned(&self, max_points: usize) -> Curve {
        let max_points = max_points.max(MIN_CURVE_POINTS);
        if self.points.len() <= max_points {
            return self.clone();
        }
        let (lo, hi) = self.stress_range_pa();
        let (ulo, uhi) = (lo.ln(), hi.ln());
        let width = (uhi - ulo) / max_points as f64;
        let mut sums = vec![(0.0f64, 0.0f64, 0.0f64); max_points];
        for p in &self.points {
            let k = (((p.stress_pa.ln() - ulo) / width) as usize).min(max_points - 1);
            sums[k].0 += p.weight * p.stress_pa.ln();
            sums[k].1 += p.weight * p.void_ratio;
            sums[k].2 += p.weight;
        }
        let points = sums
            .into_iter()
            .filter(|s| s.2 > 0.0)
            .map(|(u, e, w)| CurvePoint {
                stress_pa: (u / w).exp(),
                void_ratio: e / w,
                weight: w,
            })
            .collect();
        Curve {
            points,
            ..self.clone()
        }
    }
}

/// The space dimension d of σ0 = F_C/r^(d−1): 2 (a 2D simulation) or 3.
pub fn check_dimension(dimension: u8) -> Result<(), AnalysisError> {
    if dimension == 2 || dimension == 3 {
        Ok(())
    } else {
        Err(AnalysisError::parameter(
            "dimension",
            format!("{dimension}: must be 2 or 3"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(n: usize) -> (Vec<f64>, Vec<f64>) {
        let s: Vec<f64> = (0..n).map(|i| 1e3 * 1.01f64.powi(i as i32)).collect();
        let e: Vec<f64> = s.iter().map(|s| 2.0 - 0.1 * s.ln()).collect();
        (s, e)
    }

    #[test]
    fn non_monotone_stress_is_refused_with_the_index() {
        let (mut s, e) = ramp(20);
        s[7] = s[5];
        let err = Curve::from_points("a", &s, &e).unwrap_err();
        assert!(matches!(err, AnalysisError::NonMonotone { index: 7, .. }));
        assert!(err.to_string().contains("point 7"), "{err}");
    }

    #[test]
    fn too_few_points_and_bad_values_are_refused() {
        let (s, e) = ramp(5);
        let err = Curve::from_points("short", &s, &e).unwrap_err();
        assert!(err.to_string().contains("5 usable loading points"), "{err}");
        let (mut s, e) = ramp(20);
        s[0] = -1.0;
        let err = Curve::from_points("neg", &s, &e).unwrap_err();
        assert!(err.to_string().contains("point 0"), "{err}");
        let (s, mut e) = ramp(20);
        e[3] = f64::NAN;
        assert!(Curve::from_points("nan", &s, &e).is_err());
    }

    #[test]
    fn binning_keeps_weights_and_means() {
        let (s, e) = ramp(400);
        let c = Curve::from_points("a", &s, &e).unwrap();
        let b = c.binned(50);
        assert!(b.points.len() <= 50);
        let total: f64 = b.points.iter().map(|p| p.weight).sum();
        assert_eq!(total, 400.0);
        // E is linear in ln σ here, so the bin means lie on the same line.
        for p in &b.points {
            assert!((p.void_ratio - (2.0 - 0.1 * p.stress_pa.ln())).abs() < 1e-9);
        }
    }

    #[test]
    fn cohesion_ratio_curves_become_stress_curves() {
        let x: Vec<f64> = (0..20).map(|i| 10f64.powf(1.0 - 0.1 * i as f64)).collect();
        let eps: Vec<f64> = x.iter().map(|x| 0.3 + 0.05 * x.ln()).collect();
        let c = Curve::from_cohesion_ratio("sim", &x, &eps, 1e-6, 1e-8, 2).unwrap();
        // x = F_C/(σ r): σ = 1e-8/(x·1e-6).
        let first = c.points[0];
        assert!((first.stress_pa - 1e-2 / 10.0).abs() < 1e-12);
        assert!((first.porosity() - (0.3 + 0.05 * 10f64.ln())).abs() < 1e-12);
        assert!(Curve::from_cohesion_ratio("sim", &x, &eps, 1e-6, 1e-8, 4).is_err());
    }
}
