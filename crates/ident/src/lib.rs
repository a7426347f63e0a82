//! Identification of the sand and traction parameters against the full nonlinear model.
//!
//! So far: [`lm`], the bounded Levenberg–Marquardt least-squares solver that runs under
//! argmin's `Executor`, and the parallel finite-difference Jacobian. The fit of the sample
//! runs, uncertainty and validation build on it (see ARCHITECTURE.md).

pub mod fit;
pub mod lm;
