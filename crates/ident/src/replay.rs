//! Validation of a fitted model against measured runs (SPEC §7).
//!
//! A run is replayed as a *free run*: one simulation over the whole run from the measured
//! speeds at its start, driven by the measured motor torque (controller off) or by the
//! measured torque request through the calibration the run was recorded with (controller
//! on, the same `f32` filters and zero-order hold as the ECU). The free run is compared with
//! the measurement by fit percent and by the body-acceleration spectrum; the windowed fit
//! percent comes from [`crate::output_error::FitProblem`].
//!
//! The sand surface under the measured run is not known. The vibration of an EV on sand is
//! self-excited (slip in the non-linear traction region), so its frequency shows on a flat
//! surface too; but with the controller on, what is left in the band is the response to the
//! surface, and a flat-surface simulation would predict a far larger on/off reduction than
//! any measurement can show. Free runs are therefore simulated on a surface: after a
//! prediction-error fit, the one the Kalman filter estimated under that very run
//! ([`crate::pem::surface_track`], replayed with [`sandvib_model::Surface::from_profile`]), so
//! that the simulated body acceleration and its band RMS answer to the measured run's own
//! excitation (on an in-band course they depend on the realization: generated off-runs
//! showed body peaks 0.1–2.3 Hz off on another realization, 0–0.9 Hz replayed); otherwise
//! one with the course's statistics (the pipeline's `[validation.surface]`), the same
//! realization for the off and the on run of a pair, so that a simulated reduction compares
//! like with like.

use crate::IdentError;
use crate::output_error::start_state;
use sandvib_model::control::{Coefficients, Controller, closed_loop};
use sandvib_model::rng::Gaussian;
use sandvib_model::signal::{fit_percent, welch};
use sandvib_model::sim::{DEFAULT_STEP, Grid, Sampled, idx};
use sandvib_model::{Params, Plant, RunData, Simulator, Surface};

/// The channels a free run gives, in this order.
pub const FREE_RUN_CHANNELS: [&str; 6] = [
    "motor_torque",
    "motor_speed",
    "wheel_speed",
    "vehicle_speed",
    "accel_body",
    "slip_speed",
];

/// A controller to close the loop with: its coefficients and control period.
#[derive(Debug, Clone, Copy)]
pub struct ClosedLoop {
    pub coefficients: Coefficients,
    pub ts: f64,
}

/// One simulation over a whole run, on the run's time grid.
#[derive(Debug, Clone)]
pub struct FreeRun {
    pub t: Vec<f64>,
    /// Per entry of [`FREE_RUN_CHANNELS`].
    pub channels: Vec<Vec<f64>>,
}

impl FreeRun {
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        FREE_RUN_CHANNELS
            .iter()
            .position(|c| *c == name)
            .map(|i| self.channels[i].as_slice())
    }
}

fn need<'a>(d: &'a RunData, ch: &str) -> Result<&'a [f64], IdentError> {
    d.signal(ch).ok_or_else(|| IdentError::MissingChannel {
        run: d.name.clone(),
        channel: ch.to_string(),
    })
}

/// The measured slip speed `r ω_w − V`, m/s.
pub fn measured_slip(d: &RunData, p: &Params) -> Result<Vec<f64>, IdentError> {
    let (ww, v) = (need(d, "wheel_speed")?, need(d, "vehicle_speed")?);
    let r = p.vehicle.tire_radius;
    Ok(ww.iter().zip(v).map(|(w, v)| r * w - v).collect())
}

