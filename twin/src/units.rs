//! Physical units ↔ DEM units. The DEM works in particle radii (length), F_C (force) and the
//! mass of one disc; a 2D stress there is a force per length. The twin maps:
//!
//! - length: 1 DEM length = r (the specimen's median radius) for particles; the slice as a
//!   whole is scaled by strain to the box (see [`crate::model`]);
//! - stress: σ = σ_DEM · σ0 with σ0 = F_C / (r · t), t = `slice_thickness_radii` · r — the 2D
//!   force per length over the slice thickness. This is the paper's σ0 = F_C / r^(d−1) for
//!   d = 2, made a pressure by the thickness; x = F_C / (σ r) in the DEM is σ0 / σ here. In
//!   the 3D cell (`dim = 3`) σ0 = F_C / r², the paper's d = 3 reading, and x₃ = σ0 / σ.

use serde::{Deserialize, Serialize};

use crate::config::{CohesionModel, TwinConfig};

/// The unit conversion of one twin specimen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwinUnits {
    /// Particle radius r (m): half the specimen's median diameter.
    pub radius_m: f64,
    /// Cohesion force F_C (N).
    pub cohesion_force_n: f64,
    /// Slice thickness t (m) of the 2D slice; absent for the 3D cell.
    pub slice_thickness_m: Option<f64>,
    /// σ0 (Pa), one DEM stress unit: F_C / (r t) for the 2D slice, F_C / r² for the 3D cell.
    pub sigma0_pa: f64,
}

impl TwinUnits {
    /// The units for particles of `median_diameter_m` under `config`'s cohesion model.
    pub fn new(config: &TwinConfig, median_diameter_m: f64) -> Result<Self, String> {
        if !(median_diameter_m.is_finite() && median_diameter_m > 0.0) {
            return Err(format!(
                "the twin needs the specimen's median particle diameter: {median_diameter_m} m is not a positive length"
            ));
        }
        let r = median_diameter_m / 2.0;
        let f = cohesion_force_n(config, r);
        if config.dim == 3 {
            // The paper's σ0 = F_C / r^(d−1) for d = 3: a force per area already.
            return Ok(TwinUnits {
                radius_m: r,
                cohesion_force_n: f,
                slice_thickness_m: None,
                sigma0_pa: f / (r * r),
            });
        }
        let t = config.slice_thickness_radii * r;
        Ok(TwinUnits {
            radius_m: r,
            cohesion_force_n: f,
            slice_thickness_m: Some(t),
            sigma0_pa: f / (r * t),
        })
    }

    /// A physical stress (Pa) in DEM units (F_C / r).
    pub fn to_dem_stress(&self, stress_pa: f64) -> f64 {
        stress_pa / self.sigma0_pa
    }

    /// A DEM stress (F_C / r) in Pa.
    pub fn to_pa(&self, stress_dem: f64) -> f64 {
        stress_dem * self.sigma0_pa
    }
}

/// F_C (N) for particles of radius `radius_m`.
pub fn cohesion_force_n(config: &TwinConfig, radius_m: f64) -> f64 {
    match config.cohesion {
        // Derjaguin for two spheres of radius r: F = A R* / (6 D²) with R* = r/2.
        CohesionModel::VanDerWaals => {
            config.hamaker_constant_j * radius_m
                / (12.0 * config.contact_separation_m * config.contact_separation_m)
        }
        CohesionModel::MagneticDipole => config.dipole_coefficient_n_per_m2 * radius_m * radius_m,
        CohesionModel::Fixed => config.cohesion_force_n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn van_der_waals_default_for_the_fine_powder() {
        let c = TwinConfig::default();
        let u = TwinUnits::new(&c, 2e-6).unwrap();
        // F = 4e-19 · 1e-6 / (12 · 1.65e-10²) = 1.224e-6 N; σ0 = F / (r · 2r) = 6.12e5 Pa.
        assert!((u.cohesion_force_n / 1.2243e-6 - 1.0).abs() < 1e-3, "{u:?}");
        assert!((u.sigma0_pa / 6.1214e5 - 1.0).abs() < 1e-3, "{u:?}");
        // F_C ∝ r: twice the radius halves σ0.
        let u2 = TwinUnits::new(&c, 4e-6).unwrap();
        assert!((u.sigma0_pa / u2.sigma0_pa - 2.0).abs() < 1e-9);
        assert!((u.to_pa(u.to_dem_stress(5e3)) - 5e3).abs() < 1e-9);
    }

    #[test]
    fn the_3d_cell_s_sigma0_is_f_c_over_r_squared() {
        let c = TwinConfig {
            dim: 3,
            ..TwinConfig::default()
        };
        let u = TwinUnits::new(&c, 2e-6).unwrap();
        // The 2D slice's σ0 has t = 2r in the denominator: the cell's is twice it.
        assert!((u.sigma0_pa / 1.2243e6 - 1.0).abs() < 1e-3, "{u:?}");
        assert_eq!(u.slice_thickness_m, None);
    }

    #[test]
    fn magnetic_dipole_sigma0_does_not_depend_on_radius() {
        let c = TwinConfig {
            cohesion: CohesionModel::MagneticDipole,
            ..TwinConfig::default()
        };
        let a = TwinUnits::new(&c, 1.94e-6).unwrap();
        let b = TwinUnits::new(&c, 4.03e-6).unwrap();
        assert!((a.sigma0_pa / b.sigma0_pa - 1.0).abs() < 1e-12);
        assert!(
            TwinUnits::new(&c, 0.0)
                .unwrap_err()
                .contains("median particle diameter")
        );
    }
}
