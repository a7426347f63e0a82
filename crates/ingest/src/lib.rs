//! Vehicle logs in, aligned runs out (placeholder until the ingest issue lands).
//!
//! This crate will read MCAP and CSV logs as a pipeline file's channel maps describe them,
//! convert units at the boundary, refuse bad data with an error that names the file and the
//! channel, and produce one table per run on a uniform time grid.