/// Simulates a whole run: driven by its measured motor torque when `controller` is `None`,
/// else by its measured torque request through the controller.
pub fn free_run(
    p: &Params,
    d: &RunData,
    surface: &Surface,
    controller: Option<&ClosedLoop>,
) -> Result<FreeRun, IdentError> {
    let plant = Plant::new(p);
    let sim = Simulator::new(&plant, surface, DEFAULT_STEP)?;
    let n = d.t.len();
    let x0 = start_state(&plant, d, 0).ok_or_else(|| IdentError::MissingChannel {
        run: d.name.clone(),
        channel: "motor_speed, wheel_speed and vehicle_speed".into(),
    })?;
    let dt = 1.0 / d.rate;
    let tr = match controller {
        None => {
            let input = Sampled::new(0.0, dt, need(d, "motor_torque")?.to_vec())?;
            sim.simulate(&input, x0, 0.0, dt, n)?
        }
        Some(cl) => {
            let req = need(d, "torque_request")?;
            let ratio = dt / cl.ts;
            let every = ratio.round() as usize;
            if every == 0 || (ratio - every as f64).abs() > 1e-6 {
                return Err(IdentError::Rate {
                    run: d.name.clone(),
                    rate: d.rate,
                    ts: cl.ts,
                });
            }
            let input = Sampled::new(0.0, dt, req.to_vec())?;
            let mut ctl = Controller::new(cl.coefficients, req[0], x0[idx::OMEGA_M]);
            let m = (n - 1) * every + 1;
            let (tr, _) = closed_loop(
                &sim,
                &input,
                Some(&mut ctl),
                x0,
                Grid {
                    t0: 0.0,
                    dt: cl.ts,
                    n: m,
                },
            )?;
            sandvib_model::Trajectory {
                t: tr.t.iter().step_by(every).copied().collect(),
                x: tr.x.iter().step_by(every).copied().collect(),
                aux: tr.aux.iter().step_by(every).copied().collect(),
            }
        }
    };
    let channels = vec![
        tr.aux.iter().map(|a| a.t_m).collect(),
        tr.x.iter().map(|x| x[idx::OMEGA_M]).collect(),
        tr.x.iter().map(|x| x[idx::OMEGA_W]).collect(),
        tr.x.iter().map(|x| x[idx::V]).collect(),
        tr.aux.iter().map(|a| a.a_body).collect(),
        tr.aux.iter().map(|a| a.slip).collect(),
    ];
    Ok(FreeRun { t: tr.t, channels })
}

/// Spectral figures of one signal (SPEC §7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpectralFigures {
    /// Frequency of the largest PSD value in the peak range, Hz.
    pub peak_hz: Option<f64>,
    /// RMS in the band `[f_p1/√2, f_p1·√2]`.
    pub band_rms: f64,
}

/// Where spectra are taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpectralSettings {
    /// Seconds at the start of a run left out (the start-up transient).
    pub skip: f64,
    /// Welch segment length, samples.
    pub segment: usize,
    /// Range searched for the peak, Hz.
    pub peak_range: (f64, f64),
    /// `f_p1`, Hz: the band is `[f_p1/√2, f_p1·√2]`.
    pub f_p1: f64,
}

impl SpectralSettings {
    pub fn band(&self) -> (f64, f64) {
        let s = std::f64::consts::SQRT_2;
        (self.f_p1 / s, self.f_p1 * s)
    }

    /// The samples after the start-up.
    pub fn tail<'a>(&self, x: &'a [f64], rate: f64) -> &'a [f64] {
        let k = ((self.skip * rate) as usize).min(x.len());
        &x[k..]
    }

    pub fn figures(&self, x: &[f64], rate: f64) -> SpectralFigures {
        let s = welch(self.tail(x, rate), rate, self.segment);
        let (lo, hi) = self.band();
        SpectralFigures {
            peak_hz: s.peak(self.peak_range.0, self.peak_range.1),
            band_rms: s.band_rms(lo, hi),
        }
    }
}

/// `20 log10(rms_off / rms_on)`, dB: positive when the vibration went down.
pub fn reduction_db(rms_off: f64, rms_on: f64) -> f64 {
    20.0 * (rms_off / rms_on).log10()
}

