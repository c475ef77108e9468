//! The run store (embedded SQLite): run documents, events, samples, audit log, export.
