//! What identification fails on, typed: each error names the run, channel or parameter and
//! the value that was wrong, and keeps what caused it as its `source`.
//!
//! The solver runs under argmin's executor, whose error is `anyhow`-like: a problem's
//! [`IdentError`] travels through it and is recovered by type on the way out
//! (`IdentError::from_solver`), so the caller gets the variant the problem raised.

use sandvib_model::ModelError;

/// Why a fit, a clock profile or a replay failed.
#[derive(Debug, thiserror::Error)]
pub enum IdentError {
    #[error("run `{run}` has no channel `{channel}`")]
    MissingChannel { run: String, channel: String },
    #[error("no run has channel `{channel}`")]
    NoRunHasChannel { channel: String },
    #[error("run `{run}` needs motor_speed, wheel_speed and vehicle_speed for the window starts")]
    WindowSpeeds { run: String },
    #[error(
        "run `{run}`: its grid of {rate} Hz is not a whole multiple of the control period {ts} s"
    )]
    Rate { run: String, rate: f64, ts: f64 },
    #[error("run `{run}`, channel `{channel}`: too few samples ({samples}) to estimate its noise")]
    TooFewSamples {
        run: String,
        channel: String,
        samples: usize,
    },
    #[error("run `{run}`, channel `{channel}`: measurement noise {sigma} must be positive")]
    Noise {
        run: String,
        channel: String,
        sigma: f64,
    },
    /// A window of the output-error fit could not be simulated.
    #[error("run `{run}`, window at {t:.2} s, with {parameters}")]
    Window {
        run: String,
        t: f64,
        parameters: String,
        #[source]
        source: Box<ModelError>,
    },
    /// The prediction-error filter failed on a run at these parameters.
    #[error("run `{run}` with {parameters}")]
    Filter {
        run: String,
        parameters: String,
        #[source]
        source: FilterError,
    },
    #[error("no fit run {index}")]
    NoFitRun { index: usize },
    #[error("{free} free parameters: the prediction-error fit takes at most {max}")]
    TooManyFree { free: usize, max: usize },
    #[error("the start of `{name}` ({value}) is outside its bounds [{lower}, {upper}]")]
    StartOutsideBounds {
        name: String,
        value: f64,
        lower: f64,
        upper: f64,
    },
    #[error("no start of the fit ran")]
    NoStart,
    #[error("the fit produced no parameters")]
    NoParameters,
    #[error("the solver did not hand the problem back")]
    ProblemLost,
    #[error(transparent)]
    Solver(#[from] LmError),
    /// An error from argmin itself (its executor or observers), not from this crate.
    #[error("the solver failed")]
    Argmin {
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error(transparent)]
    Model(Box<ModelError>),
}

impl From<ModelError> for IdentError {
    fn from(e: ModelError) -> IdentError {
        IdentError::Model(Box::new(e))
    }
}

/// Why the prediction-error filter stopped on a run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error("the filter's state is not finite at t = {t:.3} s")]
    StateNotFinite { t: f64 },
    #[error("the innovation variance is not positive at t = {t:.3} s")]
    InnovationVariance { t: f64 },
}

/// What the Levenberg–Marquardt solver itself fails on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LmError {
    #[error("Levenberg-Marquardt needs an initial parameter vector")]
    NoStart,
    #[error("{params} parameters but {lower} lower and {upper} upper bounds")]
    Bounds {
        params: usize,
        lower: usize,
        upper: usize,
    },
    #[error("the solver's state has no {0}")]
    State(&'static str),
    #[error(
        "parameter {index} perturbed by {step:e} gave {got} residuals where the base has {base}"
    )]
    Residuals {
        index: usize,
        step: f64,
        got: usize,
        base: usize,
    },
}

impl IdentError {
    /// The error that came out of argmin's executor, as the variant that went in: an
    /// [`IdentError`] a problem raised or an [`LmError`] of the solver; anything else is
    /// argmin's own.
    pub(crate) fn from_solver(e: argmin::core::Error) -> IdentError {
        match e.downcast::<IdentError>() {
            Ok(ident) => ident,
            Err(e) => match e.downcast::<LmError>() {
                Ok(lm) => IdentError::Solver(lm),
                Err(e) => IdentError::Argmin { source: e.into() },
            },
        }
    }
}

/// `name = value, …` of a parameter vector, as errors name the point they failed at.
pub(crate) fn named_values<S: AsRef<str>>(names: &[S], values: &[f64]) -> String {
    names
        .iter()
        .zip(values)
        .map(|(n, v)| format!("{} = {v:e}", n.as_ref()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// An error and its sources, `: `-separated, as one line.
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut next = e.source();
    while let Some(s) = next {
        out.push_str(": ");
        out.push_str(&s.to_string());
        next = s.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error a problem raises comes back out of the solver as itself.
    #[test]
    fn a_problem_error_survives_the_solver() {
        let e = argmin::core::Error::from(IdentError::NoFitRun { index: 3 });
        assert!(matches!(
            IdentError::from_solver(e),
            IdentError::NoFitRun { index: 3 }
        ));
        let e = argmin::core::Error::from(LmError::NoStart);
        assert!(matches!(
            IdentError::from_solver(e),
            IdentError::Solver(LmError::NoStart)
        ));
        let e = argmin::core::Error::msg("observer failed");
        let IdentError::Argmin { source } = IdentError::from_solver(e) else {
            panic!("not argmin's own")
        };
        assert_eq!(source.to_string(), "observer failed");
    }
}
