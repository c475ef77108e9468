//! The specimen box from the plate positions, and the quantities derived from it.

use crate::types::{BoxAxis, Derived, LoadCellId, PlateId, SpecimenMass, Wrench5};

/// The box as the four side plates and the fixed bottom/top plates make it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxGeometry {
    /// Plate face positions in [`PlateId::ALL`] order (m).
    pub positions_m: [f64; 4],
    /// Distance between the fixed bottom and top plates (m).
    pub lz_m: f64,
}

impl BoxGeometry {
    /// The box made by these plate positions.
    pub fn new(positions_m: [f64; 4], lz_m: f64) -> Self {
        BoxGeometry { positions_m, lz_m }
    }

    /// Distance between the x plates (m).
    pub fn lx_m(&self) -> f64 {
        self.positions_m[PlateId::XPlus.index()] - self.positions_m[PlateId::XMinus.index()]
    }

    /// Distance between the y plates (m).
    pub fn ly_m(&self) -> f64 {
        self.positions_m[PlateId::YPlus.index()] - self.positions_m[PlateId::YMinus.index()]
    }

    /// Distance between the two plates that bound the box along `axis` (m): positive side
    /// minus negative side, so plates that have crossed give a negative length.
    pub fn opposite_distance_m(&self, axis: BoxAxis) -> f64 {
        let (minus, plus) = axis.plates();
        self.positions_m[plus.index()] - self.positions_m[minus.index()]
    }

    /// Specimen volume (m³).
    pub fn volume_m3(&self) -> f64 {
        self.lx_m() * self.ly_m() * self.lz_m
    }

    /// Centre of the box in the horizontal plane (m).
    pub fn centre_m(&self) -> [f64; 2] {
        let p = &self.positions_m;
        [
            0.5 * (p[PlateId::XMinus.index()] + p[PlateId::XPlus.index()]),
            0.5 * (p[PlateId::YMinus.index()] + p[PlateId::YPlus.index()]),
        ]
    }

    /// Area of the specimen in contact with a load cell's plate (m²): a side plate sees the
    /// box's cross-section across its axis, the bottom plate sees Lx·Ly.
    pub fn contact_area_m2(&self, cell_location: crate::types::LoadCellLocation) -> f64 {
        use crate::types::{BoxAxis, LoadCellLocation};
        match cell_location {
            LoadCellLocation::Bottom => self.lx_m() * self.ly_m(),
            LoadCellLocation::Plate(p) => match p.axis() {
                BoxAxis::X => self.ly_m() * self.lz_m,
                BoxAxis::Y => self.lx_m() * self.lz_m,
            },
        }
    }

    /// Box dimensions, stresses from the three normal forces, and — if the powder's mass and
    /// particle density are known — void ratio and porosity.
    pub fn derive(&self, wrenches: &[Wrench5; 3], specimen: Option<SpecimenMass>) -> Derived {
        let lx = self.lx_m();
        let ly = self.ly_m();
        let lz = self.lz_m;
        let volume = lx * ly * lz;
        let force = |c: LoadCellId| wrenches[c.index()].normal_force_n;
        let stress = |f: f64, area: f64| if area > 0.0 { f / area } else { 0.0 };
        let (void_ratio, porosity) = match specimen {
            Some(s) if s.mass_kg > 0.0 && s.particle_density_kg_per_m3 > 0.0 && volume > 0.0 => {
                let solid_volume = s.mass_kg / s.particle_density_kg_per_m3;
                (
                    Some(volume / solid_volume - 1.0),
                    Some(1.0 - solid_volume / volume),
                )
            }
            _ => (None, None),
        };
        Derived {
            lx_m: lx,
            ly_m: ly,
            lz_m: lz,
            volume_m3: volume,
            stress_x_pa: stress(force(LoadCellId::Lc2), ly * lz),
            stress_y_pa: stress(force(LoadCellId::Lc3), lx * lz),
            stress_z_pa: stress(force(LoadCellId::Lc1), lx * ly),
            void_ratio,
            porosity,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_stresses_and_void_ratio_match_hand_computation() {
        // 100 mm × 80 mm × 36.5 mm box.
        let g = BoxGeometry::new([-0.05, 0.05, -0.04, 0.04], 0.0365);
        let w = |f: f64| Wrench5 {
            normal_force_n: f,
            ..Wrench5::default()
        };
        // LC1 (bottom) 80 N, LC2 (x) 146 N, LC3 (y) 73 N.
        let d = g.derive(
            &[w(80.0), w(146.0), w(73.0)],
            Some(SpecimenMass {
                mass_kg: 0.5,
                particle_density_kg_per_m3: 7800.0,
            }),
        );
        assert!((d.lx_m - 0.1).abs() < 1e-15);
        assert!((d.ly_m - 0.08).abs() < 1e-15);
        assert!((d.volume_m3 - 2.92e-4).abs() < 1e-15);
        // σx = 146 / (0.08·0.0365) = 50 000 Pa
        assert!((d.stress_x_pa - 50_000.0).abs() < 1e-6, "{}", d.stress_x_pa);
        // σy = 73 / (0.1·0.0365) = 20 000 Pa
        assert!((d.stress_y_pa - 20_000.0).abs() < 1e-6);
        // σz = 80 / (0.1·0.08) = 10 000 Pa
        assert!((d.stress_z_pa - 10_000.0).abs() < 1e-6);
        // V_s = 0.5/7800 = 6.4103e-5 m³; E = 2.92e-4/6.4103e-5 − 1 = 3.5552
        let e = d.void_ratio.unwrap();
        assert!((e - (2.92e-4 * 7800.0 / 0.5 - 1.0)).abs() < 1e-12);
        assert!((e - 3.5552).abs() < 1e-4);
        let n = d.porosity.unwrap();
        assert!((n - e / (1.0 + e)).abs() < 1e-12);
    }

    #[test]
    fn opposite_distances_are_the_box_lengths() {
        let g = BoxGeometry::new([-0.05, 0.05, -0.04, 0.03], 0.0365);
        assert_eq!(g.opposite_distance_m(BoxAxis::X), g.lx_m());
        assert_eq!(g.opposite_distance_m(BoxAxis::Y), g.ly_m());
        assert!((g.ly_m() - 0.07).abs() < 1e-15);
    }

    #[test]
    fn unknown_mass_gives_no_void_ratio() {
        let g = BoxGeometry::new([-0.05, 0.05, -0.04, 0.04], 0.0365);
        let d = g.derive(&[Wrench5::default(); 3], None);
        assert_eq!(d.void_ratio, None);
        assert_eq!(d.porosity, None);
    }
}
