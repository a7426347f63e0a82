//! Data quality: the samples a channel's logger got wrong, found and left out rather than
//! refused.
//!
//! A test day costs a course, a driver and a vehicle; a run is not thrown away for two
//! seconds of one bad channel. Each detector here marks samples of one channel, sorted in
//! time, as not measurements: non-finite values, values outside the map's declared
//! `range`, flat tops at the channel's extreme (clipping), one value repeated while the
//! channel is otherwise live (a stale CAN value), and single-sample glitches (spikes). [`crate::raw::clean`] drops them from the
//! samples (the prediction-error filter then skips those updates: it needs no
//! interpolation) and records a [`Mask`] per span; the grid is still interpolated across it
//! for the output-error windows, which leave masked points out. Long gaps become masks the
//! same way; short ones are only reported.
//!
//! Every detector is tuned so that no clean log of the sample set or the open set is
//! masked (tests `clean_logs_have_no_masks` in `tests/quality.rs`).

use sandvib_model::{Mask, MaskReason};

/// What ingest found in one channel of one log.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ChannelQuality {
    /// Canonical channel name.
    pub channel: String,
    /// Samples as read from the log.
    pub read: usize,
    /// Samples kept (after dropping duplicates and masked samples).
    pub used: usize,
    /// Samples out of time order (sorted).
    pub sorted: usize,
    /// Exact duplicates (same time, same value) dropped.
    pub duplicates: usize,
    /// Gaps longer than three sample intervals but not over `max_gap`: interpolated across,
    /// reported only. `(start, end)` on the run's grid clock, s.
    pub gaps: Vec<(f64, f64)>,
    /// The channel's masks (also in the run's `masks`), on the run's grid clock.
    pub masks: Vec<Mask>,
}

impl ChannelQuality {
    /// Masks and gaps moved `start` s earlier: from the logs' clock onto the grid's.
    pub fn shift(&mut self, start: f64) {
        for m in &mut self.masks {
            m.start -= start;
            m.end -= start;
        }
        for g in &mut self.gaps {
            g.0 -= start;
            g.1 -= start;
        }
    }
}

/// The shortest stuck segment: both a duration and a sample count (a 10 Hz channel that
/// repeats two values is not stuck).
pub const STUCK_MIN_S: f64 = 0.2;
pub const STUCK_MIN_SAMPLES: usize = 8;
/// A channel repeating its previous value in more than this fraction of its samples is
/// quantized coarsely or held by design (a torque request between its steps): nothing in it
/// counts as stuck or clipped.
pub const LIVE_REPEAT_FRACTION: f64 = 0.25;
/// Clipping: at least this many samples exactly at the channel's extreme, two of them in a
/// row (no clean log of the sample, MDF 4 or open set meets it: `tests/quality.rs`).
pub const CLIP_MIN_SAMPLES: usize = 3;

/// Per sample, why it is not a measurement (`None`: it is). `values` are in the log's unit,
/// sorted by `t` (s); `range` is the map's declared range in the same unit. `measured`:
/// whether the channel is a sensor's (a command such as the torque request or a flag is
/// held and bounded by design: only non-finite and out-of-range values are bad there).
pub fn find_bad(
    t: &[f64],
    values: &[f64],
    range: Option<[f64; 2]>,
    measured: bool,
) -> Vec<Option<MaskReason>> {
    let mut bad: Vec<Option<MaskReason>> = values
        .iter()
        .map(|v| (!v.is_finite()).then_some(MaskReason::NonFinite))
        .collect();
    if let Some([lo, hi]) = range {
        for (b, v) in bad.iter_mut().zip(values) {
            if b.is_none() && !(lo..=hi).contains(v) {
                *b = Some(MaskReason::OutOfRange);
            }
        }
    }
    // A channel that repeats its value in most samples is held by design or quantized
    // coarsely: neither a flat top nor a repeat is a fault there.
    let repeats = values.windows(2).filter(|w| w[0] == w[1]).count();
    if !measured || (repeats as f64) > LIVE_REPEAT_FRACTION * values.len().saturating_sub(1) as f64
    {
        return bad;
    }
    clipped(values, &mut bad);
    stuck(t, values, &mut bad);
    spikes(values, &mut bad);
    bad
}

