//! Identification of the sand and traction parameters against the full nonlinear model,
//! and validation of a fitted model against measured runs.
//!
//! [`lm`] is the bounded Levenberg–Marquardt least-squares solver that runs under argmin's
//! `Executor`, with the parallel finite-difference Jacobian; [`fit`] the windowed
//! output-error fit with its uncertainty; [`validate`] the free runs, spectra and on/off
//! reductions of SPEC §7. No IO: runs come in as [`sandvib_model::RunData`].

pub mod clock;
pub mod estimates;
pub mod fit;
pub mod kalman;
pub mod lm;
pub mod pem;
pub mod validate;

/// The solvers' error (argmin's), which the fit and the prediction-error functions return.
pub use argmin::core::Error as SolverError;

/// What validation can fail on. The fit reports through argmin's `Error`, whose solvers
/// and executor need it.
#[derive(Debug, thiserror::Error)]
pub enum IdentError {
    #[error("run `{run}` has no channel `{channel}`")]
    MissingChannel { run: String, channel: String },
    #[error(
        "run `{run}`: its grid of {rate} Hz is not a whole multiple of the control period {ts} s"
    )]
    Rate { run: String, rate: f64, ts: f64 },
    #[error(transparent)]
    Model(#[from] sandvib_model::ModelError),
}
