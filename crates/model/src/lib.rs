//! The physics and the mathematics of sandvib, with no IO.
//!
//! This crate holds the paper's vehicle on dry sand (SPEC §2–§4): the typed parameter sets
//! and their file format ([`params`]), the full nonlinear model and its fixed-step
//! simulation ([`sim`]), the sand surface disturbance ([`surface`]), run scenarios
//! ([`scenario`]), and the linear plant `G_p(s)` with its eq (12) factors ([`linear`]).
//!
//! It reads no files and knows nothing of data frames: callers pass text and numbers in and
//! get numbers out, so the same code serves the CLI, identification and the tests.

pub mod control;
pub mod data;
pub mod dual;
pub mod error;
pub mod linear;
pub mod params;
pub mod poly;
pub mod rng;
pub mod scenario;
pub mod signal;
pub mod sim;
pub mod state;
pub mod surface;
pub mod text;
pub mod tolerance;
pub mod warning;

pub use data::{Mask, MaskReason, RunData, Samples};
pub use error::{ModelError, Result};
pub use linear::{Factored, Gp, Mode, Region};
pub use params::{ParamId, Params, Sand, Vehicle};
pub use sim::{Aux, Plant, Simulator, State, Trajectory};
pub use surface::{Spacing, Surface, SurfaceSpec};
pub use tolerance::{ToleranceOrigin, Tolerances};
pub use warning::{Warning, WarningCode};
