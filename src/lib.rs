//! biax: the control and acquisition daemon of the true biaxial shear tester, and its CLI.
//!
//! `main.rs` is thin; everything it runs lives here so tests can drive it.

pub mod api;
pub mod cli;
pub mod daemon;
pub mod rig_task;
pub mod store;
