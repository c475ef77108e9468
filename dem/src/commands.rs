//! What the 2D and the 3D worlds share outside their hot loops: the commands a wall takes (a
//! velocity, a target position, a piston stress) and the golden hash of a state's bits.

use crate::error::{DemError, Result, finite};
use crate::wall::WallKind;

/// The fields the wall commands read and write, alike in 2D ([`crate::Wall`]) and 3D
/// ([`crate::sphere::SphereWall`]).
pub(crate) trait CommandedWall {
    /// The motion mode, the velocity along the wall's axis and the position of its plane.
    fn parts(&mut self) -> (&mut WallKind, &mut f64, f64);
}

fn wall<W: CommandedWall>(walls: &mut [W], index: usize) -> Result<&mut W> {
    let n = walls.len();
    walls
        .get_mut(index)
        .ok_or_else(|| DemError::InvalidConfiguration(format!("no wall {index} (there are {n})")))
}

/// Set the velocity (along +axis) of kinematic wall `index`, to take effect from the next step.
pub(crate) fn set_wall_velocity<W: CommandedWall>(
    walls: &mut [W],
    index: usize,
    velocity: f64,
) -> Result<()> {
    finite("wall.velocity", velocity)?;
    let (kind, v, _) = wall(walls, index)?.parts();
    if !matches!(kind, WallKind::Kinematic) {
        return Err(DemError::InvalidConfiguration(format!(
            "wall {index} is not kinematic, its velocity cannot be prescribed"
        )));
    }
    *v = velocity;
    Ok(())
}

/// Command kinematic wall `index` to reach `position` at the end of the next step of length
/// `time_step` (its velocity becomes `(position − current) / Δt`): the twin's position-driven
/// plates.
pub(crate) fn set_wall_target_position<W: CommandedWall>(
    walls: &mut [W],
    index: usize,
    position: f64,
    time_step: f64,
) -> Result<()> {
    finite("wall.target_position", position)?;
    let (_, _, current) = wall(walls, index)?.parts();
    set_wall_velocity(walls, index, (position - current) / time_step)
}

/// Set the stress on piston wall `index` (force per length in 2D, per area in 3D), from the
/// next step.
pub(crate) fn set_piston_stress<W: CommandedWall>(
    walls: &mut [W],
    index: usize,
    stress: f64,
) -> Result<()> {
    finite("wall.piston.stress", stress)?;
    match wall(walls, index)?.parts().0 {
        WallKind::Piston { stress: s, .. } => {
            *s = stress;
            Ok(())
        }
        _ => Err(DemError::InvalidConfiguration(format!(
            "wall {index} is not a piston"
        ))),
    }
}

/// SHA-256 of the little-endian bit patterns of `values`, in order, as hex: a golden hash.
pub(crate) fn bit_hash(values: impl IntoIterator<Item = f64>) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    for x in values {
        h.update(x.to_bits().to_le_bytes());
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}
