//! Integration tests of the whole daemon and CLI: one test binary, one module per area.

mod api;
mod cli;
