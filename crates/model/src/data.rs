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
    /// Masked samples (non-finite, stuck, clipped, out of range) are not in it.
    pub samples: BTreeMap<String, Samples>,
    /// Spans of a channel whose grid values are not measurements (interpolated across
    /// dropped samples or a long gap): the checks and the windowed fit leave them out.
    pub masks: Vec<Mask>,
    /// The clock each channel was stamped by (an MCAP topic, an MDF 4 channel group, a CSV
    /// file): channels of one source share their time offset against the others.
    pub sources: BTreeMap<String, String>,
}

/// Why samples of a channel were left out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum MaskReason {
    /// NaN or ±Inf values.
    NonFinite,
    /// No samples for longer than the ingest's `max_gap`.
    Gap,
    /// The same value repeated while the signal should move (a stale CAN value).
    Stuck,
    /// Flat tops at the channel's extreme (a saturated sensor or logger range).
    Clipped,
    /// Outside the channel map's declared `range`.
    OutOfRange,
    /// A single sample far off both neighbours.
    Spike,
}

impl MaskReason {
    pub fn name(self) -> &'static str {
        match self {
            MaskReason::NonFinite => "non-finite",
            MaskReason::Gap => "gap",
            MaskReason::Stuck => "stuck",
            MaskReason::Clipped => "clipped",
            MaskReason::OutOfRange => "out of range",
            MaskReason::Spike => "spike",
        }
    }
}

/// One masked span of one channel, on the run's grid clock.
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    /// Canonical channel name.
    pub channel: String,
    pub reason: MaskReason,
    /// The good samples either side, s: grid points strictly between them are not
    /// measurements. At the run's ends, the first or last bad sample.
    pub start: f64,
    pub end: f64,
    /// Samples left out (0 for a gap).
    pub samples: usize,
}

impl Mask {
    /// Whether the grid time `t` lies in the span.
    pub fn covers(&self, t: f64) -> bool {
        t > self.start && t < self.end
    }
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

    /// Per grid point, whether `channel` measured there (not inside one of its masks).
    pub fn valid(&self, channel: &str) -> Vec<bool> {
        let mut ok = vec![true; self.t.len()];
        for m in self.masks.iter().filter(|m| m.channel == channel) {
            let a = self.t.partition_point(|t| *t <= m.start);
            let b = self.t.partition_point(|t| *t < m.end);
            for x in &mut ok[a..b.max(a)] {
                *x = false;
            }
        }
        ok
    }

    /// Whether any mask of `channel` overlaps the grid span `[a, b]` (s).
    pub fn masked_between(&self, channel: &str, a: f64, b: f64) -> bool {
        self.masks
            .iter()
            .any(|m| m.channel == channel && m.start < b && m.end > a)
    }
}
