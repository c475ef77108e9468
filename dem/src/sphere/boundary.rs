//! The box of a 3D world: axis-aligned plane walls on its six faces and optional periodicity in
//! x and y (minimal image). A wall's kind is the 2D [`WallKind`]; in 3D a piston's stress is a
//! force per area, pushed over the wall's area (the product of the box's other two extents).

use serde::{Deserialize, Serialize};

use crate::wall::WallKind;

/// Which face of the box a wall bounds. The wall's normal points into the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Face {
    /// Plane `x = position`, normal +x.
    XMinus,
    /// Plane `x = position`, normal −x.
    XPlus,
    /// Plane `y = position`, normal +y.
    YMinus,
    /// Plane `y = position`, normal −y.
    YPlus,
    /// Plane `z = position`, normal +z (the floor).
    Bottom,
    /// Plane `z = position`, normal −z (the lid or piston).
    Top,
}

impl Face {
    /// The coordinate axis of the plane's normal (0 = x, 1 = y, 2 = z).
    pub fn axis(self) -> usize {
        match self {
            Face::XMinus | Face::XPlus => 0,
            Face::YMinus | Face::YPlus => 1,
            Face::Bottom | Face::Top => 2,
        }
    }

    /// Component of the inward unit normal along [`Self::axis`] (±1).
    pub fn sign(self) -> f64 {
        match self {
            Face::XMinus | Face::YMinus | Face::Bottom => 1.0,
            Face::XPlus | Face::YPlus | Face::Top => -1.0,
        }
    }

    /// Unit normal pointing into the box.
    pub fn normal(self) -> [f64; 3] {
        let mut n = [0.0; 3];
        n[self.axis()] = self.sign();
        n
    }

    /// Gap (length) between the wall at `position` and a sphere of `radius` at `centre`.
    pub fn gap(self, position: f64, centre: [f64; 3], radius: f64) -> f64 {
        self.sign() * (centre[self.axis()] - position) - radius
    }

    /// The two other axes (those spanning the wall's plane).
    pub fn plane_axes(self) -> [usize; 2] {
        match self.axis() {
            0 => [1, 2],
            1 => [0, 2],
            _ => [0, 1],
        }
    }
}

/// One plane wall of a 3D box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphereWall {
    /// The face of the box.
    pub face: Face,
    /// Motion mode: fixed, kinematic (prescribed velocity, infinite mass) or a pressure piston
    /// (`stress` a force per area in 3D).
    pub kind: WallKind,
    /// Coordinate of the plane along the face's axis (length).
    pub position: f64,
    /// Rate of change of [`Self::position`] (velocity, along +axis, not along the normal).
    pub velocity: f64,
}

impl SphereWall {
    /// A fixed wall.
    pub fn fixed(face: Face, position: f64) -> Self {
        Self {
            face,
            kind: WallKind::Fixed,
            position,
            velocity: 0.0,
        }
    }

    /// A kinematic wall moving at `velocity` (along +axis).
    pub fn kinematic(face: Face, position: f64, velocity: f64) -> Self {
        Self {
            face,
            kind: WallKind::Kinematic,
            position,
            velocity,
        }
    }

    /// A pressure piston of `mass` (mass) pushed into the box by `stress` (force per area).
    pub fn piston(face: Face, position: f64, mass: f64, stress: f64) -> Self {
        Self {
            face,
            kind: WallKind::Piston { mass, stress },
            position,
            velocity: 0.0,
        }
    }
}

/// One periodic direction: the cell is `[min, min + length)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Period {
    /// Lower edge of the periodic cell (length).
    pub min: f64,
    /// Period (length). Must exceed twice the candidate reach `2 r_max + d_alert`, so the
    /// minimal image is the only one in reach.
    pub length: f64,
}

/// Periodicity of the x and y directions (z is always bounded by walls or open).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Periodicity {
    /// Periodic in x.
    pub x: Option<Period>,
    /// Periodic in y.
    pub y: Option<Period>,
}

impl Periodicity {
    /// Periodic in x and y with cells `[0, lx) × [0, ly)`.
    pub fn xy(lx: f64, ly: f64) -> Self {
        Self {
            x: Some(Period {
                min: 0.0,
                length: lx,
            }),
            y: Some(Period {
                min: 0.0,
                length: ly,
            }),
        }
    }

    /// The period of `axis` (0 = x, 1 = y), if any.
    pub fn axis(&self, axis: usize) -> Option<Period> {
        match axis {
            0 => self.x,
            1 => self.y,
            _ => None,
        }
    }

    /// Minimal-image separation along x and y (z unchanged), for positions inside the cell
    /// (so |d| < L: one conditional shift, no `round` call).
    #[inline(always)]
    pub(crate) fn minimal_image(&self, d: &mut [f64; 3]) {
        for (k, p) in [(0, self.x), (1, self.y)] {
            if let Some(p) = p {
                let half = 0.5 * p.length;
                if d[k] > half {
                    d[k] -= p.length;
                } else if d[k] < -half {
                    d[k] += p.length;
                }
            }
        }
    }
}

/// Reaction on one wall, summed over its contacts in the last step: the plate force and its
/// first moment, what a load cell sees.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SphereWallForces {
    /// Total force the spheres exert on the wall (force), `[x, y, z]`.
    pub force: [f64; 3],
    /// Component of [`Self::force`] along the outward normal (force, > 0 in compression).
    pub normal_force: f64,
    /// Moment about the origin (force × length) of the contact forces and contact torques.
    pub moment_about_origin: [f64; 3],
    /// Number of contacts that carried a force.
    pub contacts: usize,
}

impl SphereWallForces {
    /// First moment of the wall force about `point` (force × length).
    pub fn moment_about(&self, point: [f64; 3]) -> [f64; 3] {
        let f = self.force;
        let pxf = [
            point[1] * f[2] - point[2] * f[1],
            point[2] * f[0] - point[0] * f[2],
            point[0] * f[1] - point[1] * f[0],
        ];
        [
            self.moment_about_origin[0] - pxf[0],
            self.moment_about_origin[1] - pxf[1],
            self.moment_about_origin[2] - pxf[2],
        ]
    }
}

/// The force one sphere exerts on a wall in the last step, with its contact point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SphereWallContactForce {
    /// Index of the wall.
    pub wall: usize,
    /// Index of the sphere.
    pub sphere: usize,
    /// Contact point on the wall plane (length).
    pub point: [f64; 3],
    /// Force on the wall (force).
    pub force: [f64; 3],
    /// Torque on the wall from rolling and torsion friction (force × length).
    pub torque: [f64; 3],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn face_gaps_and_normals_agree() {
        for face in [
            Face::XMinus,
            Face::XPlus,
            Face::YMinus,
            Face::YPlus,
            Face::Bottom,
            Face::Top,
        ] {
            let n = face.normal();
            // A sphere one radius plus 0.5 inside along the normal from a wall at 2.
            let mut c = [0.0; 3];
            c[face.axis()] = 2.0 + n[face.axis()] * 1.5;
            assert!((face.gap(2.0, c, 1.0) - 0.5).abs() < 1e-15, "{face:?}");
        }
    }

    #[test]
    fn moment_about_a_point() {
        let f = SphereWallForces {
            force: [0.0, 0.0, 2.0],
            moment_about_origin: [2.0, 0.0, 0.0], // force 2 ẑ at (0, 1, 0)
            ..Default::default()
        };
        let m = f.moment_about([0.0, 1.0, 0.0]);
        assert!(m.iter().all(|v| v.abs() < 1e-15), "{m:?}");
    }
}
