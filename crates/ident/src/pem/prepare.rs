//! A run made ready for the filter: its measurements in time order, each channel's noise
//! (given, or estimated from its samples), and the input with its uncertainty.

use crate::error::IdentError;
use crate::estimates::SurfaceModel;
use crate::settings::FitRun;
use sandvib_model::Params;
use sandvib_model::sim::Sampled;

/// The measured channels the filter can use, with the model output each measures.
pub const CHANNELS: [&str; 5] = [
    "motor_speed",
    "wheel_speed",
    "vehicle_speed",
    "accel_body",
    "accel_tire",
];

/// Settings of the prediction-error fit (the pipeline's `[fit]` table, method
/// `prediction_error`).
#[derive(Debug, Clone)]
pub struct PemSettings {
    pub surface: SurfaceModel,
    /// Channels in the likelihood (any of [`CHANNELS`] that the runs have).
    pub channels: Vec<String>,
    /// Measurement noise (1σ, SI) per channel; a channel not listed is estimated from its
    /// samples ([`estimate_noise`]). `motor_torque` sets the input noise.
    pub noise: Vec<(String, f64)>,
    /// Length of the blocks of the robust covariance, s.
    pub block: f64,
    /// Innovations of the first `burn_in` seconds of each run are not in the likelihood:
    /// the filter starts from a guessed state.
    pub burn_in: f64,
    /// Where a mismatch check asks for a surface parameter the model holds and can
    /// estimate (a rising RMS, a knee in the steeper part), the fit estimates it from its
    /// estimate ([`crate::pem::fit`]).
    pub estimate_asked: bool,
}

/// One measurement: time, channel index, value.
#[derive(Debug, Clone, Copy)]
pub(super) struct Meas {
    pub(super) t: f64,
    pub(super) ch: u8,
    pub(super) y: f64,
}

/// A run prepared for the filter: the time-ordered measurements and the input.
#[derive(Debug, Clone)]
pub(super) struct PreparedRun {
    pub(super) name: String,
    pub(super) params: Params,
    pub(super) input: Sampled,
    pub(super) meas: Vec<Meas>,
    /// Noise variance per channel index (of [`CHANNELS`]); NaN for a channel not used.
    pub(super) r: [f64; 5],
    /// Whether that noise was estimated from the samples (else from the settings).
    pub(super) estimated: [bool; 5],
    /// Process noise intensity on ω̇_m from the torque noise, (rad/s²)²·s.
    pub(super) q_motor: f64,
    /// Extra intensity where the measured torque is not linear between its samples (a
    /// step between two samples of a 100 Hz torque channel puts half the step into the
    /// input for up to 10 ms: on the open set that alone tripled the motor-speed
    /// innovations after the step), on the run's grid.
    pub(super) q_input: Vec<f64>,
    pub(super) grid_rate: f64,
    /// The torque noise behind it, Nm.
    pub(super) torque_sigma: f64,
    /// Index of the first measurement in the likelihood.
    pub(super) first: usize,
}

/// Order of the differences in [`estimate_noise`].
const NOISE_ORDER: usize = 6;

