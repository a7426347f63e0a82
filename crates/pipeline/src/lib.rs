//! The pipeline as a library: what `sandvib run` does, stage by stage (ingest → fit →
//! calibrate → validate → report), with every stage a function from typed inputs to a typed
//! result; the reports it writes (`fit.json`, `validation.json`, `summary.json`) as
//! `Serialize + Deserialize` types with JSON Schemas; and the CI gate (`check`) as a pure
//! function over them.
//!
//! Why a crate of its own: these are domain rules (what a fit report says, when a fit is
//! good enough for a calibration, what a verdict compares, what the gate checks), and they
//! had grown inside the binary as ad-hoc JSON that other commands read back by key. Here
//! nothing prints and nothing is written: progress goes to an [`Observer`], every output is
//! an [`Artifact`] handed to a [`run::Sink`], and the binary prints and writes.

pub mod check;
pub mod config;
pub mod data_quality;
pub mod days;
pub mod error;
pub mod generate;
pub mod inputs;
pub mod logs;
pub mod outputs;
pub mod progress;
pub mod run;
pub mod schema;
pub mod stage;
pub mod verdict;

pub use config::{Pipeline, PipelineFile};
pub use error::{PipelineError, Result};
pub use outputs::{FitReport, Summary, ValidationReport};
pub use progress::{Artifact, Obs, Observer};
pub use verdict::Verdict;

/// `sandvib X.Y.Z`, as every output names the tool that wrote it.
pub fn tool() -> String {
    format!("sandvib {}", env!("CARGO_PKG_VERSION"))
}
