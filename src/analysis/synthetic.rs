//! Synthetic compaction curves from a known relation, for tests and demonstrations: the
//! truth the fit, the collapse and the history offset are checked against.

use super::curve::Curve;
use super::error::AnalysisError;
use super::fit::GFamily;
use super::stats::Normal;

/// How a preparation leaves its trace: E is raised by `offset` at high pressure, and by more
/// below `constant_above_pa` (an extra `excess · ln²(σ_c/σ)`), as in the paper's Fig. 5 left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct History {
    /// The offset in E that remains at high pressure.
    pub offset: f64,
    /// σ_c (Pa): above it the offset is constant.
    pub constant_above_pa: f64,
    /// The extra at low pressure: excess · ln²(σ_c/σ) below σ_c.
    pub excess: f64,
}

/// A powder and a test: the relation's parameters, the range, the noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Powder {
    /// Median particle radius r (m).
    pub radius_m: f64,
    /// λ (m).
    pub lambda_m: f64,
    /// σ_l (Pa).
    pub sigma_l_pa: f64,
    /// The family of g.
    pub family: GFamily,
    /// Its exponent (`rational` only).
    pub exponent: f64,
    /// E as σ → 0 without history (the offset C).
    pub void_ratio_at_zero: f64,
    /// Lowest stress (Pa).
    pub min_stress_pa: f64,
    /// Highest stress (Pa).
    pub max_stress_pa: f64,
    /// Points, equally spaced in ln σ.
    pub points: usize,
    /// Standard deviation of the noise on E.
    pub noise_sd: f64,
    /// The preparation's trace, if any.
    pub history: Option<History>,
}

impl Default for Powder {
    /// Numbers of the order of the paper's 1.94 µm carbonyl iron: r ≈ 1 µm, E from about 2.5
    /// to 1.7 over 1 kPa – 1 MPa.
    fn default() -> Self {
        Powder {
            radius_m: 1e-6,
            lambda_m: 2e-7,
            sigma_l_pa: 2e4,
            family: GFamily::Inverse,
            exponent: 1.0,
            void_ratio_at_zero: 2.5,
            min_stress_pa: 1e3,
            max_stress_pa: 1e6,
            points: 300,
            noise_sd: 0.005,
            history: None,
        }
    }
}

impl Powder {
    /// The noiseless E(σ).
    pub fn void_ratio(&self, stress_pa: f64) -> f64 {
        let g = self
            .family
            .antiderivative(stress_pa / self.sigma_l_pa, self.exponent);
        let history = self.history.map_or(0.0, |h| {
            let below = (h.constant_above_pa / stress_pa).ln().max(0.0);
            h.offset + h.excess * below * below
        });
        self.void_ratio_at_zero - self.lambda_m / self.radius_m * g + history
    }

    /// The true −r dE/dσ without history (m/Pa).
    pub fn rescaled_compressibility(&self, stress_pa: f64) -> f64 {
        self.lambda_m / self.sigma_l_pa * self.family.g(stress_pa / self.sigma_l_pa, self.exponent)
    }
}

/// A noisy curve of `powder` (noise from `seed`), with its radius set. Fails as
/// [`Curve::from_points`] does when the parameters give no valid curve (σ ≤ 0, E ≤ −1).
pub fn synthetic_curve(powder: &Powder, seed: u64, label: &str) -> Result<Curve, AnalysisError> {
    let mut noise = Normal::new(seed);
    let n = powder.points.max(2);
    let (ulo, uhi) = (powder.min_stress_pa.ln(), powder.max_stress_pa.ln());
    let mut stress = Vec::with_capacity(n);
    let mut void = Vec::with_capacity(n);
    for i in 0..n {
        let s = (ulo + (uhi - ulo) * i as f64 / (n - 1) as f64).exp();
        stress.push(s);
        void.push(powder.void_ratio(s) + powder.noise_sd * noise.sample());
    }
    Ok(Curve::from_points(label, &stress, &void)?.with_radius_m(powder.radius_m))
}
