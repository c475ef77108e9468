//! The analytic powder of the kinematic simulator.
//!
//! The void ratio E falls linearly with log₁₀ σ on first loading (the normal compression line,
//! NCL: E = E₁ − Cc·log₁₀(σ/1 kPa)); below the largest stress the specimen has seen (its
//! preconsolidation pressure σ_pc) it follows a stiffer recompression line with index Cr. A
//! specimen with a higher σ_pc (a precompacted one) is denser at low stress and joins the NCL —
//! and so the loose specimen's curve — once σ exceeds its σ_pc. The major principal stress acts
//! along the most compressed axis; the others carry K0 times it, in proportion to their strain.

use biax_rig::description::SimPowder;

/// Below this stress the powder is taken as unloaded (Pa): the recompression line is cut off
/// here, so a box looser than the specimen's loosest packing reads zero.
const MIN_STRESS_PA: f64 = 1.0;

/// The powder's state: its parameters and its memory of the largest stress.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalyticPowder {
    params: SimPowder,
    /// Largest major stress seen so far (Pa).
    preconsolidation_pa: f64,
}

impl AnalyticPowder {
    /// A fresh specimen with the configured preconsolidation pressure.
    pub fn new(params: SimPowder) -> Self {
        AnalyticPowder {
            preconsolidation_pa: params.preconsolidation_pa,
            params,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &SimPowder {
        &self.params
    }

    /// Largest major stress seen so far (Pa).
    pub fn preconsolidation_pa(&self) -> f64 {
        self.preconsolidation_pa
    }

    /// Void ratio on the normal compression line at a stress.
    pub fn ncl_void_ratio(&self, stress_pa: f64) -> f64 {
        self.params.void_ratio_at_1kpa
            - self.params.compression_index * (stress_pa / 1000.0).log10()
    }

    /// The void ratio the specimen would have under `stress_pa` with its current memory.
    pub fn void_ratio_at(&self, stress_pa: f64) -> f64 {
        if stress_pa >= self.preconsolidation_pa {
            self.ncl_void_ratio(stress_pa)
        } else {
            self.ncl_void_ratio(self.preconsolidation_pa)
                + self.params.recompression_index
                    * (self.preconsolidation_pa / stress_pa.max(MIN_STRESS_PA)).log10()
        }
    }

    /// The major principal stress at a void ratio (Pa); loading past the preconsolidation
    /// pressure raises it (the powder remembers).
    pub fn major_stress_pa(&mut self, void_ratio: f64) -> f64 {
        let p = &self.params;
        let e_pc = self.ncl_void_ratio(self.preconsolidation_pa);
        let loosest = self.void_ratio_at(MIN_STRESS_PA);
        if void_ratio >= loosest {
            return 0.0;
        }
        if void_ratio >= e_pc {
            // On the recompression line.
            return self.preconsolidation_pa
                * 10f64.powf(-(void_ratio - e_pc) / p.recompression_index);
        }
        let stress = 1000.0 * 10f64.powf((p.void_ratio_at_1kpa - void_ratio) / p.compression_index);
        self.preconsolidation_pa = stress;
        stress
    }

    /// Principal stresses (σx, σy, σz) for a box of `volume_m3` holding `solid_volume_m3` of
    /// particles, compressed by the true strains `strain_x`, `strain_y` (compression positive)
    /// since filling.
    pub fn stresses_pa(
        &mut self,
        volume_m3: f64,
        solid_volume_m3: f64,
        strain_x: f64,
        strain_y: f64,
    ) -> [f64; 3] {
        if !(solid_volume_m3 > 0.0 && volume_m3 > 0.0) {
            return [0.0; 3];
        }
        let e = volume_m3 / solid_volume_m3 - 1.0;
        let major = self.major_stress_pa(e);
        let k0 = self.params.lateral_stress_ratio;
        let ex = strain_x.max(0.0);
        let ey = strain_y.max(0.0);
        let emax = ex.max(ey);
        let share = |eps: f64| if emax > 1e-12 { eps / emax } else { 1.0 };
        [
            major * (k0 + (1.0 - k0) * share(ex)),
            major * (k0 + (1.0 - k0) * share(ey)),
            major * k0,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loading_line_and_memory() {
        let mut p = AnalyticPowder::new(SimPowder::default());
        // On the NCL at 10 kPa: E = 2.2 − 0.35 = 1.85.
        let s = p.major_stress_pa(1.85);
        assert!((s - 10_000.0).abs() < 1e-6, "{s}");
        assert_eq!(p.preconsolidation_pa(), s);
        // Unloading a little: a small expansion drops the stress along the stiff Cr line.
        let s2 = p.major_stress_pa(1.85 + 0.03);
        assert!((s2 - 1000.0).abs() < 1e-6, "{s2}");
        assert_eq!(p.preconsolidation_pa(), s);
    }

    #[test]
    fn precompacted_specimen_is_denser_at_low_stress_and_merges_at_high() {
        let loose = AnalyticPowder::new(SimPowder::default());
        let dense = AnalyticPowder::new(SimPowder {
            preconsolidation_pa: 5000.0,
            ..SimPowder::default()
        });
        assert!(dense.void_ratio_at(1000.0) < loose.void_ratio_at(1000.0) - 0.1);
        assert!((dense.void_ratio_at(50_000.0) - loose.void_ratio_at(50_000.0)).abs() < 1e-12);
    }
}
