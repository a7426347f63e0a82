//! Raw channel samples as read from a log, and the data-quality checks every reader shares.

use crate::config::{Canonical, ChannelSpec, Gravity, IngestOptions};
use crate::error::{IngestError, Result};
use crate::units;

/// One canonical signal's samples before alignment: times in ns since the epoch (or the log's
/// own zero), values in the log's unit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawSeries {
    pub time_ns: Vec<i64>,
    pub values: Vec<f64>,
}

/// A signal after the checks: sorted, converted to SI, delay-compensated, times in s
/// relative to the run's start.
#[derive(Debug, Clone, PartialEq)]
pub struct CleanSeries {
    pub signal: Canonical,
    pub t: Vec<f64>,
    pub v: Vec<f64>,
}

/// The log a series comes from, as [`clean`] needs it.
#[derive(Debug, Clone, Copy)]
pub struct LogContext<'a> {
    /// The file, for messages.
    pub file: &'a str,
    /// Run time zero, ns.
    pub t0_ns: i64,
    pub opts: &'a IngestOptions,
}

/// Checks and converts one raw series. `warnings` collects what was repaired.
///
/// Refused: no samples, a non-finite value, time stepping back by more than
/// `max_reorder`, one time with two different values, a gap longer than `max_gap`.
/// Repaired with a warning: small reordering (sorted), exact duplicates (dropped).
pub fn clean(
    log: LogContext<'_>,
    signal: Canonical,
    spec: &ChannelSpec,
    raw: RawSeries,
    warnings: &mut Vec<String>,
) -> Result<CleanSeries> {
    let LogContext { file, t0_ns, opts } = log;
    let err = |message: String| IngestError::Channel {
        file: file.to_string(),
        channel: signal.name().to_string(),
        message,
    };
    if raw.time_ns.is_empty() {
        return Err(err("no samples".into()));
    }
    if let Some(i) = raw.values.iter().position(|v| !v.is_finite()) {
        return Err(err(format!(
            "non-finite value {} at t = {:.6} s",
            raw.values[i],
            (raw.time_ns[i] - t0_ns) as f64 * 1e-9
        )));
    }
    if raw.time_ns.len() > 1 && raw.time_ns.iter().all(|t| *t == raw.time_ns[0]) {
        return Err(err(format!(
            "all {} samples have the same timestamp (t = {:.6} s): the time source is not a clock",
            raw.time_ns.len(),
            (raw.time_ns[0] - t0_ns) as f64 * 1e-9
        )));
    }
    let max_back = (opts.max_reorder * 1e9) as i64;
    let mut reordered = 0usize;
    let mut latest = raw.time_ns[0];
    for (i, &t) in raw.time_ns.iter().enumerate().skip(1) {
        if t < latest {
            if latest - t > max_back {
                return Err(err(format!(
                    "timestamps go backwards by {:.6} s at sample {i} (t = {:.6} s after {:.6} s)",
                    (latest - t) as f64 * 1e-9,
                    (t - t0_ns) as f64 * 1e-9,
                    (latest - t0_ns) as f64 * 1e-9
                )));
            }
            reordered += 1;
        }
        latest = latest.max(t);
    }
    let mut pairs: Vec<(i64, f64)> = raw.time_ns.into_iter().zip(raw.values).collect();
    if reordered > 0 {
        pairs.sort_by_key(|p| p.0);
        warnings.push(format!(
            "{file}: channel `{}`: {reordered} sample(s) out of time order by at most {} s were sorted",
            signal.name(),
            opts.max_reorder
        ));
    }
    let mut dups = 0usize;
    let mut dedup: Vec<(i64, f64)> = Vec::with_capacity(pairs.len());
    for (t, v) in pairs {
        match dedup.last() {
            Some(&(lt, lv)) if lt == t => {
                if lv != v {
                    return Err(err(format!(
                        "duplicate timestamp t = {:.6} s with different values {lv} and {v}",
                        (t - t0_ns) as f64 * 1e-9
                    )));
                }
                dups += 1;
            }
            _ => dedup.push((t, v)),
        }
    }
    if dups > 0 {
        warnings.push(format!(
            "{file}: channel `{}`: {dups} exact duplicate sample(s) dropped",
            signal.name()
        ));
    }
    let max_gap = (opts.max_gap * 1e9) as i64;
    if let Some(w) = dedup.windows(2).find(|w| w[1].0 - w[0].0 > max_gap) {
        return Err(err(format!(
            "gap of {:.3} s from t = {:.6} s (longer than max_gap = {} s)",
            (w[1].0 - w[0].0) as f64 * 1e-9,
            (w[0].0 - t0_ns) as f64 * 1e-9,
            opts.max_gap
        )));
    }
    let factor = units::factor(&spec.unit, signal.dimension()).map_err(err)?;
    let sign = if spec.invert { -1.0 } else { 1.0 };
    let gravity = if spec.gravity == Gravity::Included {
        units::G
    } else {
        0.0
    };
    let delay = spec.delay;
    let (t, v) = dedup
        .into_iter()
        .map(|(t, x)| {
            let si = (x * factor) * spec.scale + spec.offset;
            // Inversion first: an upside-down accelerometer reads −1 g at rest.
            ((t - t0_ns) as f64 * 1e-9 - delay, sign * si - gravity)
        })
        .unzip();
    Ok(CleanSeries { signal, t, v })
}