/// A spike: one sample that departs from the straight line through its two neighbours by
/// more than [`SPIKE_SCALES`] robust scales of that departure over the channel, while the
/// neighbours agree with each other to within a tenth of that. A sensor's glitch, not a
/// signal: a signal sampled well above its bandwidth moves its neighbours too.
pub const SPIKE_SCALES: f64 = 40.0;

fn spikes(values: &[f64], bad: &mut [Option<MaskReason>]) {
    let n = values.len();
    if n < 16 {
        return;
    }
    let good: Vec<usize> = (0..n).filter(|&i| bad[i].is_none()).collect();
    let dev = |k: usize| {
        let (a, b, c) = (values[good[k - 1]], values[good[k]], values[good[k + 1]]);
        (b - 0.5 * (a + c), (c - a).abs())
    };
    let mut d: Vec<f64> = (1..good.len() - 1).map(|k| dev(k).0.abs()).collect();
    let Some(scale) = sandvib_model::signal::median(&mut d).map(|m| 1.4826 * m) else {
        return;
    };
    if scale <= 0.0 {
        return;
    }
    for k in 1..good.len() - 1 {
        let (e, across) = dev(k);
        if e.abs() > SPIKE_SCALES * scale && across < 0.1 * e.abs() {
            bad[good[k]] = Some(MaskReason::Spike);
        }
    }
}

/// Flat tops: the samples exactly at the largest (or smallest) good value, when there are at
/// least [`CLIP_MIN_SAMPLES`] of them and two in a row. A noisy signal reaches its extreme
/// once; a saturated one sits on it.
fn clipped(values: &[f64], bad: &mut [Option<MaskReason>]) {
    let good = || values.iter().zip(bad.iter()).filter(|(_, b)| b.is_none());
    let (Some(hi), Some(lo)) = (
        good().map(|(v, _)| *v).reduce(f64::max),
        good().map(|(v, _)| *v).reduce(f64::min),
    ) else {
        return;
    };
    if hi == lo {
        return;
    }
    for extreme in [hi, lo] {
        let at: Vec<usize> = (0..values.len())
            .filter(|&i| bad[i].is_none() && values[i] == extreme)
            .collect();
        let in_a_row = at.windows(2).any(|w| w[1] == w[0] + 1);
        if at.len() >= CLIP_MIN_SAMPLES && in_a_row {
            for i in at {
                bad[i] = Some(MaskReason::Clipped);
            }
        }
    }
}

/// Runs of one repeated value lasting at least [`STUCK_MIN_S`] and [`STUCK_MIN_SAMPLES`],
/// in a channel that otherwise changes from sample to sample. The first sample of the run
/// is the last live one; the repeats after it are stuck. A value of exactly zero is a
/// sensor at rest, not a stale value.
fn stuck(t: &[f64], values: &[f64], bad: &mut [Option<MaskReason>]) {
    let n = values.len();
    let mut runs = Vec::new();
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && values[j] == values[i] {
            j += 1;
        }
        // Samples i+1..j repeat values[i].
        let repeats = j - i - 1;
        if repeats >= STUCK_MIN_SAMPLES
            && t[j - 1] - t[i] >= STUCK_MIN_S
            && values[i] != 0.0
            && values[i].is_finite()
        {
            runs.push((i + 1, j));
        }
        i = j;
    }
    for (a, b) in runs {
        for x in &mut bad[a..b] {
            if x.is_none() {
                *x = Some(MaskReason::Stuck);
            }
        }
    }
}

