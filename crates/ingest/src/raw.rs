//! Raw channel samples as read from a log, and the data-quality checks every reader shares.

use crate::config::{Canonical, ChannelSpec, Gravity, IngestOptions};
use crate::error::{IngestError, Result};
use crate::quality::{self, ChannelQuality};
use crate::units;
use sandvib_model::{Mask, MaskReason, Warning, WarningCode};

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

/// A cleaned series and what was found in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Cleaned {
    pub series: CleanSeries,
    /// Masks and gaps on the clock of `series.t` (the caller moves them to the grid's).
    pub quality: ChannelQuality,
}

/// Checks and converts one raw series. `warnings` collects what was repaired.
///
/// Refused: no samples, time stepping back by more than `max_reorder`, one time with two
/// different values, too little left after masking (`min_valid`). Repaired with a warning:
/// small reordering (sorted), exact duplicates (dropped). Masked ([`crate::quality`]):
/// non-finite, out-of-range, clipped and stuck samples (dropped from the series) and gaps
/// longer than `max_gap`.
pub fn clean(
    log: LogContext<'_>,
    signal: Canonical,
    spec: &ChannelSpec,
    raw: RawSeries,
    warnings: &mut Vec<Warning>,
) -> Result<Cleaned> {
    let LogContext { file, t0_ns, opts } = log;
    let err = |message: String| IngestError::Channel {
        file: file.to_string(),
        channel: signal.name().to_string(),
        message,
    };
    if raw.time_ns.is_empty() {
        return Err(err("no samples".into()));
    }
    if raw.time_ns.len() > 1 && raw.time_ns.iter().all(|t| *t == raw.time_ns[0]) {
        return Err(err(format!(
            "all {} samples have the same timestamp (t = {:.6} s): the time source is not a clock",
            raw.time_ns.len(),
            (raw.time_ns[0] - t0_ns) as f64 * 1e-9
        )));
    }
    let read = raw.time_ns.len();
    let (dedup, reordered, dups) = ordered(raw, t0_ns, opts.max_reorder, &err)?;
    if reordered > 0 {
        warnings.push(
            Warning::new(
                WarningCode::SortedSamples,
                format!(
                    "{file}: channel `{}`: {reordered} sample(s) out of time order by at most {} s were sorted",
                    signal.name(),
                    opts.max_reorder
                ),
            )
            .channel(signal.name()),
        );
    }
    if dups > 0 {
        warnings.push(
            Warning::new(
                WarningCode::DuplicateSamples,
                format!(
                    "{file}: channel `{}`: {dups} exact duplicate sample(s) dropped",
                    signal.name()
                ),
            )
            .channel(signal.name()),
        );
    }
    let delay = spec.delay.seconds();
    let times: Vec<f64> = dedup
        .iter()
        .map(|(t, _)| (t - t0_ns) as f64 * 1e-9 - delay)
        .collect();
    let values: Vec<f64> = dedup.iter().map(|p| p.1).collect();
    // Flags and the torque request are commands, held and bounded by design.
    let measured = !signal.is_flag() && signal != Canonical::TorqueRequest;
    let bad = quality::find_bad(&times, &values, spec.range, measured);
    let mut masks = quality::masks_of(signal.name(), &times, &bad);
    let factor = units::factor(&spec.unit, signal.dimension()).map_err(err)?;
    let (t, v) = to_si(&times, &values, &bad, spec, factor);
    let span = times[times.len() - 1] - times[0];
    let gaps = gaps(&t, opts.max_gap, signal.name(), &mut masks);
    masks.sort_by(|a, b| a.start.total_cmp(&b.start));
    let masked: f64 = merged_length(&masks);
    if t.len() < 2 || span <= 0.0 || masked > (1.0 - opts.min_valid) * span {
        return Err(err(format!(
            "too little left to use: {:.3} s of its {:.3} s masked (more than {:.0} %, `min_valid` = {}): {}",
            masked,
            span,
            (1.0 - opts.min_valid) * 100.0,
            opts.min_valid,
            quality::describe(&masks)
        )));
    }
    let quality = ChannelQuality {
        channel: signal.name().to_string(),
        read,
        used: t.len(),
        sorted: reordered,
        duplicates: dups,
        gaps,
        masks,
    };
    Ok(Cleaned {
        series: CleanSeries { signal, t, v },
        quality,
    })
}

