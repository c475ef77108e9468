//! biax: the control and acquisition daemon of the true biaxial shear tester, and its CLI.
//!
//! `main.rs` is thin; everything it runs lives here so tests can drive it.

pub mod analysis;
pub mod api;
pub mod audit;
pub mod auth;
pub mod cli;
pub mod config;
pub mod control;
pub mod daemon;
pub mod metrics;
pub mod openapi;
pub mod realtime;
pub mod rig_file;
pub mod store;
pub mod stream;
pub mod twin;
pub mod web;