/// Measurement noise of a signal from its samples at instants `t`: the median absolute
/// value of its sixth divided differences, each scaled to unit norm, so that for white noise
/// of σ each has standard deviation σ, and a polynomial of degree five or less through the
/// seven samples (the signal, where it is sampled well above its bandwidth) gives none.
/// A robust scale, so a step or spike does not count as noise.
///
/// Why divided differences on the instants, and why the sixth: the third differences of the
/// values, as if equally spaced, read the sample logger's knuckle noise of 0.098 m/s² as
/// 0.130–0.143 and its motor-speed noise of 0.052 rad/s as 0.069 (a generated day,
/// `examples/coverage`), and the open set's knuckle noise of 0.2 m/s² as 0.25–0.27. Two
/// things leaked into them: the sampling jitter (±0.2 ms on a knuckle signal of about
/// 10 m/s² RMS at tens of Hz), which a difference taken on the actual instants does not
/// see, and signal near the channel's Nyquist frequency (the knuckle's 10–60 Hz at 500 Hz,
/// the drive shaft's mode at 100 Hz), which a k-th difference passes with the gain
/// `(2 sin(πf/f_s))^k / √C(2k, k)`: at 40 Hz of 500 Hz 0.028 for k = 3 and 5e-4 for k = 6.
/// Noise that is too large takes signal for noise: the filter then leaves part of the
/// knuckle's signal unexplained (its innovations' lag-1 autocorrelation 0.15–0.20 instead
/// of 0.00–0.04 with the true noise) and the estimates follow.
pub fn estimate_noise(t: &[f64], v: &[f64]) -> Option<f64> {
    let k = NOISE_ORDER;
    if v.len() < 20 || t.len() != v.len() {
        return None;
    }
    let mut d: Vec<f64> = (0..=v.len() - (k + 1))
        .filter_map(|s| {
            let (tw, vw) = (&t[s..=s + k], &v[s..=s + k]);
            // Instants relative to the window's start in units of its mean spacing keep the
            // weights `1/Π(t_i − t_j)` of order one.
            let h = (tw[k] - tw[0]) / k as f64;
            if !(h > 0.0 && h.is_finite()) {
                return None;
            }
            let mut w = [0.0; NOISE_ORDER + 1];
            for i in 0..=k {
                let mut prod = 1.0;
                for j in 0..=k {
                    if j != i {
                        prod *= (tw[i] - tw[j]) / h;
                    }
                }
                w[i] = 1.0 / prod;
            }
            let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
            let dd: f64 = w.iter().zip(vw).map(|(a, b)| a * b).sum();
            let r = (dd / norm).abs();
            r.is_finite().then_some(r)
        })
        .collect();
    Some(sandvib_model::signal::median(&mut d)? / 0.6745)
}

/// A run's measurements in time order, its noise levels and its input.
pub(super) fn prepare(run: &FitRun, pem: &PemSettings) -> Result<PreparedRun, IdentError> {
    let d = &run.data;
    let input = run.torque_input()?;
    let tq = &input.values;
    let mut meas = Vec::new();
    let mut r = [f64::NAN; 5];
    let mut estimated = [false; 5];
    for (ci, ch) in CHANNELS.iter().enumerate() {
        if !pem.channels.iter().any(|c| c == ch) {
            continue;
        }
        let Some(s) = d.samples(ch) else {
            // A run without a channel simply has no such measurements.
            continue;
        };
        let sigma = match pem.noise.iter().find(|(c, _)| c == ch) {
            Some((_, s)) => *s,
            None => {
                estimated[ci] = true;
                estimate_noise(&s.t, &s.v).ok_or_else(|| IdentError::TooFewSamples {
                    run: d.name.clone(),
                    channel: ch.to_string(),
                    samples: s.v.len(),
                })?
            }
        };
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(IdentError::Noise {
                run: d.name.clone(),
                channel: ch.to_string(),
                sigma,
            });
        }
        r[ci] = sigma * sigma;
        let t_end = d.duration();
        for (t, y) in s.t.iter().zip(&s.v) {
            if *t >= 0.0 && *t <= t_end {
                meas.push(Meas {
                    t: *t,
                    ch: ci as u8,
                    y: *y,
                });
            }
        }
    }
    // Stable sort: equal instants keep channel order, so the residuals are ordered the same
    // way on every run of the program.
    meas.sort_by(|a, b| a.t.total_cmp(&b.t));
    let first = meas.partition_point(|m| m.t < pem.burn_in);
    let torque = d.samples("motor_torque");
    let dt_t = torque.map_or(1.0 / d.rate, |smp| {
        median_interval(&smp.t).unwrap_or(1.0 / d.rate)
    });
    let sig_t = match pem.noise.iter().find(|(c, _)| c == "motor_torque") {
        Some((_, s)) => *s,
        None => match torque {
            Some(smp) => estimate_noise(&smp.t, &smp.v),
            None => {
                let t: Vec<f64> = (0..tq.len()).map(|i| i as f64 / d.rate).collect();
                estimate_noise(&t, tq)
            }
        }
        .unwrap_or(0.0),
    };
    let jm = run.params.vehicle.motor_inertia;
    Ok(PreparedRun {
        name: d.name.clone(),
        params: run.params,
        input,
        meas,
        r,
        estimated,
        q_motor: (sig_t / jm).powi(2) * dt_t,
        torque_sigma: sig_t,
        q_input: input_uncertainty(d, jm, dt_t),
        grid_rate: d.rate,
        first,
    })
}

