//! Axis-aligned plane walls: fixed, kinematic (prescribed velocity) or pressure pistons.

use serde::{Deserialize, Serialize};

/// Which side of the box a wall bounds. The wall's normal points into the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Side {
    /// Plane `x = position`, normal +x.
    Left,
    /// Plane `x = position`, normal −x.
    Right,
    /// Plane `y = position`, normal +y.
    Bottom,
    /// Plane `y = position`, normal −y.
    Top,
}

impl Side {
    /// Unit normal pointing into the box.
    pub fn normal(self) -> [f64; 2] {
        match self {
            Side::Left => [1.0, 0.0],
            Side::Right => [-1.0, 0.0],
            Side::Bottom => [0.0, 1.0],
            Side::Top => [0.0, -1.0],
        }
    }

    /// Whether the wall is a plane of constant x.
    pub fn is_vertical(self) -> bool {
        matches!(self, Side::Left | Side::Right)
    }

    /// Gap (length) between the wall and a disc of `radius` at `(x, y)`.
    pub fn gap(self, position: f64, x: f64, y: f64, radius: f64) -> f64 {
        match self {
            Side::Left => x - radius - position,
            Side::Right => position - x - radius,
            Side::Bottom => y - radius - position,
            Side::Top => position - y - radius,
        }
    }
}

/// How a wall moves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum WallKind {
    /// Never moves.
    Fixed,
    /// Moves with the prescribed velocity [`Wall::velocity`] (infinite mass); the caller may
    /// change the velocity between steps.
    Kinematic,
    /// A body with one translational degree of freedom along its normal, pushed into the box
    /// by `stress × length` (the 2D stress is a force per length).
    Piston {
        /// Piston mass M_w (mass). Quasi-static results must not depend on it (S5).
        mass: f64,
        /// Applied stress σ (force per length), pushing into the box.
        stress: f64,
    },
}

/// One plane wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// The side of the box.
    pub side: Side,
    /// Motion mode.
    pub kind: WallKind,
    /// Coordinate of the plane (length): x for left/right, y for bottom/top.
    pub position: f64,
    /// Rate of change of [`Self::position`] (velocity, along +x or +y, not along the normal).
    pub velocity: f64,
}

impl Wall {
    /// A fixed wall.
    pub fn fixed(side: Side, position: f64) -> Self {
        Self {
            side,
            kind: WallKind::Fixed,
            position,
            velocity: 0.0,
        }
    }

    /// A kinematic wall moving at `velocity` (along +x/+y).
    pub fn kinematic(side: Side, position: f64, velocity: f64) -> Self {
        Self {
            side,
            kind: WallKind::Kinematic,
            position,
            velocity,
        }
    }

    /// A pressure piston of `mass` pushed by `stress` (force per length).
    pub fn piston(side: Side, position: f64, mass: f64, stress: f64) -> Self {
        Self {
            side,
            kind: WallKind::Piston { mass, stress },
            position,
            velocity: 0.0,
        }
    }

    /// Inverse mass along the normal (0 for fixed and kinematic walls).
    pub fn inverse_mass(&self) -> f64 {
        match self.kind {
            WallKind::Piston { mass, .. } => 1.0 / mass,
            _ => 0.0,
        }
    }

    /// Velocity vector of the wall.
    pub fn velocity_vector(&self) -> [f64; 2] {
        if self.side.is_vertical() {
            [self.velocity, 0.0]
        } else {
            [0.0, self.velocity]
        }
    }
}

/// Reaction on one wall, summed over the contacts of the last step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WallForces {
    /// Total force the discs exert on the wall (force), `[x, y]`.
    pub force: [f64; 2],
    /// Component of [`Self::force`] along the wall normal pointing *out* of the box (force, > 0
    /// in compression).
    pub normal_force: f64,
    /// Component along the wall (force), the in-plane direction `t = (−n_y, n_x)` of the inward
    /// normal n.
    pub tangential_force: f64,
    /// Moment about the origin (force × length) of the contact forces and rolling torques.
    pub moment_about_origin: f64,
    /// Number of contacts that carried a force.
    pub contacts: usize,
}

impl WallForces {
    /// First moment of the wall force about `point` (force × length, counter-clockwise > 0).
    pub fn moment_about(&self, point: [f64; 2]) -> f64 {
        self.moment_about_origin - (point[0] * self.force[1] - point[1] * self.force[0])
    }
}

/// The force one disc exerts on a wall in the last step, with its contact point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WallContactForce {
    /// Index of the wall in [`crate::World::walls`].
    pub wall: usize,
    /// Index of the disc.
    pub disc: usize,
    /// Contact point on the wall plane (length).
    pub point: [f64; 2],
    /// Force on the wall (force).
    pub force: [f64; 2],
    /// Rolling torque on the wall (force × length).
    pub torque: f64,
}
