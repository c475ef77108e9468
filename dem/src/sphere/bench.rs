//! (bench: below)
