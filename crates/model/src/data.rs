//! Measured runs as plain vectors: what ingest produces and identification consumes.
//!
//! A run is a table on a uniform time grid, one column per canonical signal, SI units.
//! It is defined here, with no data-frame type, so that identification can use runs
//! without depending on the ingest crate's polars.

use std::collections::BTreeMap;

/// One aligned run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunData {
    /// The run's name in the pipeline file.
    pub name: String,
    /// Time of the first grid point, ns since the epoch (or the log's own zero).
    pub t0_ns: i64,
    /// Grid rate, Hz.
    pub rate: f64,
    /// Time since the first grid point, s.
    pub t: Vec<f64>,
    /// Signals by canonical name (`motor_speed`, …), SI units, same length as `t`.
    pub signals: BTreeMap<String, Vec<f64>>,
    /// The same signals at the instants the logger sampled them (after the unit conversion
    /// and delay compensation, before any filtering or interpolation), time on the grid's
    /// clock. The prediction-error fit takes each measurement at its own instant, so that no
    /// interpolated (and so correlated) noise enters its likelihood. Empty when unknown.
    pub samples: BTreeMap<String, Samples>,
}

/// One signal's samples at the logger's own instants.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Samples {
    /// s, on the run's grid clock (0 at the first grid point; samples before it are negative).
    pub t: Vec<f64>,
    pub v: Vec<f64>,
}

impl RunData {
    pub fn signal(&self, name: &str) -> Option<&[f64]> {
        self.signals.get(name).map(Vec::as_slice)
    }

    /// A channel to change in place, for example to inject a fault in a test.
    pub fn signal_mut(&mut self, name: &str) -> Option<&mut [f64]> {
        self.signals.get_mut(name).map(Vec::as_mut_slice)
    }

    /// The samples of `name` at the logger's instants, when known.
    pub fn samples(&self, name: &str) -> Option<&Samples> {
        self.samples.get(name).filter(|s| !s.t.is_empty())
    }

    pub fn duration(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }
}