/// Per grid point, the process-noise intensity on ω̇_m that the torque's deviation from a
/// straight line between its samples stands for: the interpolated input is off by up to the
/// second difference `d₂` there, taken as a uniform error of variance `d₂²/12` held over
/// the sample interval `Δt` (intensity `d₂² Δt / (12 J_m²)`). Zero where the torque is
/// linear (ramps are interpolated exactly).
fn input_uncertainty(d: &sandvib_model::RunData, jm: f64, dt_t: f64) -> Vec<f64> {
    let n = d.t.len();
    let mut q = vec![0.0; n];
    let Some(smp) = d.samples("motor_torque") else {
        return q;
    };
    let (t, v) = (&smp.t, &smp.v);
    if t.len() < 3 {
        return q;
    }
    let d2: Vec<f64> = (0..t.len())
        .map(|k| {
            if k == 0 || k + 1 == t.len() {
                0.0
            } else {
                (v[k + 1] - 2.0 * v[k] + v[k - 1]).abs()
            }
        })
        .collect();
    for k in 0..t.len() - 1 {
        let dev = d2[k].max(d2[k + 1]);
        let qk = dev * dev * dt_t / (12.0 * jm * jm);
        let a = ((t[k] * d.rate).ceil().max(0.0) as usize).min(n);
        let b = ((t[k + 1] * d.rate).ceil().max(0.0) as usize).min(n);
        for x in &mut q[a..b] {
            *x = x.max(qk);
        }
    }
    q
}

/// Median sample interval, s (`None` for fewer than two samples).
fn median_interval(t: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    sandvib_model::signal::median(&mut d)
}

#[cfg(test)]
mod tests {
    /// A knuckle-like channel: 500 Hz with ±0.2 ms jitter on the instants, 10 m/s² at 40 Hz
    /// and 3 m/s² at 60 Hz, a step of 5 m/s², white noise of 0.1 m/s². The third
    /// differences of the values read it as 0.30 (0.31 without the jitter: the two tones
    /// leak in).
    #[test]
    fn noise_estimate_ignores_in_band_signal_jitter_and_steps() {
        let mut rng = sandvib_model::rng::SplitMix64::new(7);
        let n = 6000;
        let t: Vec<f64> = (0..n)
            .map(|k| k as f64 / 500.0 + 2e-4 * (2.0 * rng.uniform() - 1.0))
            .collect();
        let tau = std::f64::consts::TAU;
        let v: Vec<f64> = t
            .iter()
            .map(|&t| {
                10.0 * (tau * 40.0 * t).sin()
                    + 3.0 * (tau * 60.0 * t + 1.0).sin()
                    + if t > 6.0 { 5.0 } else { 0.0 }
                    + 0.1 * rng.normal()
            })
            .collect();
        let sigma = super::estimate_noise(&t, &v).unwrap();
        assert!((sigma / 0.1 - 1.0).abs() < 0.05, "estimated {sigma}");
        // Too few samples, or instants that do not match the values: no estimate.
        assert_eq!(super::estimate_noise(&t[..19], &v[..19]), None);
        assert_eq!(super::estimate_noise(&t[..100], &v[..99]), None);
    }
}
