//! Identification, controller synthesis and validation (placeholder until those issues land).
//!
//! This crate will fit the sand and traction parameters against the full nonlinear model
//! with argmin, report their uncertainty, synthesize the vibration controller and validate it.