/// Fit percent of every free-run channel against the measurement, after the start-up.
pub fn free_run_fit(
    d: &RunData,
    p: &Params,
    fr: &FreeRun,
    skip: f64,
) -> Result<Vec<(&'static str, Option<f64>)>, IdentError> {
    let k = ((skip * d.rate) as usize).min(d.t.len());
    let slip = measured_slip(d, p)?;
    Ok(FREE_RUN_CHANNELS
        .iter()
        .enumerate()
        .map(|(i, ch)| {
            let meas = if *ch == "slip_speed" {
                Some(slip.as_slice())
            } else {
                d.signal(ch)
            };
            // Masked grid points are not measurements: left out (slip from both speeds).
            let valid = if *ch == "slip_speed" {
                let (a, b) = (d.valid("wheel_speed"), d.valid("vehicle_speed"));
                a.iter().zip(&b).map(|(x, y)| *x && *y).collect()
            } else {
                d.valid(ch)
            };
            let fit = meas.and_then(|m| {
                let (mut mm, mut ss) = (Vec::new(), Vec::new());
                for j in k..m.len().min(fr.channels[i].len()) {
                    if valid[j] {
                        mm.push(m[j]);
                        ss.push(fr.channels[i][j]);
                    }
                }
                fit_percent(&mm, &ss)
            });
            (*ch, fit)
        })
        .collect())
}

/// Autocorrelation of `r` at lags `0..=max_lag` (normalized, 1 at lag 0).
pub fn autocorrelation(r: &[f64], max_lag: usize) -> Vec<f64> {
    let n = r.len();
    if n == 0 {
        return Vec::new();
    }
    let mean = r.iter().sum::<f64>() / n as f64;
    let var: f64 = r.iter().map(|v| (v - mean).powi(2)).sum();
    (0..=max_lag.min(n - 1))
        .map(|lag| {
            if var == 0.0 {
                return 0.0;
            }
            (0..n - lag)
                .map(|i| (r[i] - mean) * (r[i + lag] - mean))
                .sum::<f64>()
                / var
        })
        .collect()
}

/// A sensor as the validation models it: white Gaussian noise of `sigma` (SI units) on
/// samples taken at `rate`, interpolated linearly onto the run's grid as ingest does.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorModel {
    pub sigma: f64,
    pub rate: f64,
}

/// Why a virtual sensor: a measured band RMS is the vibration *plus* the sensor's noise in
/// the band, and with the controller on the noise can be most of it (on the sample runs the
/// IMU's noise alone is 0.004 m/s² in the band, the closed-loop body acceleration 0.002). A
/// measured reduction is then compared with a simulated one only after the simulated
/// signal went through the same sensor; the noise is seeded, so the result is reproducible.
pub fn sense(x: &[f64], grid_rate: f64, sensor: &SensorModel, seed: u64) -> Vec<f64> {
    let n = x.len();
    if n < 2 || sensor.rate.is_nan() || sensor.rate <= 0.0 {
        return x.to_vec();
    }
    let duration = (n - 1) as f64 / grid_rate;
    let m = (duration * sensor.rate).floor() as usize + 1;
    let mut rng = Gaussian::new(seed);
    let at = |t: f64| {
        let u = (t * grid_rate).clamp(0.0, (n - 1) as f64);
        let i = (u.floor() as usize).min(n - 2);
        let f = u - i as f64;
        x[i] * (1.0 - f) + x[i + 1] * f
    };
    let samples: Vec<f64> = (0..m)
        .map(|k| at(k as f64 / sensor.rate) + sensor.sigma * rng.sample())
        .collect();
    (0..n)
        .map(|i| {
            let u = (i as f64 / grid_rate * sensor.rate).min((m - 1) as f64);
            let k = (u.floor() as usize).min(m.saturating_sub(2));
            if m < 2 {
                return samples[0];
            }
            let f = u - k as f64;
            samples[k] * (1.0 - f) + samples[k + 1] * f
        })
        .collect()
}
