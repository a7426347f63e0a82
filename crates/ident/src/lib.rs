//! Identification of the sand and traction parameters against the full nonlinear model,
//! and replays of a fitted model against measured runs. No IO: runs come in as
//! [`sandvib_model::RunData`], settings as values.
//!
//! - [`settings`]: what a fit takes (runs, settings, progress); [`estimates`]: what it gives
//!   (estimate, intervals and how they were made, typed warnings, the likelihood's report);
//!   [`uncertainty`]: intervals and correlations from a covariance, for both methods.
//! - [`pem`]: the default estimator, maximum likelihood with an extended Kalman filter that
//!   tracks the surface; [`output_error`]: the windowed output-error fit.
//! - [`lm`]: the bounded Levenberg–Marquardt solver (an argmin `Solver`) and the parallel
//!   finite-difference Jacobian; [`kalman`]: the filter's covariance arithmetic.
//! - [`clock`]: each source's clock offset from the likelihood.
//! - [`replay`]: free runs of a measured run, spectra and on/off reductions (SPEC §7).
//! - [`error`]: what any of it fails on.

pub mod clock;
pub mod error;
pub mod estimates;
pub mod kalman;
pub mod lm;
pub mod output_error;
pub mod pem;
pub mod replay;
pub mod settings;
pub mod uncertainty;

pub use error::{FilterError, IdentError, LmError};
pub use estimates::{FitResult, IntervalMethod, StartResult};
pub use sandvib_model::{Warning, WarningCode};
pub use settings::{FitRun, FitSettings, Loss, Method, Progress, ProgressFn};
