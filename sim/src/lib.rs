//! Simulated rigs: the drives follow the limit checker's own trajectories, the load cells read
//! a [`specimen::SpecimenModel`] through the inverse of their calibration. The kinematic
//! simulator fills the box with an analytic powder; the twin (crate `biax-twin`) with a DEM
//! packing, through the same [`specimen::SpecimenModel`].

pub mod kinematic;
pub mod loads;
pub mod powder;
pub mod specimen;

pub use kinematic::{KinematicRig, SimFaults, SimHandle, kinematic_rig};
