//! biax-hardware: the model of the true biaxial shear tester and its backends.
//!
//! - [`types`]: plates, load cells, wrenches, axis states, samples (SI units, unit in every name);
//! - [`geometry`]: the box from the plate positions, stresses, void ratio;
//! - [`motion`] and [`limits`]: the trajectories plates follow and the checker that proves a
//!   command safe over its whole motion (travel, distances, box interlock, speed, acceleration);
//!   [`segments`]: checked motion sent to a drive of its own in bounded pieces;
//! - [`calibration`]: five-component load-cell calibrations with tares;
//! - [`description`]: rig description files (TOML) with provenance per value; its `[real]`
//!   section in [`description_real`];
//! - [`traits`]: `Axis`, `LoadCell`, `Rig`; [`composed`]: a `Rig` made of drives and cells;
//! - [`sim`]: the kinematic simulator;
//! - [`modbus`]: the real backend (Modbus drives and amplifiers) and simulated Modbus devices.

pub mod amplifier_stream;
pub mod calibration;
pub mod checked_file;
pub mod clock;
pub mod composed;
pub mod description;
pub mod description_real;
pub mod error;
pub mod geometry;
pub mod limits;
pub mod modbus;
pub mod motion;
pub mod segments;
pub mod sim;
pub mod supervisor;
pub mod traits;
pub mod types;

pub use clock::Clock;
pub use description::ValidRig;
pub use error::{Error, ErrorKind};
pub use traits::{Axis, LoadCell, Rig};
pub use types::*;
