//! The loads an analytic powder puts on the three load cells for given plate positions: shared
//! by the kinematic simulator and the simulated amplifiers behind Modbus, so both read the
//! same powder the same way.

use crate::description::{SimPowder, ValidRig};
use crate::geometry::BoxGeometry;
use crate::sim::powder::AnalyticPowder;
use crate::types::{BoxAxis, LoadCellLocation, PlateId, Wrench5};

/// A powder filled into the box at some plate positions.
#[derive(Debug, Clone)]
pub struct PowderLoads {
    /// Box height (m).
    pub lz_m: f64,
    /// Plate positions when the powder was filled in: strains are measured from here (m).
    pub filled_positions_m: [f64; 4],
    /// The powder.
    pub powder: AnalyticPowder,
    /// Volume of the particles' solid (m³).
    pub solid_volume_m3: f64,
}

impl PowderLoads {
    /// The description's simulated powder, filled in at the home positions.
    pub fn for_rig(rig: &ValidRig) -> Self {
        Self::new(
            rig.lz_m(),
            rig.home_positions_m(),
            rig.description.sim.powder.clone(),
        )
    }

    /// A powder filled in at `filled_positions_m`.
    pub fn new(lz_m: f64, filled_positions_m: [f64; 4], powder: SimPowder) -> Self {
        PowderLoads {
            lz_m,
            filled_positions_m,
            solid_volume_m3: powder.mass_kg / powder.particle_density_kg_per_m3,
            powder: AnalyticPowder::new(powder),
        }
    }

    /// The true wrench on each load cell with the plates at `positions_m`.
    pub fn wrenches(
        &mut self,
        positions_m: [f64; 4],
        locations: &[LoadCellLocation; 3],
    ) -> [Wrench5; 3] {
        let g = BoxGeometry::new(positions_m, self.lz_m);
        let f = &self.filled_positions_m;
        let strain = |minus: PlateId, plus: PlateId, l: f64| {
            let l0 = f[plus.index()] - f[minus.index()];
            if l > 0.0 && l0 > 0.0 {
                (l0 / l).ln()
            } else {
                0.0
            }
        };
        let ex = strain(PlateId::XMinus, PlateId::XPlus, g.lx_m());
        let ey = strain(PlateId::YMinus, PlateId::YPlus, g.ly_m());
        let [sx, sy, sz] = self
            .powder
            .stresses_pa(g.volume_m3(), self.solid_volume_m3, ex, ey);
        let [xc, yc] = g.centre_m();
        let lz_m = self.lz_m;
        locations.map(|loc| {
            let (force, offset) = match loc {
                LoadCellLocation::Bottom => (sz * g.lx_m() * g.ly_m(), [xc, yc]),
                LoadCellLocation::Plate(pl) => match pl.axis() {
                    BoxAxis::X => (sx * g.ly_m() * lz_m, [yc, 0.0]),
                    BoxAxis::Y => (sy * g.lx_m() * lz_m, [xc, 0.0]),
                },
            };
            // Uniform pressure: the centre of pressure is the centre of the contact area.
            Wrench5 {
                normal_force_n: force,
                shear_force_1_n: 0.0,
                shear_force_2_n: 0.0,
                moment_1_nm: force * offset[1],
                moment_2_nm: -force * offset[0],
            }
        })
    }
}
