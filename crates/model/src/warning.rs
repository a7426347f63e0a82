//! A warning as data: a stable `code` a script or the CI gate can key on, what it concerns
//! (run, channel, parameters) and the sentence a person reads.
//!
//! Why here: ingest (what a log needed repaired) and ident (what a fit could not determine)
//! both warn, and the pipeline reports both in one list; this is the one crate below both.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// What a warning is about. The `snake_case` names are stable: `fit.json`, the gate's
/// `fail_on` and `history` use them.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum WarningCode {
    /// The innovations (or residuals) of a channel are not white. No longer written (it
    /// fired on every fit; [`WarningCode::SurfaceMismatch`] says what it could not): kept
    /// so that older `fit.json` files read.
    NotWhite,
    /// A parameter ended at one of its bounds: the estimate is the bound's.
    AtBound,
    /// Two parameters correlated beyond [`CORRELATION_LIMIT`].
    Correlated,
    /// The data do not determine a parameter or a split of parameters (a singular
    /// information, the static sinkage's split at one load).
    NotDetermined,
    /// A 95 % interval wider than its limit (±50 % of the estimate for the likelihood).
    WideInterval,
    /// A refit the intervals rely on failed; they do not hold that case.
    RefitFailed,
    /// A log file cut short, read to its last complete record.
    CutFile,
    /// A run joined from several files.
    JoinedFiles,
    /// Samples out of time order, sorted.
    SortedSamples,
    /// Exact duplicate samples, dropped.
    DuplicateSamples,
    /// Samples of a channel masked (bad values, gaps) and left out of the fit.
    Masked,
    /// A source's clock offset estimated and compensated.
    ClockOffset,
    /// A fit run whose innovations stand out from the other runs': the model does not
    /// explain it as it explains them.
    Unexplained,
    /// A vehicle value the data estimate far (beyond three tolerances) from its file's
    /// value, or one whose file value the logs contradict (the rolling radius).
    VehicleValue,
    /// A richer surface model the data ask for would move a model parameter beyond its
    /// standard error: the surface model may not be the course's.
    SurfaceMismatch,
    /// The fit runs' own static levels scatter about the loads' line beyond their errors:
    /// the course gives each run a level of its own (waves longer than the runs), so the
    /// static sinkage at each load, and a0 and a1, are known only to the widened intervals.
    LevelsScatter,
}

/// The correlation beyond which two estimates are said to be correlated, and a0 and a1 too
/// close to split (the static split): the one threshold of both.
pub const CORRELATION_LIMIT: f64 = 0.95;

impl WarningCode {
    /// Every code, in declaration order.
    pub const ALL: [WarningCode; 16] = [
        WarningCode::NotWhite,
        WarningCode::AtBound,
        WarningCode::Correlated,
        WarningCode::NotDetermined,
        WarningCode::WideInterval,
        WarningCode::RefitFailed,
        WarningCode::CutFile,
        WarningCode::JoinedFiles,
        WarningCode::SortedSamples,
        WarningCode::DuplicateSamples,
        WarningCode::Masked,
        WarningCode::ClockOffset,
        WarningCode::Unexplained,
        WarningCode::VehicleValue,
        WarningCode::SurfaceMismatch,
        WarningCode::LevelsScatter,
    ];

    /// The stable name (`not_white`, …), as serialized.
    pub fn as_str(self) -> &'static str {
        match self {
            WarningCode::NotWhite => "not_white",
            WarningCode::AtBound => "at_bound",
            WarningCode::Correlated => "correlated",
            WarningCode::NotDetermined => "not_determined",
            WarningCode::WideInterval => "wide_interval",
            WarningCode::RefitFailed => "refit_failed",
            WarningCode::CutFile => "cut_file",
            WarningCode::JoinedFiles => "joined_files",
            WarningCode::SortedSamples => "sorted_samples",
            WarningCode::DuplicateSamples => "duplicate_samples",
            WarningCode::Masked => "masked",
            WarningCode::ClockOffset => "clock_offset",
            WarningCode::Unexplained => "unexplained",
            WarningCode::VehicleValue => "vehicle_value",
            WarningCode::SurfaceMismatch => "surface_mismatch",
            WarningCode::LevelsScatter => "levels_scatter",
        }
    }
}

impl std::fmt::Display for WarningCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One warning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Warning {
    pub code: WarningCode,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel: Option<String>,
    /// The parameters it concerns, by name.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub parameters: Vec<String>,
    pub message: String,
}

impl Warning {
    /// A warning of `code` with its sentence and nothing else named.
    pub fn new(code: WarningCode, message: impl Into<String>) -> Warning {
        Warning {
            code,
            run: None,
            channel: None,
            parameters: Vec::new(),
            message: message.into(),
        }
    }

    pub fn run(mut self, run: impl Into<String>) -> Warning {
        self.run = Some(run.into());
        self
    }

    pub fn channel(mut self, channel: impl Into<String>) -> Warning {
        self.channel = Some(channel.into());
        self
    }

    pub fn parameters<S: Into<String>>(mut self, names: impl IntoIterator<Item = S>) -> Warning {
        self.parameters = names.into_iter().map(Into::into).collect();
        self
    }
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The serialized code is the stable name, for every code; and ALL has every code once.
    #[test]
    fn codes_serialize_as_their_stable_names() {
        for c in WarningCode::ALL {
            let s = serde_json::to_string(&c).unwrap();
            assert_eq!(s, format!("\"{}\"", c.as_str()));
        }
        let mut all = WarningCode::ALL.to_vec();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), WarningCode::ALL.len());
    }
}