/// The masks of the bad samples: one per run of consecutive bad samples of one reason,
/// spanning from the good sample before to the good sample after (the grid is interpolated
/// between those two), times in s on the clock of `t`.
pub fn masks_of(channel: &str, t: &[f64], bad: &[Option<MaskReason>]) -> Vec<Mask> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bad.len() {
        let Some(reason) = bad[i] else {
            i += 1;
            continue;
        };
        let mut j = i;
        while j < bad.len() && bad[j].is_some() {
            j += 1;
        }
        // i..j are bad (of one or more reasons); split them by reason for the report, but
        // every piece spans to the good samples around the whole run.
        let start = if i > 0 { t[i - 1] } else { t[i] };
        let end = if j < t.len() { t[j] } else { t[j - 1] };
        let mut k = i;
        while k < j {
            let r = bad[k].unwrap_or(reason);
            let mut l = k;
            while l < j && bad[l] == Some(r) {
                l += 1;
            }
            out.push(Mask {
                channel: channel.to_string(),
                reason: r,
                start,
                end,
                samples: l - k,
            });
            k = l;
        }
        i = j;
    }
    out
}

/// A sentence per mask, for messages: `stuck 10.300–11.100 s (80 samples)`.
pub fn describe(masks: &[Mask]) -> String {
    masks
        .iter()
        .map(|m| {
            if m.samples == 0 {
                format!("{} {:.3}–{:.3} s", m.reason.name(), m.start, m.end)
            } else {
                format!(
                    "{} {:.3}–{:.3} s ({} samples)",
                    m.reason.name(),
                    m.start,
                    m.end,
                    m.samples
                )
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(n: usize, dt: f64) -> Vec<f64> {
        (0..n).map(|k| k as f64 * dt).collect()
    }

    /// A noisy sine: every sample differs from its neighbours.
    fn live(n: usize) -> Vec<f64> {
        (0..n)
            .map(|k| (k as f64 * 0.05).sin() + 0.01 * ((k * 7919) % 101) as f64 / 101.0)
            .collect()
    }

    #[test]
    fn a_live_signal_has_no_bad_samples() {
        let v = live(1000);
        assert!(
            find_bad(&t(1000, 0.01), &v, None, true)
                .iter()
                .all(Option::is_none)
        );
    }

    #[test]
    fn non_finite_values_are_masked_between_their_good_neighbours() {
        let mut v = live(100);
        v[10] = f64::NAN;
        v[11] = f64::INFINITY;
        v[50] = f64::NEG_INFINITY;
        let tt = t(100, 0.01);
        let bad = find_bad(&tt, &v, None, true);
        let m = masks_of("x", &tt, &bad);
        assert_eq!(m.len(), 2, "{m:?}");
        assert_eq!((m[0].start, m[0].end, m[0].samples), (0.09, 0.12, 2));
        assert_eq!(m[0].reason, MaskReason::NonFinite);
        assert_eq!(m[1].samples, 1);
    }

    #[test]
    fn a_repeated_value_in_a_live_channel_is_stuck_and_zero_is_not() {
        let mut v = live(500);
        let frozen = v[200];
        for x in &mut v[201..281] {
            *x = frozen;
        }
        let tt = t(500, 0.01);
        let bad = find_bad(&tt, &v, None, true);
        let stuck: Vec<usize> = (0..500)
            .filter(|&i| bad[i] == Some(MaskReason::Stuck))
            .collect();
        assert_eq!(stuck, (201..281).collect::<Vec<_>>());
        // The same at rest, reading zero: not stuck.
        for x in &mut v[201..281] {
            *x = 0.0;
        }
        v[200] = 0.0;
        assert!(find_bad(&tt, &v, None, true).iter().all(Option::is_none));
        // A channel held by design (a torque request in steps): nothing is stuck.
        let steps: Vec<f64> = (0..500).map(|k| (k / 100) as f64 * 10.0 + 20.0).collect();
        assert!(
            find_bad(&tt, &steps, None, true)
                .iter()
                .all(Option::is_none)
        );
    }

    #[test]
    fn flat_tops_are_clipped_and_a_single_extreme_is_not() {
        let mut v = live(1000);
        let tt = t(1000, 0.002);
        assert!(find_bad(&tt, &v, None, true).iter().all(Option::is_none));
        let top = 0.7;
        let mut n = 0;
        for x in &mut v {
            if *x > top {
                *x = top;
                n += 1;
            }
        }
        let bad = find_bad(&tt, &v, None, true);
        let clipped = bad
            .iter()
            .filter(|b| **b == Some(MaskReason::Clipped))
            .count();
        assert_eq!(clipped, n);
        assert!(n > 10);
    }

    #[test]
    fn a_single_glitch_is_a_spike_and_a_fast_signal_is_not() {
        let tt = t(2000, 0.002);
        let mut v = live(2000);
        v[700] += 5.0;
        let bad = find_bad(&tt, &v, None, true);
        let spikes: Vec<usize> = (0..2000)
            .filter(|&i| bad[i] == Some(MaskReason::Spike))
            .collect();
        assert_eq!(spikes, vec![700]);
        // A step moves its neighbours apart: not a spike.
        let mut step = live(2000);
        for x in &mut step[900..] {
            *x += 5.0;
        }
        assert!(find_bad(&tt, &step, None, true).iter().all(Option::is_none));
    }

    /// Each slip's factor is what a value in the logged unit reads when converted as the
    /// mapped one (the units' own factors), and the cause names the two units that way; a
    /// sensor the other way round reads −1 times.
    #[test]
    fn a_unit_slip_is_named_by_the_units_that_make_its_factor() {
        assert!(slip_cause(-0.98, &[]).unwrap().contains("invert"));
        use crate::units::{Dimension, factor};
        for (logged, mapped, dim) in [
            ("rpm", "rad/s", Dimension::AngularSpeed),
            ("rad/s", "rpm", Dimension::AngularSpeed),
            ("rad/s", "rev/s", Dimension::AngularSpeed),
            ("rev/s", "rad/s", Dimension::AngularSpeed),
            ("m/s", "km/h", Dimension::Speed),
            ("km/h", "m/s", Dimension::Speed),
        ] {
            let ratio = factor(mapped, dim).unwrap() / factor(logged, dim).unwrap();
            assert!(slip_cause(-ratio, &[]).is_none() || ratio == 1.0);
            assert_eq!(
                slip_cause(ratio, &[]).as_deref(),
                Some(format!("logged in {logged}, mapped as {mapped}?").as_str()),
                "{logged} as {mapped}: {ratio}"
            );
        }
    }

    #[test]
    fn values_outside_the_declared_range_are_masked() {
        let mut v = live(100);
        v[40] = 99.0;
        let bad = find_bad(&t(100, 0.01), &v, Some([-2.0, 2.0]), true);
        assert_eq!(bad[40], Some(MaskReason::OutOfRange));
        assert_eq!(bad.iter().filter(|b| b.is_some()).count(), 1);
    }
}

/// One check of a channel against a redundant one: the median ratio of what they read,
/// what it should be, and when it is not, the likely cause.
#[derive(Debug, Clone, PartialEq)]
pub struct Redundancy {
    /// The ratio checked, e.g. `motor_speed / (gear_ratio × wheel_speed)`.
    pub name: &'static str,
    /// The channel blamed when the check fails.
    pub channel: &'static str,
    /// Median of the pointwise ratio where both read well above their noise; `None` when
    /// too few such points.
    pub ratio: Option<f64>,
    /// What a consistent log gives.
    pub expected: [f64; 2],
    /// `None` when consistent; else the sentence that names the channel and the likely cause.
    pub fault: Option<String>,
}

/// Unit slips that turn one reading into another by a known factor, as (factor, cause): the
/// factor is what the channel reads over what it should (a value in rpm read as rad/s reads
/// 60/2π ≈ 9.55 times too much).
const SPEED_SLIPS: [(f64, &str); 7] = [
    (-1.0, "its sign is inverted: set invert = true?"),
    (
        60.0 / (2.0 * std::f64::consts::PI),
        "logged in rpm, mapped as rad/s?",
    ),
    (
        2.0 * std::f64::consts::PI / 60.0,
        "logged in rad/s, mapped as rpm?",
    ),
    (3.6, "logged in km/h, mapped as m/s?"),
    (1.0 / 3.6, "logged in m/s, mapped as km/h?"),
    (
        2.0 * std::f64::consts::PI,
        "logged in rad/s, mapped as rev/s?",
    ),
    (
        1.0 / (2.0 * std::f64::consts::PI),
        "logged in rev/s, mapped as rad/s?",
    ),
];

/// The cause whose factor lies within 15 % of `ratio`.
fn slip_cause(ratio: f64, extra: &[(f64, String)]) -> Option<String> {
    SPEED_SLIPS
        .iter()
        .map(|(f, c)| (*f, c.to_string()))
        .chain(extra.iter().cloned())
        .find(|(f, _)| (ratio / f - 1.0).abs() < 0.15)
        .map(|(_, c)| c)
}

/// Median over the grid points where both channels measured and `den` (scaled by `k`)
/// exceeds `min_den`, of `num / (k × den)`.
fn median_ratio(
    run: &sandvib_model::RunData,
    num: &str,
    den: &str,
    k: f64,
    min_den: f64,
) -> Option<f64> {
    let (a, b) = (run.signal(num)?, run.signal(den)?);
    let (va, vb) = (run.valid(num), run.valid(den));
    let mut r: Vec<f64> = (0..a.len().min(b.len()))
        .filter(|&i| va[i] && vb[i] && (k * b[i]).abs() > min_den)
        .map(|i| a[i] / (k * b[i]))
        .collect();
    if r.len() < 50 {
        return None;
    }
    sandvib_model::signal::median(&mut r)
}

/// The effective rolling radius a run's logs give: vehicle speed over wheel speed where the
/// torque is low (at most [`LOW_TORQUE`] of the run's largest) and the vehicle rolls (above
/// 1 m/s), the median over those grid points; `None` without 50 such points or without the
/// channels.
///
/// Why at low torque: on sand the slip at full torque is 5–30 %, at the open set's 20 Nm
/// about 1 % (its truth: 0.018 m/s of 1.7 m/s), so there the ratio is the radius less about
/// 1 %: close enough to check a file's radius against its 2 % tolerance.
pub fn rolling_radius(run: &sandvib_model::RunData) -> Option<RollingRadius> {
    let (v, w, tq) = (
        run.signal("vehicle_speed")?,
        run.signal("wheel_speed")?,
        run.signal("motor_torque")?,
    );
    let (vv, vw) = (run.valid("vehicle_speed"), run.valid("wheel_speed"));
    let peak = tq.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut r: Vec<f64> = (0..v.len().min(w.len()).min(tq.len()))
        .filter(|&i| vv[i] && vw[i] && v[i] > 1.0 && w[i] > 0.0 && tq[i].abs() <= LOW_TORQUE * peak)
        .map(|i| v[i] / w[i])
        .collect();
    let points = r.len();
    if points < 50 {
        return None;
    }
    Some(RollingRadius {
        radius: sandvib_model::signal::median(&mut r)?,
        points,
    })
}

/// The torque, as a share of a run's largest, below which [`rolling_radius`] takes the
/// slip as small.
pub const LOW_TORQUE: f64 = 0.25;

/// What [`rolling_radius`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollingRadius {
    /// m.
    pub radius: f64,
    /// The grid points it is the median of.
    pub points: usize,
}

/// Checks the channels that must agree through the vehicle: motor speed against gear ratio
/// × wheel speed (the drive shaft's twist is a fraction of a percent), vehicle speed
/// against wheel speed × tire radius (1 − slip: on sand 0.5–1.05), and the accelerometers'
/// mean against zero once gravity is taken out (the vehicle drives on the level). A ratio
/// off by a unit's factor names the channel and the unit slip. Which speed is blamed: the
/// one that disagrees with both others.
pub fn redundancy(
    run: &sandvib_model::RunData,
    gear_ratio: f64,
    tire_radius: f64,
) -> Vec<Redundancy> {
    let mut out = Vec::new();
    // Denominators well above noise and standstill: 2 m/s of rolling speed.
    let motor = median_ratio(
        run,
        "motor_speed",
        "wheel_speed",
        gear_ratio,
        2.0 / tire_radius * gear_ratio,
    );
    let vehicle = median_ratio(run, "vehicle_speed", "wheel_speed", tire_radius, 2.0);
    let motor_ok = motor.is_none_or(|r| (0.8..=1.25).contains(&r));
    let vehicle_ok = vehicle.is_none_or(|r| (0.5..=1.1).contains(&r));
    // When both disagree, the wheel speed is the odd one out.
    let wheel_blamed = !motor_ok && !vehicle_ok;
    let gear = [
        (
            gear_ratio,
            "geared at the motor: it already includes the gear ratio?".to_string(),
        ),
        (
            1.0 / gear_ratio,
            "at the wheel: motor speed without the gear ratio?".to_string(),
        ),
    ];
    out.push(Redundancy {
        name: "motor_speed / (gear_ratio × wheel_speed)",
        channel: if wheel_blamed {
            "wheel_speed"
        } else {
            "motor_speed"
        },
        ratio: motor,
        expected: [0.8, 1.25],
        fault: (!motor_ok).then(|| {
            let r = motor.expect("checked above");
            if wheel_blamed {
                format!(
                    "wheel_speed reads {:.3} × motor_speed / gear_ratio: {}",
                    1.0 / r,
                    slip_cause(1.0 / r, &[]).unwrap_or_else(|| "a unit or scale slip?".into())
                )
            } else {
                format!(
                    "motor_speed reads {r:.3} × gear_ratio × wheel_speed: {}",
                    slip_cause(r, &gear).unwrap_or_else(|| "a unit or scale slip?".into())
                )
            }
        }),
    });
    out.push(Redundancy {
        name: "vehicle_speed / (tire_radius × wheel_speed)",
        channel: if wheel_blamed { "wheel_speed" } else { "vehicle_speed" },
        ratio: vehicle,
        expected: [0.5, 1.1],
        fault: (!vehicle_ok && !wheel_blamed).then(|| {
            let r = vehicle.expect("checked above");
            format!(
                "vehicle_speed reads {r:.3} × tire_radius × wheel_speed (1 − slip would be 0.5–1.1): {}",
                slip_cause(r, &[]).unwrap_or_else(|| "a unit or scale slip?".into())
            )
        }),
    });
    for ch in ["accel_body", "accel_tire"] {
        let Some(a) = run.signal(ch) else { continue };
        let ok = run.valid(ch);
        let vals: Vec<f64> = a
            .iter()
            .zip(&ok)
            .filter(|(_, o)| **o)
            .map(|(x, _)| *x)
            .collect();
        if vals.is_empty() {
            continue;
        }
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        let g = crate::units::G;
        let fault = (mean.abs() > 0.3 * g).then(|| {
            let cause = if (mean / g - 1.0).abs() < 0.15 {
                "gravity is in the reading: set gravity = \"included\"?"
            } else if (mean / g + 1.0).abs() < 0.15 {
                "gravity is taken out twice, or the sensor is upside down: check gravity and invert?"
            } else if (mean / g + 2.0).abs() < 0.15 {
                "the sensor is upside down (reads −1 g at rest): set invert = true?"
            } else if (mean / (g * g) - 1.0).abs() < 0.15 || (mean / g - (g - 1.0)).abs() < 0.15 {
                "logged in m/s², mapped as g?"
            } else {
                "a unit, gravity or sign slip?"
            };
            format!("{ch} reads a mean of {mean:.2} m/s² (a level course gives about 0): {cause}")
        });
        out.push(Redundancy {
            name: if ch == "accel_body" {
                "mean of accel_body / g"
            } else {
                "mean of accel_tire / g"
            },
            channel: if ch == "accel_body" {
                "accel_body"
            } else {
                "accel_tire"
            },
            ratio: Some(mean / g),
            expected: [-0.3, 0.3],
            fault,
        });
    }
    out
}
