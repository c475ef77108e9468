//! The specimen checks of validation: its description complete and in range, and its solid
//! within the largest box.

use super::Checker;
use crate::spec::{PrecompactionZ, Specimen};

impl Checker<'_> {
    /// Check the specimen; returns its solid volume m / ρ_s (m³), or 0 when the mass or the
    /// density is refused.
    pub(super) fn specimen(&mut self, sp: &Specimen) -> f64 {
        if sp.powder.trim().is_empty() {
            self.err("specimen.powder", "is empty: name the powder (and batch)");
        }
        let m_ok = self.positive("specimen.mass_kg", sp.mass_kg, "kg");
        let rho_ok = self.positive(
            "specimen.particle_density_kg_per_m3",
            sp.particle_density_kg_per_m3,
            "kg/m³",
        );
        if self.positive("specimen.median_diameter_m", sp.median_diameter_m, "m")
            && sp.median_diameter_m > 1e-3
        {
            self.err(
                "specimen.median_diameter_m",
                format!(
                    "= {} m is larger than 1 mm: is it in metres? (1.94 µm is 1.94e-6)",
                    sp.median_diameter_m
                ),
            );
        }
        self.positive(
            "specimen.preparation.sieving.mesh_m",
            sp.preparation.sieving.mesh_m,
            "m",
        );
        match sp.preparation.precompaction_z {
            PrecompactionZ::None => {}
            PrecompactionZ::Stress {
                stress_pa,
                duration_s,
            } => {
                self.positive(
                    "specimen.preparation.precompaction_z.stress_pa",
                    stress_pa,
                    "Pa",
                );
                self.positive(
                    "specimen.preparation.precompaction_z.duration_s",
                    duration_s,
                    "s",
                );
                self.not_too_long(
                    "specimen.preparation.precompaction_z.duration_s",
                    duration_s,
                );
            }
            PrecompactionZ::Displacement { displacement_m } => {
                self.positive(
                    "specimen.preparation.precompaction_z.displacement_m",
                    displacement_m,
                    "m",
                );
            }
        }
        let solid_volume_m3 = if m_ok && rho_ok {
            sp.mass_kg / sp.particle_density_kg_per_m3
        } else {
            0.0
        };
        let v_max = self.rig.limits.max_opposite_distance_m.powi(2) * self.rig.lz_m;
        if solid_volume_m3 >= v_max {
            self.err(
                "specimen.mass_kg",
                format!(
                    "= {} kg of particles ({:.1} cm³ of solid) does not fit the largest box ({:.1} cm³)",
                    sp.mass_kg,
                    solid_volume_m3 * 1e6,
                    v_max * 1e6
                ),
            );
        }
        solid_volume_m3
    }
}
