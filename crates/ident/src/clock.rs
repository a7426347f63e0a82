//! Clocks: each source's time offset against the powertrain's, from the likelihood itself.
//!
//! Loggers stamp topics with their own clocks; one stamped 40 ms late against the CAN
//! topics gave a confidently wrong fit (e0 −51 %, tau_kt +18 %) that passed every check. The
//! prediction-error likelihood knows the clock: on that case the final negative
//! log-likelihood over the offset had a sharp minimum at the true 40 ms (±10 ms cost about
//! 6 500), where every estimate equals the clean fit's. So at the fit's estimate, for every
//! fit run and every source (MCAP topic, MDF 4 group) other than the motor torque's (the
//! model's input, the reference clock), this module profiles the run's likelihood over that
//! source's offset: a coarse grid (0, ±[`COARSE`], ±2 [`COARSE`]), then ±[`STEP`] around
//! its best point and a parabola when the minimum lies between them, a walk downhill and a
//! golden-section search when it does not. Each evaluation reads [`PROFILE_SPAN`] of the
//! run. The pipeline compensates
//! an offset beyond the tolerance (or one the channel map asks to estimate) and fits again.
//!
//! The interval is the likelihood's curvature (`1/√(d²NLL/dδ²)`), which is sharp (the
//! issue's measurement, ±10 ms costing about 6 500, puts σ near 0.1 ms), with a floor of
//! [`MIN_HALF_WIDTH`]: the innovations are not white, so the curvature alone overstates
//! what the data know.

use crate::error::IdentError;
use crate::pem::{CHANNELS, PemProblem, PemSettings};
use crate::settings::{FitRun, FitSettings};

/// The fine step of the profile, s.
pub const STEP: f64 = 0.005;
/// The coarse grid's step, s: the profile is first evaluated at ±1 and ±2 of these, so that
/// a minimum away from zero is found even where the estimate, fitted on the offset data,
/// has put a local minimum of its own near zero (on the open fault set's knuckle stamped
/// 25 ms late, the walk downhill from zero at the biased estimate went to −21 ms).
pub const COARSE: f64 = 0.02;
/// How much of a run the profile reads after the burn-in and the largest offset, s: the
/// filter pass stops there, so each evaluation costs a fraction of a pass.
pub const PROFILE_SPAN: f64 = 6.0;
/// The floor of an offset's 95 % half-width, s.
pub const MIN_HALF_WIDTH: f64 = 0.002;
/// The precision of the search, s.
const PRECISION: f64 = 2.5e-4;
/// A source asked for, or compensated already, is compensated (again) when its offset is
/// beyond this, s: the search's precision. Twice it (0.5 ms) left the open fault set's
/// knuckle, stamped 25 ms late, 0.41 ms off after its first compensation (24.6 ms, at the
/// estimate fitted on the offset data), and the same run's body IMU, sampled at the same
/// instants, with a Ljung–Box statistic 26 times the other runs' (`explained`); compensated
/// again, it is aligned to 25.0 ms.
const REFINE_BEYOND: f64 = PRECISION;

/// How the offsets are checked.
#[derive(Debug, Clone)]
pub struct ClockSettings {
    /// An offset beyond this is compensated (the fit is redone on aligned data), s.
    pub tolerance: f64,
    /// The largest offset searched, s; a minimum at it is refused as beyond the search.
    pub max_offset: f64,
    /// `(run, channel)` whose source the channel map asks to estimate (`delay =
    /// "estimate"`): compensated whatever its size.
    pub estimate: Vec<(String, String)>,
}

/// One source's offset in one run.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceOffset {
    pub run: String,
    /// The source (topic or group) and the likelihood channels it stamps.
    pub source: String,
    pub channels: Vec<String>,
    /// How much the source lags the powertrain clock, s (positive: stamped late).
    pub offset: f64,
    pub ci95: (f64, f64),
    /// How much the likelihood improves from offset 0 to the estimate.
    pub nll_gain: f64,
    /// Whether it is to be compensated: beyond the tolerance, or asked for.
    pub compensate: bool,
    /// Whether the minimum was at the end of the search (no estimate).
    pub at_limit: bool,
    /// Whether the data say the clock is off at all: compensated, or its interval widened
    /// for every source checked on the day ([`FOUND_LEVEL`]) excludes zero.
    pub found: bool,
}

