//! Integration tests of the whole daemon and CLI: one test binary, one module per area.

mod common;

mod analysis;
mod api;
mod auth;
mod cli;
mod crash;
mod modbus;
mod real;
mod runs;
mod stream;
mod twin;
