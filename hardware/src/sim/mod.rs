//! Simulated rigs: the kinematic simulator (trapezoidal motion, an analytic powder) and, later,
//! the DEM-backed twin.

pub mod kinematic;
pub mod loads;
pub mod powder;

pub use kinematic::{KinematicRig, SimFaults, SimHandle, kinematic_rig};
