//! What the three load cells read from a twin specimen whose faces carry measured loads: the
//! 3D cell fills a [`CellLoads`] after each update, and [`CellLoads::wrenches`] maps it onto
//! the plates of the box as it is now.
//!
//! A face's load is a stress, two shear stresses and a centre of pressure given as a fraction
//! of the face (−½ … ½ from its centre along its two plane axes). Kept as fractions, a
//! centre of pressure maps onto the plate wherever the plate is, and a moment is at most the
//! normal force × half the plate: the twin cannot trip a moment limit the rig's geometry could
//! not.

use biax_rig::types::{BoxAxis, LoadCellLocation, PlateId, Wrench5};
use biax_sim::specimen::BoxState;

/// The load on one face of the specimen.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FaceLoad {
    /// Normal stress on the face (Pa, positive in compression).
    pub stress_pa: f64,
    /// Shear stress on the face along its two plane axes (Pa): x plates y and z, y plates x
    /// and z, the bottom x and y.
    pub shear_pa: [f64; 2],
    /// Centre of pressure as a fraction of the face along the same axes (−½ … ½; 0 without
    /// load).
    pub centre: [f64; 2],
}

/// The loads on the faces that carry cells.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CellLoads {
    /// x− and x+.
    pub x: [FaceLoad; 2],
    /// y− and y+.
    pub y: [FaceLoad; 2],
    /// The bottom.
    pub bottom: FaceLoad,
    /// The DEM failed: every cell reads NaN, which the supervisor's limits turn into a fault.
    pub failed: bool,
}

impl CellLoads {
    /// The wrenches on the three cells in the box of `state`: the centre of pressure in the
    /// cell's frame as the analytic specimen gives it (side plates: along the plate, then the
    /// height above mid-height; the bottom: x and y).
    pub fn wrenches(&self, state: &BoxState<'_>) -> [Wrench5; 3] {
        if self.failed {
            return [Wrench5 {
                normal_force_n: f64::NAN,
                ..Wrench5::default()
            }; 3];
        }
        let g = &state.geometry;
        let p = &g.positions_m;
        let (lx, ly, lz) = (g.lx_m(), g.ly_m(), g.lz_m);
        let x_at = |fraction: f64| p[PlateId::XMinus.index()] + (0.5 + fraction) * lx;
        let y_at = |fraction: f64| p[PlateId::YMinus.index()] + (0.5 + fraction) * ly;
        let wrench = |face: &FaceLoad, area: f64, offset: [f64; 2]| {
            let force = face.stress_pa * area;
            Wrench5 {
                normal_force_n: force,
                shear_force_1_n: face.shear_pa[0] * area,
                shear_force_2_n: face.shear_pa[1] * area,
                moment_1_nm: force * offset[1],
                moment_2_nm: -force * offset[0],
            }
        };
        state.locations.map(|loc| match loc {
            LoadCellLocation::Bottom => {
                let b = &self.bottom;
                wrench(b, lx * ly, [x_at(b.centre[0]), y_at(b.centre[1])])
            }
            LoadCellLocation::Plate(pl) => {
                let side = usize::from(matches!(pl, PlateId::XPlus | PlateId::YPlus));
                match pl.axis() {
                    BoxAxis::X => {
                        let f = &self.x[side];
                        wrench(f, ly * lz, [y_at(f.centre[0]), f.centre[1] * lz])
                    }
                    BoxAxis::Y => {
                        let f = &self.y[side];
                        wrench(f, lx * lz, [x_at(f.centre[0]), f.centre[1] * lz])
                    }
                }
            }
        })
    }
}
