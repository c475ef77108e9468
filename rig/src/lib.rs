//! biax-rig: the model of the true biaxial shear tester, which every backend and the protocols
//! build on. It depends on no other crate of ours.
//!
//! - [`types`]: plates, load cells, wrenches, axis states, samples (SI units, unit in every name);
//! - [`geometry`]: the box from the plate positions, stresses, void ratio;
//! - [`motion`] and [`limits`]: the trajectories plates follow and the checker that proves a
//!   command safe over its whole motion (travel, distances, box interlock, speed, acceleration);
//!   [`segments`]: checked motion sent to a drive of its own in bounded pieces;
//! - [`calibration`]: five-component load-cell calibrations with tares;
//! - [`description`]: rig description files (TOML) with provenance per value; a backend's own
//!   section (`[twin]`, `[real]`) is parsed and checked by the backend's crate through
//!   [`section`] (a part of [`description`]);
//! - [`traits`]: `Axis`, `LoadCell`, `Rig`; [`composed`]: a `Rig` made of drives and cells;
//! - [`supervisor`]: the safety supervisor around any `Rig`.
//!
//! The backends: `biax-sim` (the kinematic simulator), `biax-twin` (the DEM twin) and
//! `biax-modbus` (real drives and amplifiers).

pub mod calibration;
pub mod clock;
pub mod composed;
pub mod description;
pub mod error;
pub mod geometry;
pub mod limits;
pub mod motion;
pub mod provenance;
pub mod segments;
pub mod supervisor;
pub mod traits;
pub mod types;

pub use clock::Clock;
pub use description::{ValidRig, section};
pub use error::{Error, ErrorKind};
pub use traits::{Axis, LoadCell, Rig};
pub use types::*;
