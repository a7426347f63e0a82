//! The one error type of the model crate.

use crate::state::STATE_NAMES;

/// Everything that can go wrong in the model crate.
///
/// Every variant names the file, key or quantity that was wrong and the value found,
/// so that a message is actionable without a debugger.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A parameter or scenario text is not valid TOML.
    #[error("{origin}: not valid TOML: {message}")]
    Toml { origin: String, message: String },

    /// A key that the file format does not know.
    #[error("{origin}: unknown key `{key}` (known keys: {known})")]
    UnknownKey {
        origin: String,
        key: String,
        known: String,
    },

    /// A key that the file format requires is absent.
    #[error("{origin}: missing key `{key}` ({meaning}, {unit})")]
    MissingKey {
        origin: String,
        key: String,
        meaning: String,
        unit: String,
    },

    /// A key has a value of the wrong type, a non-finite value, or one outside its plausible range.
    #[error("{origin}: key `{key}` = {value}: {reason}")]
    BadValue {
        origin: String,
        key: String,
        value: String,
        reason: String,
    },

    /// The simulation produced a non-finite state.
    #[error("simulation went non-finite at t = {t:.6} s; state: {}", format_state(.state))]
    NonFinite { t: f64, state: [f64; 9] },

    /// A simulation or analysis option is invalid.
    #[error("invalid option `{name}` = {value}: {reason}")]
    BadOption {
        name: String,
        value: String,
        reason: String,
    },

    /// The linear-algebra backend failed (eigenvalue iteration did not converge).
    #[error("eigenvalue computation failed for {what}: {message}")]
    Eigen { what: String, message: String },

    /// A synthesized filter failed a check before it could be written.
    #[error("filter `{filter}` fails the {check} check: {detail}")]
    CheckFailed {
        filter: String,
        check: String,
        detail: String,
    },

    /// A transfer function cannot be factored into the second-order form of eq (12).
    #[error("cannot factor {what} into second-order factors: {reason}")]
    Degenerate { what: String, reason: String },
}

fn format_state(state: &[f64; 9]) -> String {
    STATE_NAMES
        .iter()
        .zip(state)
        .map(|(n, v)| format!("{n}={v:.6e}"))
        .collect::<Vec<_>>()
        .join(", ")
}

pub type Result<T, E = ModelError> = std::result::Result<T, E>;
