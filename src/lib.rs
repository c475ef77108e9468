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
pub mod http_error;
pub mod metrics;
pub mod realtime;
pub mod rig_file;
pub mod role;
pub mod store;
pub mod stream;
pub mod twin;
pub mod web;

// The API's description is part of the API; this keeps its short path.
pub use api::openapi;