/// The chance, over every source of every fit run checked together, that an offset is said
/// to be found where no clock is off (Bonferroni: each source's interval at `1 −
/// FOUND_LEVEL / m` for `m` sources).
///
/// Why not each source's own 95 % interval: the sample set's seven fit runs with four
/// sources each make 28 of them, and one excludes zero by chance on three days in four
/// (`1 − 0.95²⁸`). There (every clock exact but for the GNSS latency the channel map states)
/// the first run's GNSS read 2.6 ms [0.1, 5.2] once the fit's vehicle values were screened
/// together; the family's interval there is ±4.1 ms.
pub const FOUND_LEVEL: f64 = 0.05;

/// The offsets of every non-reference source of every run at `values` (the free
/// parameters' estimate; `pem`'s surface model taken as fixed, at the estimate).
/// `sources[r]` maps run `r`'s channels to their source.
pub fn offsets(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    values: &[f64],
    settings: &ClockSettings,
) -> Result<Vec<SourceOffset>, IdentError> {
    let problem = PemProblem::new(runs, fit, pem)?;
    let mut jobs = Vec::new();
    for (ri, run) in runs.iter().enumerate() {
        let d = &run.data;
        let Some(reference) = d.sources.get("motor_torque") else {
            continue;
        };
        let mut by_source: std::collections::BTreeMap<&str, Vec<&str>> = Default::default();
        for ch in CHANNELS {
            if !pem.channels.iter().any(|c| c == ch) || d.samples(ch).is_none() {
                continue;
            }
            match d.sources.get(ch) {
                Some(s) if s != reference => by_source.entry(s.as_str()).or_default().push(ch),
                _ => {}
            }
        }
        let start = pem.burn_in + settings.max_offset + 0.05;
        let window = (
            start,
            (start + PROFILE_SPAN).min(d.duration() - settings.max_offset - 0.05),
        );
        if window.1 - window.0 < 1.0 {
            continue;
        }
        for (source, chans) in by_source {
            jobs.push((ri, source.to_string(), chans, window));
        }
    }
    use rayon::prelude::*;
    jobs.par_iter()
        .map(|(ri, source, chans, window)| {
            // An offset at which the filter diverges is as unlikely as can be, not an error.
            let f = |d: f64| -> Result<f64, IdentError> {
                Ok(problem
                    .run_nll_shifted(values, *ri, chans, d, *window)
                    .unwrap_or(f64::INFINITY))
            };
            let (offset, curvature, gain, at_limit) = profile(f, settings.max_offset)?;
            let half = if curvature > 0.0 {
                (1.96 / curvature.sqrt()).max(MIN_HALF_WIDTH)
            } else {
                f64::INFINITY
            };
            let run = runs[*ri].data.name.clone();
            let asked = settings
                .estimate
                .iter()
                .any(|(r, c)| *r == run && chans.contains(&c.as_str()));
            Ok(SourceOffset {
                run,
                source: source.clone(),
                channels: chans.iter().map(|c| c.to_string()).collect(),
                offset,
                ci95: (offset - half, offset + half),
                nll_gain: gain,
                compensate: !at_limit
                    && offset.abs()
                        > if asked {
                            REFINE_BEYOND
                        } else {
                            settings.tolerance
                        },
                at_limit,
                found: false,
            })
        })
        .collect::<Result<Vec<_>, IdentError>>()
        .map(found)
}

/// The offsets with [`SourceOffset::found`] set: compensated, at the search's limit, or
/// beyond their interval widened to the family of all of them ([`FOUND_LEVEL`]).
fn found(mut offsets: Vec<SourceOffset>) -> Vec<SourceOffset> {
    let z =
        crate::uncertainty::normal_upper_quantile(0.5 * FOUND_LEVEL / offsets.len().max(1) as f64);
    for o in &mut offsets {
        let sigma = 0.5 * (o.ci95.1 - o.ci95.0) / 1.96;
        o.found = o.compensate || o.at_limit || (sigma.is_finite() && o.offset.abs() > z * sigma);
    }
    offsets
}

