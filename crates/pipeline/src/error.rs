//! The pipeline's errors. Each names the file, run, channel or parameter and the value that
//! was wrong; [`PipelineError::Context`] says what the pipeline was doing when a library
//! crate's error happened, so that the binary can print the whole chain.

use std::path::PathBuf;

/// An error of the pipeline library.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A fit run's speed channel fitted worse than the calibration requires.
    #[error(
        "{origin}: run `{run}` channel `{channel}` has fit {fit_percent:.2} %, below the required {min} %; no calibration is written"
    )]
    FitBelowGate {
        origin: String,
        run: String,
        channel: String,
        fit_percent: f64,
        min: f64,
    },
    /// A run's channel disagrees with a redundant one by more than physics allows (a unit,
    /// scale, gravity or sign slip): no fit proceeds on it.
    #[error("run `{run}` ({log}): channel `{channel}`: {message}; fix the channel map")]
    DataFault {
        run: String,
        log: String,
        channel: String,
        message: String,
    },
    /// The model does not explain a fit run's channel as it explains the other runs'.
    #[error(
        "{origin}: the model does not explain run `{run}` channel `{channel}` as it explains the other fit runs' (innovations {std_ratio:.2}× their median std, Ljung–Box {ljung_box_ratio:.1}×): a fault the data checks did not find, or a run unlike the others; no calibration is written"
    )]
    Unexplained {
        origin: String,
        run: String,
        channel: String,
        std_ratio: f64,
        ljung_box_ratio: f64,
    },
    /// A report could not be read as its type.
    #[error("{origin}: not a sandvib {what}: {source}")]
    Parse {
        origin: String,
        what: &'static str,
        #[source]
        source: serde_json::Error,
    },
    /// An input file could not be read.
    #[error("cannot read {}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A TOML file (pipeline, baseline) is not what it must be.
    #[error("{origin}: {what}")]
    Toml {
        origin: String,
        what: &'static str,
        #[source]
        source: Box<toml::de::Error>,
    },
    /// An output could not be written.
    #[error("cannot write {path}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// A value of an input is not allowed; the message names it.
    #[error("{origin}: {message}")]
    Invalid { origin: String, message: String },
    #[error(transparent)]
    Model(#[from] sandvib_model::ModelError),
    #[error(transparent)]
    Ident(#[from] sandvib_ident::IdentError),
    #[error(transparent)]
    Ingest(#[from] sandvib_ingest::IngestError),
    #[error(transparent)]
    Calib(#[from] sandvib_calib::CalibError),
    #[error(transparent)]
    Report(#[from] sandvib_report::ReportError),
    /// Identification (a fit, a clock profile, a surface track) failed while doing `what`.
    #[error("{what}")]
    Identification {
        what: String,
        #[source]
        source: sandvib_ident::IdentError,
    },
    /// What the pipeline was doing when `source` happened.
    #[error("{context}")]
    Context {
        context: String,
        #[source]
        source: Box<PipelineError>,
    },
}

/// `Result` of the pipeline.
pub type Result<T, E = PipelineError> = std::result::Result<T, E>;

impl PipelineError {
    /// An [`PipelineError::Invalid`] error.
    pub fn invalid(origin: impl std::fmt::Display, message: impl Into<String>) -> Self {
        PipelineError::Invalid {
            origin: origin.to_string(),
            message: message.into(),
        }
    }
}

/// Turns an identification error into [`PipelineError::Identification`], with what was
/// being done.
pub fn identifying(
    what: impl Into<String>,
) -> impl FnOnce(sandvib_ident::IdentError) -> PipelineError {
    let what = what.into();
    move |source| PipelineError::Identification { what, source }
}

/// Adds what the pipeline was doing to an error, as `anyhow`'s `with_context` does in the
/// binary.
pub trait Context<T> {
    fn context_of<C: Into<String>>(self, what: impl FnOnce() -> C) -> Result<T>;
}

impl<T, E: Into<PipelineError>> Context<T> for std::result::Result<T, E> {
    fn context_of<C: Into<String>>(self, what: impl FnOnce() -> C) -> Result<T> {
        self.map_err(|e| PipelineError::Context {
            context: what().into(),
            source: Box::new(e.into()),
        })
    }
}