/// The samples not marked `bad`, in SI: the unit's `factor`, the map's scale and offset,
/// inverted where the map says so, gravity removed where the sensor includes it.
fn to_si<B>(
    times: &[f64],
    values: &[f64],
    bad: &[Option<B>],
    spec: &ChannelSpec,
    factor: f64,
) -> (Vec<f64>, Vec<f64>) {
    let sign = if spec.invert { -1.0 } else { 1.0 };
    let gravity = if spec.gravity == Gravity::Included {
        units::G
    } else {
        0.0
    };
    times
        .iter()
        .zip(values)
        .zip(bad)
        .filter(|(_, b)| b.is_none())
        .map(|((t, x), _)| {
            let si = (x * factor) * spec.scale + spec.offset;
            // Inversion first: an upside-down accelerometer reads −1 g at rest.
            (*t, sign * si - gravity)
        })
        .unzip()
}

/// Samples `(t_ns, value)` in time order, and how many were sorted and dropped as duplicates.
type Ordered = (Vec<(i64, f64)>, usize, usize);

/// The samples in time order (those out of order by at most `max_reorder` s sorted, a
/// clock going back further refused) with exact duplicates dropped (conflicting ones
/// refused), and how many of each.
fn ordered(
    raw: RawSeries,
    t0_ns: i64,
    max_reorder: f64,
    err: &dyn Fn(String) -> IngestError,
) -> Result<Ordered> {
    let max_back = (max_reorder * 1e9) as i64;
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
    }
    let mut dups = 0usize;
    let mut dedup: Vec<(i64, f64)> = Vec::with_capacity(pairs.len());
    for (t, v) in pairs {
        match dedup.last() {
            // NaN == NaN for this purpose: a repeated bad message is a duplicate too.
            Some(&(lt, lv)) if lt == t => {
                if lv != v && !(lv.is_nan() && v.is_nan()) {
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
    Ok((dedup, reordered, dups))
}

/// The gaps between kept samples at instants `t`: beyond `max_gap` s masked (added to
/// `masks`), beyond three sample intervals returned; none inside a mask.
fn gaps(t: &[f64], max_gap: f64, channel: &str, masks: &mut Vec<Mask>) -> Vec<(f64, f64)> {
    let interval = median_interval(t);
    let mut gaps = Vec::new();
    for w in t.windows(2) {
        let d = w[1] - w[0];
        let inside_mask = masks.iter().any(|m| m.start <= w[0] && m.end >= w[1]);
        if d > max_gap {
            if !inside_mask {
                masks.push(Mask {
                    channel: channel.to_string(),
                    reason: MaskReason::Gap,
                    start: w[0],
                    end: w[1],
                    samples: 0,
                });
            }
        } else if d > 3.0 * interval && !inside_mask {
            gaps.push((w[0], w[1]));
        }
    }
    gaps
}

/// Median sample interval, s (infinite for fewer than two samples). `align::median_dt` is
/// the same, but `align` imports this module.
fn median_interval(t: &[f64]) -> f64 {
    let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    sandvib_model::signal::median(&mut d).unwrap_or(f64::INFINITY)
}

/// The length of the union of the masks' spans, s.
fn merged_length(masks: &[Mask]) -> f64 {
    let mut spans: Vec<(f64, f64)> = masks.iter().map(|m| (m.start, m.end)).collect();
    spans.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut total = 0.0;
    let mut cur: Option<(f64, f64)> = None;
    for (a, b) in spans {
        match cur {
            Some((ca, cb)) if a <= cb => cur = Some((ca, cb.max(b))),
            Some((ca, cb)) => {
                total += cb - ca;
                cur = Some((a, b));
            }
            None => cur = Some((a, b)),
        }
    }
    if let Some((a, b)) = cur {
        total += b - a;
    }
    total
}