/// The minimum of `f` over `[-max, max]` near 0: (its place, the curvature there, `f(0)`
/// less the minimum, whether it lies at the limit).
fn profile(
    f: impl Fn(f64) -> Result<f64, IdentError>,
    max: f64,
) -> Result<(f64, f64, f64, bool), IdentError> {
    let h = STEP;
    let f0 = f(0.0)?;
    // The coarse grid: the best of 0, ±COARSE, ±2 COARSE is where the fine search starts.
    let mut centre = (0.0, f0);
    for x in [-2.0 * COARSE, -COARSE, COARSE, 2.0 * COARSE] {
        if x.abs() <= max {
            let fx = f(x)?;
            if fx < centre.1 {
                centre = (x, fx);
            }
        }
    }
    let (c0, fc0) = centre;
    let (fm, fp) = (f(c0 - h)?, f(c0 + h)?);
    if fc0 <= fm && fc0 <= fp {
        let (x, c) = parabola(h, fm, fc0, fp);
        let fx = fc0 - 0.25 * (fp - fm) * x / h;
        return Ok((c0 + x, c, (f0 - fx).max(0.0), false));
    }
    // Walk downhill from there, doubling the step, until the likelihood rises again.
    let dir = if fp < fm { 1.0 } else { -1.0 };
    let mut a: f64 = c0;
    let (mut b, mut fb) = (c0 + dir * h, fp.min(fm));
    let mut step = h;
    loop {
        step *= 2.0;
        let c = (b + dir * step).clamp(-max, max);
        let fc = f(c)?;
        if fc >= fb {
            // The minimum lies in [a, c]: golden section.
            let (x, fx) = golden(&f, a.min(c), a.max(c), (b, fb))?;
            let d = (0.5 * (c - a).abs()).min(h);
            let (fl, fr) = (f(x - d)?, f(x + d)?);
            let (_, curv) = parabola(d, fl, fx, fr);
            return Ok((x, curv, f0 - fx, false));
        }
        if c.abs() >= max {
            return Ok((c, 0.0, f0 - fc, true));
        }
        (a, b, fb) = (b, c, fc);
    }
}

/// The vertex of the parabola through `(-h, fm), (0, f0), (h, fp)` and its curvature.
fn parabola(h: f64, fm: f64, f0: f64, fp: f64) -> (f64, f64) {
    let c = (fm - 2.0 * f0 + fp) / (h * h);
    if c <= 0.0 {
        return (0.0, 0.0);
    }
    let x = -(fp - fm) / (2.0 * h * c);
    (x.clamp(-h, h), c)
}

/// Golden-section search of `f` on `[lo, hi]`, knowing an inner point; to [`PRECISION`].
fn golden(
    f: &impl Fn(f64) -> Result<f64, IdentError>,
    mut lo: f64,
    mut hi: f64,
    known: (f64, f64),
) -> Result<(f64, f64), IdentError> {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut f1, mut f2) = (f(x1)?, f(x2)?);
    while hi - lo > PRECISION {
        if f1 < f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - g * (hi - lo);
            f1 = f(x1)?;
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + g * (hi - lo);
            f2 = f(x2)?;
        }
    }
    let (x, fx) = if f1 < f2 { (x1, f1) } else { (x2, f2) };
    Ok(if known.1 < fx { known } else { (x, fx) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_profile_finds_a_minimum_inside_the_first_step_and_far_from_it() {
        for truth in [0.0012, -0.003, 0.025, -0.061, 0.14] {
            let f = |d: f64| -> Result<f64, IdentError> { Ok(1e6 * (d - truth).powi(2) + 7.0) };
            let (x, c, gain, limit) = profile(f, 0.2).unwrap();
            assert!(!limit);
            assert!((x - truth).abs() < 5e-4, "{truth}: {x}");
            assert!((c - 2e6).abs() < 1e3, "{c}");
            assert!(
                (gain - 1e6 * truth * truth).abs() < 1e6 * 5e-4 * 0.3,
                "{gain}"
            );
        }
        let f = |d: f64| -> Result<f64, IdentError> { Ok(-d) };
        let (x, _, _, limit) = profile(f, 0.2).unwrap();
        assert!(limit && (x - 0.2).abs() < 1e-12);
    }
}
