//! Maximum-likelihood fit by the prediction-error method with a continuous–discrete
//! extended Kalman filter (SPEC §6, §6.1), the default method of `fit` and `run`.
//!
//! Why: the measured vibration is driven by the sand surface, which nobody measures. An
//! output-error fit ([`crate::fit`]) simulates with a flat surface and calls everything the
//! surface does a residual; on logs with an in-band surface (wavelengths of metres, the
//! ~3 Hz traction mode right in what they excite) that biased e0 by −69 % and put the truth
//! outside every interval. Here, as CTSM-R does for grey-box stochastic models, the surface
//! is a state: the filter tracks it from the measurements, and the parameters maximize the
//! likelihood of the innovations `Σ ln S_k + e_k²/S_k`.
//!
//! The surface model: an Ornstein–Uhlenbeck process in distance (corner at the wavelength
//! λ_max, stationary RMS σ_h) through a fourth-order Butterworth low-pass in distance at the
//! corner wavelength λ_c (`wavelength_min`; two second-order sections with damping ratios
//! ζ₁ = 0.924, ζ₂ = 0.383), less its slow part (a first-order high-pass at λ_max). Its
//! displacement spectrum rises below 1/λ_max, is ∝ n⁻² over the band (ISO 8608, waviness 2)
//! and falls as n⁻¹⁰ above 1/λ_c: a course with undulations of metres whose shortest
//! wavelengths the tyre's contact patch does not follow. In time, with `dx = V dt` and each
//! section written as height `y` and slope `u = dy/dx`:
//!
//! ```text
//! ḣ₁ = −α V h₁ + σ_h √(2αV) w(t)               α = 2π/λ_max
//! ẏ₁ = V u₁,  u̇₁ = V (β² (h₁ − y₁) − 2ζ₁β u₁)    β = 2π/λ_c
//! ẏ₂ = V u₂,  u̇₂ = V (β² (y₁ − y₂) − 2ζ₂β u₂)
//! ṁ  =  α V (y₂ − m)                           h = y₂ − m
//! ```
//!
//! Why this shape, measured on the open set (runs 01–04, datasheet noise, published start,
//! λ_max = 6 m). The knuckle accelerometer sees `z̈_t ≈ e₀V ḣ` at tens of Hz, so the
//! likelihood is decided by how well the model's slope spectrum matches the course's near
//! its shortest wavelengths (the open set's is flat in slope up to 2.5 cycles/m and then
//! drops by 10³ within 0.1 cycles/m). Two first-order low-passes (a soft knee), λ_c fixed at
//! 0.8 m: NLL 8.07e4, knuckle innovations' lag-1 autocorrelation 0.36–0.51, c0 +9 %, e0
//! −9 %; with λ_c and λ_max estimated the surface took a large long-wavelength height that
//! stood in for the static sinkage (λ_max 81 m, a1 to its bound, a0 +81 %). One
//! second-order section with its damping and λ_c estimated went to ζ = 0.1 (a resonance
//! instead of a sharp knee): NLL 7.20e4, c0 +11 %, e0 −11 %. The fourth-order Butterworth
//! with λ_c estimated (0.59 m): NLL 6.25e4, the knuckle's lag-1 0.01–0.14, every parameter
//! within 1.1 % and inside its interval (λ_max = 10 m: within 2.4 %). The sections also make
//! `ḣ = V u₂ − αV(y₂ − m)` a smooth function of the state, which `z̈_t` needs. The high-pass
//! (no mean height over a run) keeps the surface from standing in for the static sinkage.
//! λ_c is estimated by default: it is a property of the course, not of the sand.
//! λ_max is 6 m by default and fixed: the long-wavelength end of the model's spectrum is where
//! surface height can stand in for the static sinkage, so it decides the split of
//! `a0 F_z + a1`. With 10 m, generated test days (`examples/coverage`, one other load of
//! +200 kg) put a1 at −13.5 % (median) with the truth inside 2 of 20 intervals; with 6 m,
//! −4.3 % and 17 of 20; estimated, −2 % on 3 days, but on the open set the estimate (4.4 m)
//! correlates f0 with c0 at −0.995.
//!
//! The filter, per run: the mean is integrated by RK4 (steps ≤ 1 ms) on the measured
//! torque, the covariance by `P ← Φ P Φᵀ + Q_d` with `Φ` the third-order Taylor series of
//! `exp(AΔ)` and `A = ∂f/∂x` exact (dual numbers, [`sandvib_model::dual`]), in
//! [`crate::kalman`] and compiled for AVX2 where the CPU has it. Every measured
//! sample updates the state at its own instant ([`sandvib_model::Samples`]), one scalar at
//! a time, with the Joseph form of the covariance update written in O(n²). Nothing is
//! allocated per step. The measured torque's noise enters as process noise on the motor.
//!
//! The start of the surface's corner λ_c, when it is estimated, is the best of a grid by
//! the likelihood at the start (`corner_start`): far from the course's value the likelihood
//! is dominated by it, and from the default 2 m the sample fit took 19 iterations where from
//! the grid's 0.5 m it takes 7.
//!
//! The optimizer is the bounded Levenberg–Marquardt of [`crate::lm`] on the residuals
//! `e_k/√S_k` and `√ln(S_k/R_k)` (their squares sum to the negative log-likelihood up to a
//! constant, and `S_k ≥ R_k` keeps the root real), as Fisher scoring: its Jacobian has the
//! rows `∂e_k/√S_k` and `∂ln S_k/√2` (so `JᵀJ` is the Fisher information), by parallel
//! forward differences of `e/√S` and `ln S`, with the working residuals that make `Jᵀw` the
//! gradient, and the geodesic acceleration for curved valleys; f0, c0, a0 and a1, which may
//! be zero, are lowered in the parameters themselves rather than in their logarithms, so a
//! parameter one load cannot determine reaches its bound in a step. It stops when the quadratic
//! model leaves less than 0.01 of the negative log-likelihood to gain (the optimum within
//! 0.14 standard errors). Parameter uncertainty is the sandwich (robust) covariance
//! `I⁻¹ B I⁻¹`: `I` the Fisher information (`JᵀJ` of those rows), `B` the covariance of the score summed over blocks of `block` seconds,
//! so that innovations that are not white (the model does not explain everything) widen the
//! intervals instead of being ignored. An independent prototype found Hessian-only
//! intervals missing the truth for 5 of 7 parameters; the coverage study in BENCHMARKS.md
//! measures these.
//!
//! At one static load (every fit run with the same sprung and unsprung mass) the split of
//! the static sinkage `a0 F_z + a1` is left to the dynamics, which this filter gets wrong
//! by tens of per cent (BENCHMARKS.md "One load"); the fit then reports the sum and
//! intervals that span the split (`StaticSplit`), as it does where the loads differ so
//! little that a0 and a1 correlate beyond 0.95. At loads that differ more, a0's and a1's
//! intervals still hold the line through the loads' static sinkages (`LoadLine`), so that
//! the dynamics' biased reading of the split cannot make them narrower than the loads
//! alone support (BENCHMARKS.md "Two loads close together: the loads' line").

use crate::fit::{
    FitResult, FitRun, FitSettings, ProgressFn, ProgressObserver, StartResult, Uncertainty,
    from_log, to_log,
};
use crate::lm::{LevenbergMarquardt, ResidualCache};
use argmin::core::{Error, Jacobian, Operator};
use faer::Mat;
use sandvib_model::dual::{Dual, Scalar};
use sandvib_model::sim::{NSTATE, Sampled, idx};
use sandvib_model::{Params, Plant};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Filter states: the eight model states without the distance, then the surface chain
/// `h₁`, the two low-pass sections' height and slope `y₁, u₁, y₂, u₂`, and the slow part
/// `m` that the high-pass removes (`h = y₂ − m`).
pub use crate::kalman::NX;
use crate::kalman::{self, Mx, Vx};
const H1: usize = 8;
const Y1: usize = 9;
const U1: usize = 10;
const Y: usize = 11;
const U: usize = 12;
const M: usize = 13;
/// Damping ratios of the two second-order sections of the surface model's fourth-order
/// Butterworth low-pass.
pub const BUTTERWORTH: [f64; 2] = [0.923_879_532_511_286_7, 0.382_683_432_365_089_8];

type D = Dual<NX>;

pub use crate::estimates::{InnovationStats, LoadSinkages, PemReport, StaticSinkage, SurfaceModel};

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
}

/// One measurement: time, channel index, value.
#[derive(Debug, Clone, Copy)]
struct Meas {
    t: f64,
    ch: u8,
    y: f64,
}

/// A run prepared for the filter: the time-ordered measurements and the input.
#[derive(Debug, Clone)]
struct PreparedRun {
    name: String,
    params: Params,
    input: Sampled,
    meas: Vec<Meas>,
    /// Noise variance per channel index (of [`CHANNELS`]); NaN for a channel not used.
    r: [f64; 5],
    /// Whether that noise was estimated from the samples (else from the settings).
    estimated: [bool; 5],
    /// Process noise intensity on ω̇_m from the torque noise, (rad/s²)²·s.
    q_motor: f64,
    /// Extra intensity where the measured torque is not linear between its samples (a
    /// step between two samples of a 100 Hz torque channel puts half the step into the
    /// input for up to 10 ms: on the open set that alone tripled the motor-speed
    /// innovations after the step), on the run's grid.
    q_input: Vec<f64>,
    grid_rate: f64,
    /// The torque noise behind it, Nm.
    torque_sigma: f64,
    /// Index of the first measurement in the likelihood.
    first: usize,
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

/// A surface parameter estimated beside the model's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SurfaceParam {
    Rms,
    WavelengthMin,
    WavelengthMax,
}

impl SurfaceParam {
    fn name(self) -> &'static str {
        match self {
            SurfaceParam::Rms => "surface_rms",
            SurfaceParam::WavelengthMin => "surface_wavelength_min",
            SurfaceParam::WavelengthMax => "surface_wavelength_max",
        }
    }

    /// Bounds wide enough for any course: 10 µm to 10 cm of height, corners from 2 cm to
    /// 200 m.
    fn bounds(self) -> (f64, f64) {
        match self {
            SurfaceParam::Rms => (1e-5, 0.1),
            SurfaceParam::WavelengthMin => (0.02, 20.0),
            SurfaceParam::WavelengthMax => (0.5, 200.0),
        }
    }

    fn get(self, s: &SurfaceModel) -> f64 {
        match self {
            SurfaceParam::Rms => s.rms,
            SurfaceParam::WavelengthMin => s.wavelength_min,
            SurfaceParam::WavelengthMax => s.wavelength_max,
        }
    }

    fn set(self, s: &mut SurfaceModel, v: f64) {
        match self {
            SurfaceParam::Rms => s.rms = v,
            SurfaceParam::WavelengthMin => s.wavelength_min = v,
            SurfaceParam::WavelengthMax => s.wavelength_max = v,
        }
    }
}

/// The prediction-error problem in the optimizer's coordinates (logs of the positive
/// parameters) for argmin. Its parameter vector is the model's free parameters, then the
/// surface's free ones.
pub struct PemProblem<'a> {
    runs: Vec<PreparedRun>,
    fit: &'a FitSettings,
    pem: &'a PemSettings,
    extra: Vec<SurfaceParam>,
    /// Start and bounds of the whole parameter vector, physical values.
    initial: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    log: Vec<bool>,
    pub evaluations: AtomicUsize,
    last: ResidualCache,
}

impl std::fmt::Debug for PemProblem<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PemProblem({} runs)", self.runs.len())
    }
}

/// Per measurement in the likelihood: time, channel, innovation and its variance.
#[derive(Debug, Clone, Copy)]
struct Innov {
    t: f64,
    ch: u8,
    e: f64,
    s: f64,
}

impl<'a> PemProblem<'a> {
    pub fn new(runs: &[FitRun], fit: &'a FitSettings, pem: &'a PemSettings) -> Result<Self, Error> {
        let prepared = runs
            .iter()
            .map(|run| prepare(run, pem))
            .collect::<Result<Vec<_>, Error>>()?;
        let extra: Vec<SurfaceParam> = [
            (pem.surface.rms_free, SurfaceParam::Rms),
            (pem.surface.wavelength_min_free, SurfaceParam::WavelengthMin),
            (pem.surface.wavelength_max_free, SurfaceParam::WavelengthMax),
        ]
        .into_iter()
        .filter_map(|(free, p)| free.then_some(p))
        .collect();
        let mut initial = fit.initial.clone();
        let (mut lower, mut upper) = (fit.lower.clone(), fit.upper.clone());
        for p in &extra {
            initial.push(p.get(&pem.surface));
            lower.push(p.bounds().0);
            upper.push(p.bounds().1);
        }
        // Every parameter that cannot be negative is fitted in log space, also those that
        // may be zero (f0, c0, a0, a1): a sand parameter of exactly zero is not a sand, and
        // an interval computed in log space never crosses zero. The surface's are positive.
        let mut log: Vec<bool> = fit
            .free
            .iter()
            .zip(&fit.lower)
            .map(|(id, lo)| id.info().positive || (id.info().min >= 0.0 && *lo > 0.0))
            .collect();
        log.resize(initial.len(), true);
        Ok(PemProblem {
            runs: prepared,
            fit,
            pem,
            extra,
            initial,
            lower,
            upper,
            log,
            evaluations: AtomicUsize::new(0),
            last: ResidualCache::default(),
        })
    }

    pub fn to_opt(&self, v: &[f64]) -> Vec<f64> {
        to_log(v, &self.log)
    }
    pub fn from_opt(&self, z: &[f64]) -> Vec<f64> {
        from_log(z, &self.log)
    }

    /// The surface model for a full parameter vector.
    fn surface_of(&self, values: &[f64]) -> SurfaceModel {
        let mut s = self.pem.surface;
        for (p, v) in self.extra.iter().zip(&values[self.fit.free.len()..]) {
            p.set(&mut s, *v);
        }
        s
    }

    /// Runs the filter over every run: per run, the innovations in the likelihood in time
    /// order. Runs go in parallel and are put together in order (thread-count independent).
    fn innovations(&self, values: &[f64]) -> Result<Vec<Vec<Innov>>, Error> {
        use rayon::prelude::*;
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let surface = self.surface_of(values);
        self.runs
            .par_iter()
            .map(|run| {
                let mut p = run.params;
                for (id, v) in self.fit.free.iter().zip(values) {
                    p.set(*id, *v);
                }
                filter_run(run, &p, &surface, None).map_err(|e| {
                    let named: Vec<String> = self
                        .names()
                        .iter()
                        .zip(values)
                        .map(|(n, v)| format!("{n} = {v:e}"))
                        .collect();
                    Error::msg(format!("run `{}`: {e} with {}", run.name, named.join(", ")))
                })
            })
            .collect()
    }

    /// Residuals whose squares sum to the negative log-likelihood (up to a constant): per
    /// run, first every `e/√S`, then every `√ln(S/R)`.
    fn residuals_of(&self, outs: &[Vec<Innov>]) -> Vec<f64> {
        let mut r = Vec::with_capacity(2 * outs.iter().map(Vec::len).sum::<usize>());
        for (run, innov) in self.runs.iter().zip(outs) {
            r.extend(innov.iter().map(|i| i.e / i.s.sqrt()));
            r.extend(
                innov
                    .iter()
                    .map(|i| (i.s / run.r[i.ch as usize]).ln().max(0.0).sqrt()),
            );
        }
        r
    }

    fn residuals(&self, values: &[f64]) -> Result<Vec<f64>, Error> {
        Ok(self.residuals_of(&self.innovations(values)?))
    }

    /// Per innovation in the likelihood, the indices of its two residuals: run after run,
    /// the residuals are the run's `e/√S` and then as many `√ln(S/R)`.
    fn row_pairs(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let mut offset = 0;
        self.runs.iter().flat_map(move |run| {
            let n = run.meas.len() - run.first.min(run.meas.len());
            let start = offset;
            offset += 2 * n;
            (start..start + n).map(move |a| (a, a + n))
        })
    }

    /// What the Jacobian is taken of: the residuals with `ln(S/R)` in place of its root,
    /// which is smooth where `S` approaches `R`.
    fn log_variances(&self, values: &[f64]) -> Result<Vec<f64>, Error> {
        let mut r = self.residuals(values)?;
        self.square_the_roots(&mut r);
        Ok(r)
    }

    /// `√ln(S/R)` → `ln(S/R)` in a residual vector.
    fn square_the_roots(&self, r: &mut [f64]) {
        for (_, b) in self.row_pairs() {
            r[b] *= r[b];
        }
    }

    /// The working residuals of Fisher scoring that go with the Jacobian's rows: `e/√S`
    /// and `(1 − e²/S)/√2`, so that `Jᵀw` is the gradient of the negative log-likelihood.
    fn working_residuals(&self, r: &[f64]) -> Vec<f64> {
        let mut w = r.to_vec();
        for (a, b) in self.row_pairs() {
            w[b] = (1.0 - r[a] * r[a]) / std::f64::consts::SQRT_2;
        }
        w
    }

    /// The negative log-likelihood of run `run` alone at `values` (`½ Σ e²/S + ln S`), with
    /// the measurements of `shifted` (channel names) moved earlier by `offset` s, as if
    /// their source lagged by that much. Only the shifted channels' measurements whose own
    /// instants lie in `window` (s) are kept, at every offset, and no measurement after
    /// the window's end, so that likelihoods at different offsets sum the same terms and
    /// compare, and the pass stops at the window's end ([`crate::clock`]).
    pub fn run_nll_shifted(
        &self,
        values: &[f64],
        run: usize,
        shifted: &[&str],
        offset: f64,
        window: (f64, f64),
    ) -> Result<f64, Error> {
        let base = self
            .runs
            .get(run)
            .ok_or_else(|| Error::msg(format!("no fit run {run}")))?;
        let which: Vec<u8> = CHANNELS
            .iter()
            .enumerate()
            .filter(|(_, c)| shifted.contains(c))
            .map(|(i, _)| i as u8)
            .collect();
        let mut r = base.clone();
        r.meas = base
            .meas
            .iter()
            .filter_map(|m| {
                if !which.contains(&m.ch) {
                    return (m.t <= window.1).then_some(*m);
                }
                (m.t >= window.0 && m.t <= window.1).then_some(Meas {
                    t: m.t - offset,
                    ..*m
                })
            })
            .collect();
        r.meas.sort_by(|a, b| a.t.total_cmp(&b.t));
        r.first = r.meas.partition_point(|m| m.t < self.pem.burn_in);
        let mut p = r.params;
        for (id, v) in self.fit.free.iter().zip(values) {
            p.set(*id, *v);
        }
        let innov = filter_run(&r, &p, &self.surface_of(values), None)?;
        Ok(innov
            .iter()
            .map(|i| 0.5 * (i.e * i.e / i.s + i.s.ln()))
            .sum())
    }

    /// Names of the full parameter vector.
    pub fn names(&self) -> Vec<&'static str> {
        let mut n: Vec<&'static str> = self.fit.free.iter().map(|id| id.name()).collect();
        n.extend(self.extra.iter().map(|p| p.name()));
        n
    }
}

/// A run's measurements in time order, its noise levels and its input.
fn prepare(run: &FitRun, pem: &PemSettings) -> Result<PreparedRun, Error> {
    let d = &run.data;
    let tq = d
        .signal("motor_torque")
        .ok_or_else(|| Error::msg(format!("run `{}` has no motor_torque", d.name)))?;
    let input = Sampled::new(0.0, 1.0 / d.rate, tq.to_vec())?;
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
                estimate_noise(&s.t, &s.v).ok_or_else(|| {
                    Error::msg(format!(
                        "run `{}`, channel `{ch}`: too few samples ({}) to estimate its noise",
                        d.name,
                        s.v.len()
                    ))
                })?
            }
        };
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(Error::msg(format!(
                "run `{}`, channel `{ch}`: measurement noise {sigma} must be positive",
                d.name
            )));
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

impl Operator for PemProblem<'_> {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    /// The residuals at `z`: the remembered ones when they are for `z` (the solver starts
    /// where the fit evaluated the initial likelihood), else evaluated and remembered.
    fn apply(&self, z: &Vec<f64>) -> Result<Vec<f64>, Error> {
        self.last
            .base(z, |x: &[f64]| self.residuals(&self.from_opt(x)))
    }
}

/// The Jacobian in Fisher-scoring form: per innovation the rows `∂e/√S` (that is
/// `∂(e/√S) + ½ (e/√S) ∂ln S`) and `∂ln S/√2`, whose `JᵀJ` is the Fisher information of the
/// Gaussian likelihood. The rows of plain Gauss–Newton, `∂(e/√S)` and `∂√ln(S/R)`, put
/// `(∂ln S)²/(4 ln(S/R))` in place of `½(∂ln S)²`: where `S` is mostly measurement noise
/// (`S/R` near 1) that overstates the curvature along everything that moves `S` many times
/// over. On the open set Fisher scoring took 18 iterations and 156 evaluations where
/// Gauss–Newton took 22 and 187.
impl Jacobian for PemProblem<'_> {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, z: &Vec<f64>) -> Result<Mat<f64>, Error> {
        let upper = self.to_opt(&self.upper);
        let r0 = self
            .last
            .base(z, |x: &[f64]| self.residuals(&self.from_opt(x)))?;
        let mut base = r0.clone();
        self.square_the_roots(&mut base);
        let mut j = crate::lm::fd_jacobian(
            &|x: &[f64]| self.log_variances(&self.from_opt(x)),
            z,
            &base,
            &upper,
            1e-5,
        )?;
        for (a, b) in self.row_pairs() {
            for c in 0..j.ncols() {
                let dln = j[(b, c)];
                j[(a, c)] += 0.5 * r0[a] * dln;
                j[(b, c)] = dln / std::f64::consts::SQRT_2;
            }
        }
        Ok(j)
    }
}

/// Fisher scoring (the working residuals of `PemProblem::working_residuals`).
impl crate::lm::WorkingResiduals for PemProblem<'_> {
    fn working(&self, r: &[f64]) -> Option<Vec<f64>> {
        Some(self.working_residuals(r))
    }

    /// The Jacobian's rows are derivatives of `e/√S₀` (`S₀` held at `r`'s point) and
    /// `ln S/√2`.
    fn model_change(&self, r: &[f64], r_new: &[f64]) -> Vec<f64> {
        let mut d = vec![0.0; r.len()];
        for (a, b) in self.row_pairs() {
            let dln = r_new[b] * r_new[b] - r[b] * r[b];
            d[a] = r_new[a] * (0.5 * dln).exp() - r[a];
            d[b] = dln / std::f64::consts::SQRT_2;
        }
        d
    }
}

// ---------------------------------------------------------------------------------------
// The filter.

/// The model's state (with the distance slot, unused: the surface is a state here) from the
/// filter's.
#[inline(always)]
fn model_state<T: Scalar>(s: &[T; NX]) -> [T; NSTATE] {
    let mut x = [T::cst(0.0); NSTATE];
    x[..8].copy_from_slice(&s[..8]);
    x
}

/// Filter constants for one run and one parameter set.
struct Filt<'p> {
    plant: &'p Plant,
    alpha: f64,
    beta: f64,
    sigma2: f64,
}

impl Filt<'_> {
    /// The augmented right-hand side.
    #[inline(always)]
    fn f<T: Scalar>(&self, s: &[T; NX], t_m: f64) -> [T; NX] {
        let x = model_state(s);
        let ev = self.plant.eval_t(&x, T::cst(t_m), s[Y] - s[M]);
        let v = s[idx::V].abs();
        let mut out = [T::cst(0.0); NX];
        out[..8].copy_from_slice(&ev.dx[..8]);
        out[H1] = -(v * self.alpha) * s[H1];
        let (b2, z1, z2) = (
            self.beta * self.beta,
            2.0 * BUTTERWORTH[0] * self.beta,
            2.0 * BUTTERWORTH[1] * self.beta,
        );
        out[Y1] = v * s[U1];
        out[U1] = v * ((s[H1] - s[Y1]) * b2 - s[U1] * z1);
        out[Y] = v * s[U];
        out[U] = v * ((s[Y1] - s[Y]) * b2 - s[U] * z2);
        out[M] = v * self.alpha * (s[Y] - s[M]);
        out
    }

    /// The acceleration an accelerometer channel measures (`ch` 3: the body's, 4: the
    /// knuckle's); each speed channel measures a state and is read off directly.
    #[inline(always)]
    fn h<T: Scalar>(&self, s: &[T; NX], t_m: f64, ch: u8) -> T {
        let x = model_state(s);
        let ev = self.plant.eval_t(&x, T::cst(t_m), s[Y] - s[M]);
        if ch == 3 {
            -ev.dx[idx::V_M2]
        } else {
            let v = s[idx::V].abs();
            let h_dot = v * s[U] - v * self.alpha * (s[Y] - s[M]);
            self.plant.a_tire_t(&x, &ev, h_dot)
        }
    }

    /// `∂f/∂x` at `s`, written into `a`.
    #[inline(always)]
    fn jac_f(&self, s: &Vx, t_m: f64, a: &mut Mx) {
        let sd: [D; NX] = std::array::from_fn(|i| D::var(s[i], i));
        let fd = self.f(&sd, t_m);
        for i in 0..NX {
            a[i] = fd[i].d;
        }
    }

    /// RK4 of the mean over `dt` in steps of at most [`MEAN_STEP`].
    #[inline(always)]
    fn advance_mean(&self, s: &mut Vx, t: f64, dt: f64, input: &Sampled) {
        let n = ((dt / MEAN_STEP) - 1e-9).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for j in 0..n {
            let ts = t + j as f64 * h;
            let (u0, um, u1) = (input.at(ts), input.at(ts + 0.5 * h), input.at(ts + h));
            let k1 = self.f(s, u0);
            let k2 = self.f(&axpy(s, 0.5 * h, &k1), um);
            let k3 = self.f(&axpy(s, 0.5 * h, &k2), um);
            let k4 = self.f(&axpy(s, h, &k3), u1);
            for i in 0..NX {
                s[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
            }
        }
    }
}

/// Longest RK4 step of the filter's mean, s. The fastest mode of the linearized model is
/// about 100 rad/s on the open set (`|λ| Δ` = 0.1 against RK4's stability limit of 2.8), so
/// the step is set by accuracy: the open set's negative log-likelihood at its optimum is
/// 56 554.47 with 0.25 ms steps, 56 554.45 with 0.5 ms and 56 554.00 with 1 ms, every
/// estimate the same to 0.01 points and every fit taking the same iterations (sample 19,
/// open set 17, run 01 31). Half a unit of likelihood is about 1/400 of the 178 that the
/// covariance step's discretization moves it by (BENCHMARKS.md), and 1 ms steps halve the
/// mean's share of a filter pass (a quarter of it at 0.5 ms): the open-set fit 9.01 s →
/// 7.44 s.
const MEAN_STEP: f64 = 1e-3;

#[inline(always)]
fn axpy(x: &Vx, a: f64, k: &Vx) -> Vx {
    let mut o = *x;
    for i in 0..NX {
        o[i] += a * k[i];
    }
    o
}

/// Runs the filter over one run; with `track`, also records the filtered surface height
/// `(distance, h)` after every measurement update.
///
/// The pass is compiled twice, for the x86-64 baseline and for AVX2, and runs as the CPU
/// allows ([`pulp::Arch::dispatch`], detected once and cached): everything it calls is
/// inlined into it (the covariance kernels of [`crate::kalman`], the model's right-hand
/// side on dual numbers), so their loops along rows and the dual numbers' gradient arrays
/// become four-lane instructions. Lanes are different elements, never parts of one sum, and
/// the only fused multiply-adds are explicit ones, rounded once on either build
/// ([`crate::kalman`]), so both builds give the same bits.
fn filter_run(
    run: &PreparedRun,
    params: &Params,
    surface: &SurfaceModel,
    track: Option<&mut SurfaceTrack>,
) -> Result<Vec<Innov>, Error> {
    struct Pass<'a, 'b> {
        run: &'a PreparedRun,
        params: &'a Params,
        surface: &'a SurfaceModel,
        track: Option<&'b mut SurfaceTrack>,
    }
    impl pulp::WithSimd for Pass<'_, '_> {
        type Output = Result<Vec<Innov>, Error>;
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _: S) -> Self::Output {
            filter_pass(self.run, self.params, self.surface, self.track)
        }
    }
    pulp::Arch::new().dispatch(Pass {
        run,
        params,
        surface,
        track,
    })
}

#[inline(always)]
fn filter_pass(
    run: &PreparedRun,
    params: &Params,
    surface: &SurfaceModel,
    mut track: Option<&mut SurfaceTrack>,
) -> Result<Vec<Innov>, Error> {
    let plant = Plant::new(params);
    let filt = Filt {
        plant: &plant,
        alpha: 2.0 * std::f64::consts::PI / surface.wavelength_max,
        beta: 2.0 * std::f64::consts::PI / surface.wavelength_min,
        sigma2: surface.rms * surface.rms,
    };
    // The start: the first measured speeds and the quasi-static states for that slip.
    let first_of = |ch: u8| run.meas.iter().find(|m| m.ch == ch).map(|m| m.y);
    let v0 = first_of(2).unwrap_or(0.0);
    let ww0 = first_of(1).unwrap_or(v0 / params.vehicle.tire_radius);
    let wm0 = first_of(0).unwrap_or(ww0 * params.vehicle.gear_ratio);
    let x0 = plant.window_state(wm0, ww0, v0);
    let mut s = [0.0; NX];
    s[..8].copy_from_slice(&x0[..8]);
    let mut p = [[0.0; NX]; NX];
    let diag0 = [
        run.r[0].max(1e-4) * 4.0,
        run.r[1].max(1e-6) * 4.0,
        run.r[2].max(1e-4) * 4.0,
        (50.0 / params.vehicle.shaft_stiffness).powi(2),
        200.0f64.powi(2),
        filt.sigma2 + 1e-6,
        filt.sigma2 + 1e-6,
        0.01f64.powi(2),
        filt.sigma2,
        filt.sigma2,
        filt.sigma2 * filt.beta * filt.alpha,
        filt.sigma2,
        filt.sigma2 * filt.beta * filt.alpha,
        filt.sigma2,
    ];
    for i in 0..NX {
        p[i][i] = if diag0[i].is_finite() { diag0[i] } else { 1.0 };
    }
    // The sinkage and the surface start correlated: z_t = z_0 + h.
    for &(a, b) in &[
        (5usize, 6usize),
        (H1, Y1),
        (H1, Y),
        (Y1, Y),
        (Y1, M),
        (Y, M),
        (H1, M),
    ] {
        let c = 0.9 * (p[a][a] * p[b][b]).sqrt();
        p[a][b] = c;
        p[b][a] = c;
    }
    let mut q = [0.0; NX];
    q[idx::OMEGA_M] = run.q_motor;
    let (mut scratch, mut sparse) = (kalman::Scratch::default(), kalman::SparseA::default());
    let mut innov = Vec::with_capacity(run.meas.len() - run.first.min(run.meas.len()));
    let mut t = 0.0;
    let mut distance = 0.0;
    const MAX_DT: f64 = 2e-3;
    for (k, m) in run.meas.iter().enumerate() {
        // Propagate to the measurement in intervals of at most 2 ms, each with its own A.
        while m.t > t + 1e-12 {
            let dt = (m.t - t).min(MAX_DT);
            filt.jac_f(&s, run.input.at(t), sparse.values_mut());
            sparse.refresh();
            q[H1] = 2.0 * filt.alpha * s[idx::V].abs() * filt.sigma2;
            let gi = ((t * run.grid_rate) as usize).min(run.q_input.len().saturating_sub(1));
            q[idx::OMEGA_M] = run.q_motor + run.q_input.get(gi).copied().unwrap_or(0.0);
            kalman::propagate(&mut p, &sparse, &q, dt, &mut scratch);
            let v_before = s[idx::V];
            filt.advance_mean(&mut s, t, dt, &run.input);
            distance += 0.5 * (v_before + s[idx::V]) * dt;
            t += dt;
            if !s.iter().all(|v| v.is_finite()) {
                return Err(Error::msg(format!(
                    "the filter's state is not finite at t = {t:.3} s"
                )));
            }
        }
        // A speed channel measures one state: its row is one-hot, and the dual numbers
        // (the same value and row, bit for bit) are left out.
        let (hv, hrow) = match m.ch {
            0..=2 => {
                let i = [idx::OMEGA_M, idx::OMEGA_W, idx::V][m.ch as usize];
                let mut row = [0.0; NX];
                row[i] = 1.0;
                (s[i], row)
            }
            _ => {
                let sd: [D; NX] = std::array::from_fn(|i| D::var(s[i], i));
                let hd = filt.h(&sd, run.input.at(m.t), m.ch);
                (hd.v, hd.d)
            }
        };
        let e = m.y - hv;
        let r = run.r[m.ch as usize];
        let sv = kalman::update(&mut s, &mut p, &hrow, e, r);
        if !(sv.is_finite() && sv > 0.0) {
            return Err(Error::msg(format!(
                "the innovation variance is not positive at t = {:.3} s",
                m.t
            )));
        }
        if let Some(tr) = track.as_deref_mut() {
            // One point per distinct distance: measurements at one instant update in turn.
            match tr.x.last() {
                Some(&x) if x >= distance => *tr.h.last_mut().expect("as long as x") = s[Y] - s[M],
                _ => {
                    tr.x.push(distance);
                    tr.h.push(s[Y] - s[M]);
                    tr.t.push(m.t);
                }
            }
        }
        if k >= run.first {
            innov.push(Innov {
                t: m.t,
                ch: m.ch,
                e,
                s: sv,
            });
        }
    }
    Ok(innov)
}

/// The surface height the filter estimated along a run: `h` at distance `x` (m from the
/// run's start, integrated from the filter's speed), after each measurement update.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceTrack {
    pub x: Vec<f64>,
    pub h: Vec<f64>,
    /// The run time at which the filter was at `x`, s.
    pub t: Vec<f64>,
}

impl SurfaceTrack {
    /// The filter's distance at run time `t`, interpolated; 0 before the track, its last
    /// distance after it.
    pub fn distance_at(&self, t: f64) -> f64 {
        let k = self.t.partition_point(|&ti| ti <= t);
        match k {
            0 => 0.0,
            k if k == self.t.len() => self.x.last().copied().unwrap_or(0.0),
            k => {
                let (t0, t1) = (self.t[k - 1], self.t[k]);
                let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
                self.x[k - 1] + w * (self.x[k] - self.x[k - 1])
            }
        }
    }
}

/// Every run's surface as the filter estimated it at `estimate`, for the windowed fit
/// percent ([`crate::fit::FitProblem::with_surfaces`]); `None` for a run the filter cannot
/// track (its windows stay on a flat surface).
pub fn window_surfaces(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    estimate: &[f64],
    surface: &SurfaceModel,
) -> Vec<Option<crate::fit::WindowSurface>> {
    runs.iter()
        .map(|run| {
            let track = surface_track(run, fit, pem, estimate, surface).ok()?;
            let profile = sandvib_model::Surface::from_profile(&track.x, &track.h, 0.01).ok()?;
            let distance = run.data.t.iter().map(|&t| track.distance_at(t)).collect();
            Some(crate::fit::WindowSurface {
                surface: profile,
                distance,
            })
        })
        .collect()
}

/// The surface under `run` as the filter estimates it with the fitted `values` (the free
/// parameters of `fit`, then the free surface parameters, as [`FitResult::estimate`] and
/// [`PemReport`] give them). Validation replays a run on it, so that a free run sees the
/// excitation the measured run saw instead of another realization of the course.
pub fn surface_track(
    run: &FitRun,
    fit: &FitSettings,
    pem: &PemSettings,
    estimate: &[f64],
    surface: &SurfaceModel,
) -> Result<SurfaceTrack, Error> {
    let prepared = prepare(run, pem)?;
    let mut p = run.params;
    for (id, v) in fit.free.iter().zip(estimate) {
        p.set(*id, *v);
    }
    let mut track = SurfaceTrack::default();
    filter_run(&prepared, &p, surface, Some(&mut track))?;
    Ok(track)
}

// ---------------------------------------------------------------------------------------
// The fit.

/// Factors on the configured start of the low-pass corner that [`corner_start`] tries.
const CORNER_GRID: [f64; 7] = [0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0];

/// The start of the surface's low-pass corner λ_c when it is estimated: of the configured
/// start times 2^k, k = −3 … 3 (within its bounds), the one with the lowest negative
/// log-likelihood at the start of the other parameters, one filter pass each, in parallel.
/// Its residuals stay in the problem's cache, so the solver's first evaluation is this one.
///
/// Why: λ_c decides how much short-wavelength surface the filter expects, and so the
/// knuckle accelerometer's innovation variance; far from the course's value the likelihood
/// is dominated by it. From the recovery start with λ_c at the default 2 m the sample fit's
/// negative log-likelihood starts at 6.0e6 and takes 19 iterations to its optimum 6.49e4;
/// from the grid's choice, 0.5 m (the fits estimate 0.6 m there and on the open set), it
/// starts at 6.6e4 and takes 7, the open set 17 → 8, run 01 alone 31 → 29, to the same
/// optima.
fn corner_start(problem: &PemProblem, x0: &mut [f64]) -> Result<(), Error> {
    use rayon::prelude::*;
    let Some(pos) = problem
        .extra
        .iter()
        .position(|p| *p == SurfaceParam::WavelengthMin)
    else {
        return Ok(());
    };
    let i = problem.fit.free.len() + pos;
    let (lo, hi) = (problem.lower[i], problem.upper[i]);
    let mut candidates: Vec<f64> = CORNER_GRID
        .iter()
        .map(|f| (x0[i] * f).clamp(lo, hi))
        .collect();
    candidates.dedup();
    let tried: Vec<Option<(f64, Vec<f64>)>> = candidates
        .par_iter()
        .map(|&c| {
            let mut v = x0.to_vec();
            v[i] = c;
            let r = problem.residuals(&v).ok()?;
            let nll = crate::lm::cost_of(&r);
            nll.is_finite().then_some((nll, r))
        })
        .collect();
    // The first of equal likelihoods, so that the choice does not depend on the threads.
    let best = tried
        .into_iter()
        .zip(&candidates)
        .filter_map(|(t, c)| t.map(|(nll, r)| (nll, r, *c)))
        .reduce(|a, b| if b.0 < a.0 { b } else { a });
    // Where the filter fails at every candidate the configured start stays, and the
    // solver's first evaluation reports why.
    if let Some((_, r, c)) = best {
        x0[i] = c;
        let z0 = problem.to_opt(x0);
        problem.last.residuals(&z0, |_| Ok(r.clone()))?;
    }
    Ok(())
}

/// A warning per parameter that ended on one of its bounds (`z` in the solver's
/// coordinates), naming the parameters correlated with it beyond 0.95.
///
/// Why: there the likelihood would move it further, so the estimate is the bound's, not
/// the data's, and the intervals, from the curvature at that point, are conditional on it.
/// Measured on generated days with all three runs at one load (`examples/coverage`,
/// `COVERAGE_OTHER_LOAD=vehicles/ev-csuv.toml`, 10 days): a1 at its lower bound every day,
/// a0 +50 % with the truth outside its interval every day, e0 +4.8 % likewise; with a0 and a1
/// held at the truth the negative log-likelihood is 51–56 higher, so no interval from this
/// likelihood would hold the truth there: the fit must say that it does not know.
fn at_bounds(
    problem: &PemProblem,
    z: &[f64],
    names: &[&str],
    correlation: &[Vec<f64>],
) -> Vec<String> {
    let (lower, upper) = (
        problem.to_opt(&problem.lower),
        problem.to_opt(&problem.upper),
    );
    (0..z.len())
        .filter_map(|i| {
            let (side, bound) = if z[i] <= lower[i] {
                ("lower", problem.lower[i])
            } else if z[i] >= upper[i] {
                ("upper", problem.upper[i])
            } else {
                return None;
            };
            let linked: Vec<&str> = (0..z.len())
                .filter(|&j| j != i && correlation[i][j].abs() > 0.95)
                .map(|j| names[j])
                .collect();
            let others = if linked.is_empty() {
                String::new()
            } else {
                format!(
                    "; the intervals of {} assume it there and may not hold the truth",
                    linked.join(", ")
                )
            };
            Some(format!(
                "{}: ended at its {side} bound {bound:.4e}: the likelihood would move it further, so the estimate is the bound's, not the data's{others}",
                names[i]
            ))
        })
        .collect()
}

/// RMS of `h` over RMS of `h₁` for the surface model: the OU spectrum `2α/(α² + k²)`
/// through the Butterworth sections `Π β⁴/((β² − k²)² + (2ζβk)²)` and the high-pass
/// `k²/(α² + k²)`,
/// integrated numerically (a log-spaced trapezoid over six decades either side of the
/// corners).
fn height_rms_ratio(s: &SurfaceModel) -> f64 {
    let alpha = std::f64::consts::TAU / s.wavelength_max;
    let beta = std::f64::consts::TAU / s.wavelength_min;
    let (lo, hi) = ((alpha.min(beta) * 1e-6).ln(), (alpha.max(beta) * 1e6).ln());
    let n = 4000;
    let f = |k: f64| {
        let lp2: f64 = BUTTERWORTH
            .iter()
            .map(|z| beta.powi(4) / ((beta * beta - k * k).powi(2) + (2.0 * z * beta * k).powi(2)))
            .product();
        let hp = k * k / (alpha * alpha + k * k);
        2.0 * alpha / (alpha * alpha + k * k) * lp2 * hp * k
    };
    let h = (hi - lo) / n as f64;
    let integral: f64 = (0..=n)
        .map(|i| {
            let w = if i == 0 || i == n { 0.5 } else { 1.0 };
            w * f((lo + i as f64 * h).exp())
        })
        .sum::<f64>()
        * h;
    // ∫₀^∞ 2α/(α² + k²) dk / π = 1: the OU variance is σ_h².
    (integral / std::f64::consts::PI).sqrt()
}

/// Upper tail of the χ² distribution with `k` degrees of freedom at `x` (Wilson–Hilferty
/// normal approximation, accurate to a few per cent of p for k ≥ 10, which is enough to
/// decide at 1 %).
fn chi2_sf(x: f64, k: usize) -> f64 {
    let k = k as f64;
    let z = ((x / k).cbrt() - (1.0 - 2.0 / (9.0 * k))) / (2.0 / (9.0 * k)).sqrt();
    0.5 * erfc(z / std::f64::consts::SQRT_2)
}

/// Complementary error function (Numerical Recipes' erfcc, |rel. error| < 1.2e-7).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.26551223
            + t * (1.00002368
                + t * (0.37409196
                    + t * (0.09678418
                        + t * (-0.18628806
                            + t * (0.27886807
                                + t * (-1.13520398
                                    + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277)))))))))
            .exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// Mean, standard deviation, lag-1 autocorrelation and the Ljung–Box statistic over `lags`.
fn whiteness(x: &[f64], lags: usize) -> (f64, f64, f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let std = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    let acf = crate::validate::autocorrelation(x, lags);
    let q = n
        * (n + 2.0)
        * acf
            .iter()
            .enumerate()
            .skip(1)
            .map(|(k, r)| r * r / (n - k as f64))
            .sum::<f64>();
    (mean, std, acf.get(1).copied().unwrap_or(0.0), q)
}

/// The most free parameters (model and surface) the fit takes: the score of one
/// innovation is a fixed-size array.
const MAX_FREE: usize = 16;

/// The prediction-error fit. `fit` gives the free model parameters, their start and bounds
/// and the iteration limit (its window settings are used only for the windowed fit percent
/// reported beside the likelihood, so that the calibration gate reads the same figure for
/// both methods).
pub fn fit(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    progress: Option<ProgressFn>,
) -> Result<FitResult, Error> {
    let mut res = fit_once(runs, fit, pem, progress.clone(), Vec::new())?;
    if let Some(split) = StaticSplit::of(runs, fit, &res) {
        split.apply(runs, fit, pem, progress, &mut res)?;
    } else if let Some(line) = LoadLine::of(runs, fit, &res) {
        line.apply(&mut res);
    }
    Ok(res)
}

/// At one static load the data determine the static sinkage `S = a0 F_z + a1` but not how
/// it splits between a0 and a1 (SPEC §6). The likelihood's dynamics do say something about
/// the split (the knuckle sees `a0` through `1/(1 + e a0 c1)`), but that is biased by the
/// filter's own approximations and the course's spectrum: on generated one-load days a0
/// came out +48 … +52 % with the truth outside its interval on 10 of 10 (+35 … +49 % even
/// on surfaces drawn from the filter's own model), on open-set runs 01 and 02 +49 %, while
/// two loads put it within 2 % (BENCHMARKS.md "One load"). So the split is reported as
/// what it is, not determined: a0 and a1 over the line `a0 F_z + a1 = S` (S within its 95 %
/// interval) inside their bounds, and every other parameter's interval widened to hold the
/// fits with the split held at either end of that line. With the split at the truth those
/// fits put e0 within 0.6 % where the free fit had it +4.4 … +4.9 % and outside.
struct StaticSplit {
    ia0: usize,
    ia1: usize,
    /// The mean static load `(m_1 + m_2) g` of the fit runs, and the least and the
    /// largest, N.
    load: f64,
    loads: (f64, f64),
    sum: f64,
    sum_ci: (f64, f64),
    a0_bounds: (f64, f64),
    a1_bounds: (f64, f64),
}

/// Whether the static loads of the fit runs leave the split of `a0 F_z + a1` to the
/// dynamics: one load (equal to 1e-9), or loads that differ too little for the data to
/// split the sinkage, which the correlation of a0 and a1 beyond 0.95 (the identifiability
/// warning's threshold) says. Why the second: a second load of +2 % and +5 %
/// (`examples/coverage` with its third run at +20 and +50 kg) put a0 at +38 and +13 %, the
/// truth outside its interval on 5 of 5 days each.
fn split_undetermined(loads: &[f64], a0_a1_correlation: f64) -> bool {
    let (lo, hi) = load_range(loads);
    !loads.is_empty() && (hi - lo <= 1e-9 * hi.abs() || a0_a1_correlation.abs() > 0.95)
}

/// The indices of a0 and a1 among the free parameters, when both are free.
fn split_indices(fit: &FitSettings) -> Option<(usize, usize)> {
    let at = |id| fit.free.iter().position(|p| *p == id);
    Some((
        at(sandvib_model::ParamId::A0)?,
        at(sandvib_model::ParamId::A1)?,
    ))
}

/// The standard error of the static sinkage `a0 F_z + a1` at `load`, from the fit's
/// standard errors of a0 and a1 (at `ia`) and their correlation.
fn sum_std(res: &FitResult, (ia0, ia1): (usize, usize), load: f64) -> f64 {
    let (s0, s1) = (res.std_error[ia0], res.std_error[ia1]);
    let rho = res.correlation[ia0][ia1];
    ((load * s0).powi(2) + s1 * s1 + 2.0 * load * rho * s0 * s1)
        .max(0.0)
        .sqrt()
}

/// The interval `sum ± half` of the static sinkage `a0 F_z + a1` at `load`, within what the
/// bounds of a0 and a1 allow. Where the data hardly determine the sinkage (a fit on the
/// motor speed alone of one sample run: 2.89e-2 ± 3.06e-2 m) the symmetric interval
/// reached below zero, a sinkage no split within the bounds can give.
fn sinkage_interval(
    sum: f64,
    half: f64,
    load: f64,
    (a0_lo, a0_hi): (f64, f64),
    (a1_lo, a1_hi): (f64, f64),
) -> (f64, f64) {
    (
        (sum - half).max(a0_lo * load + a1_lo),
        (sum + half).min(a0_hi * load + a1_hi),
    )
}

/// The static load `(m_1 + m_2) g` of each fit run, N.
fn static_loads(runs: &[FitRun]) -> Vec<f64> {
    runs.iter()
        .map(|r| Plant::new(&r.params).static_load())
        .collect()
}

/// The least and the largest of the loads.
fn load_range(loads: &[f64]) -> (f64, f64) {
    loads
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), l| {
            (a.min(*l), b.max(*l))
        })
}

impl StaticSplit {
    /// The split when a0 and a1 are both free and every fit run has the same static load
    /// (to 1e-9), or the loads differ but a0 and a1 correlate beyond 0.95; `None`
    /// otherwise.
    fn of(runs: &[FitRun], fit: &FitSettings, res: &FitResult) -> Option<StaticSplit> {
        let (ia0, ia1) = split_indices(fit)?;
        let loads = static_loads(runs);
        let (lo, hi) = load_range(&loads);
        let load = loads.iter().sum::<f64>() / loads.len() as f64;
        let rho = res.correlation[ia0][ia1];
        if !split_undetermined(&loads, rho) {
            return None;
        }
        let (a0, a1) = (res.estimate[ia0], res.estimate[ia1]);
        let sum = a0 * load + a1;
        let half = 1.96 * sum_std(res, (ia0, ia1), load);
        if !(sum.is_finite() && half.is_finite()) {
            return None;
        }
        let a0_bounds = (fit.lower[ia0], fit.upper[ia0]);
        let a1_bounds = (fit.lower[ia1], fit.upper[ia1]);
        Some(StaticSplit {
            ia0,
            ia1,
            load,
            loads: (lo, hi),
            sum,
            sum_ci: sinkage_interval(sum, half, load, a0_bounds, a1_bounds),
            a0_bounds,
            a1_bounds,
        })
    }

    /// The split `(a0, a1)` with the largest (`max`) or smallest a0 on the line
    /// `a0 F_z + a1 = sum` inside both bounds.
    fn end(&self, sum: f64, max: bool) -> (f64, f64) {
        // The largest a0 leaves a1 at its lower bound, the smallest at its upper.
        let a1 = if max {
            self.a1_bounds.0
        } else {
            self.a1_bounds.1
        };
        let a0 = ((sum - a1) / self.load).clamp(self.a0_bounds.0, self.a0_bounds.1);
        (
            a0,
            (sum - a0 * self.load).clamp(self.a1_bounds.0, self.a1_bounds.1),
        )
    }

    fn apply(
        &self,
        runs: &[FitRun],
        fit: &FitSettings,
        pem: &PemSettings,
        progress: Option<ProgressFn>,
        res: &mut FitResult,
    ) -> Result<(), Error> {
        let (ia0, ia1) = (self.ia0, self.ia1);
        // a0 and a1 over the line, S anywhere in its interval.
        let (s_lo, s_hi) = self.sum_ci;
        res.ci95[ia0] = (self.end(s_lo, false).0, self.end(s_hi, true).0);
        res.ci95[ia1] = (self.end(s_lo, true).1, self.end(s_hi, false).1);
        // The other parameters refitted with the split held at either end (S at its
        // estimate), from the estimate; an end within 1 % of the estimate's a0 is the
        // estimate itself.
        let keep: Vec<usize> = (0..fit.free.len())
            .filter(|i| *i != ia0 && *i != ia1)
            .collect();
        let pick = |v: &[f64]| keep.iter().map(|i| v[*i]).collect::<Vec<f64>>();
        let sub = FitSettings {
            free: keep.iter().map(|i| fit.free[*i]).collect(),
            initial: pick(&res.estimate),
            lower: pick(&fit.lower),
            upper: pick(&fit.upper),
            ..fit.clone()
        };
        let mut sub_pem = pem.clone();
        if let Some(p) = &res.pem {
            sub_pem.surface = SurfaceModel {
                rms_free: pem.surface.rms_free,
                wavelength_min_free: pem.surface.wavelength_min_free,
                wavelength_max_free: pem.surface.wavelength_max_free,
                ..p.model
            };
        }
        let (mut ends, mut failed) = (Vec::new(), Vec::new());
        for max in [false, true] {
            let (a0, a1) = self.end(self.sum, max);
            if ((a0 - res.estimate[ia0]) / res.estimate[ia0]).abs() < 0.01 {
                continue;
            }
            let held: Vec<FitRun> = runs
                .iter()
                .map(|r| {
                    let mut r = r.clone();
                    r.params.set(sandvib_model::ParamId::A0, a0);
                    r.params.set(sandvib_model::ParamId::A1, a1);
                    r
                })
                .collect();
            let shown = vec![(res.names[ia0], a0), (res.names[ia1], a1)];
            // A refit that fails (the filter can diverge at an end of the line) leaves the
            // fit's own result and says which end its intervals do not hold.
            let end = match fit_once(&held, &sub, &sub_pem, progress.clone(), shown) {
                Ok(end) => end,
                Err(e) => {
                    failed.push(format!(
                        "the refit with {} = {a0:.4e}, {} = {a1:.4e} failed ({e}), so the intervals do not hold that end of the line",
                        res.names[ia0], res.names[ia1]
                    ));
                    continue;
                }
            };
            for (k, i) in keep.iter().enumerate() {
                let (l, h) = end.ci95[k];
                let c = &mut res.ci95[*i];
                *c = (c.0.min(l), c.1.max(h));
            }
            let end_ci = end.pem.as_ref().and_then(|e| e.surface_rms_ci95);
            if let (Some(c), Some((l, h))) = (
                res.pem.as_mut().and_then(|m| m.surface_rms_ci95.as_mut()),
                end_ci,
            ) {
                *c = (c.0.min(l), c.1.max(h));
            }
            res.simulations += end.simulations;
            ends.push((a0, a1));
        }
        if let Some(p) = res.pem.as_mut() {
            p.static_sinkage = Some(StaticSinkage {
                load: self.load,
                sum: self.sum,
                sum_ci95: self.sum_ci,
                refits: ends.clone(),
            });
        }
        // The bound warnings of a0 and a1 said their intervals assume the bound; they no
        // longer do. The width warnings are those of the intervals before: made again.
        let (n0, n1) = (res.names[ia0], res.names[ia1]);
        let names = res.names.clone();
        res.warnings.retain(|w| {
            !(w.starts_with(&format!("{n0}: ended at"))
                || w.starts_with(&format!("{n1}: ended at"))
                || names
                    .iter()
                    .any(|n| w.starts_with(&format!("{n}: the 95 % interval"))))
        });
        for (i, name) in names.iter().enumerate() {
            res.warnings
                .extend(width_warning(name, res.estimate[i], res.ci95[i]));
        }
        let others: Vec<&str> = keep.iter().map(|i| res.names[*i]).collect();
        let which = if self.loads.1 - self.loads.0 > 1e-9 * self.load {
            format!(
                "the fit runs' static loads ({:.0} … {:.0} N) differ too little to split the static sinkage ({n0} and {n1} correlated beyond 0.95)",
                self.loads.0, self.loads.1
            )
        } else {
            format!("every fit run has one static load ({:.0} N)", self.load)
        };
        res.warnings.push(format!(
            "{which}: the data determine the static sinkage {n0} F_z + {n1} = {:.4e} m [{:.4e}, {:.4e}] at {:.0} N but not how it splits; {n0} and {n1} are given over that line within their bounds, and the intervals of {} also hold the refits with the split at {}. Runs at a load some 20 % apart (another sprung mass) separate them",
            self.sum,
            self.sum_ci.0,
            self.sum_ci.1,
            self.load,
            others.join(", "),
            if ends.is_empty() && failed.is_empty() {
                "the estimate".to_string()
            } else if ends.is_empty() {
                "neither end (below)".to_string()
            } else {
                ends.iter()
                    .map(|(a0, a1)| format!("{n0} = {a0:.4e}, {n1} = {a1:.4e}"))
                    .collect::<Vec<_>>()
                    .join(" and ")
            }
        ));
        res.warnings.extend(failed);
        Ok(())
    }
}

/// The split of the static sinkage between a0 and a1 that the fit runs' loads alone
/// determine, and no more: a0 and a1 are given intervals at least as wide as a line through
/// the static sinkages `S_i = a0 F_i + a1` at the distinct loads `F_i`, each with its
/// standard error from the fit, taken as independent measurements (`a0` its slope, `a1` its
/// intercept).
///
/// Why: the likelihood knows a0 also from the dynamics (the knuckle sees it through
/// `1/(1 + e a0 c1)`), and that knowledge is biased by the filter's approximations and the
/// course's spectrum; [`StaticSplit`] has the measurements at one load (open-set runs 01 and
/// 02: a0 +49 %, +42 % with the covariance step converged). Where the
/// loads differ, the sinkage's difference between them splits it without that bias, but
/// where they differ little the dynamics still pull: on generated days with the third run
/// at +100 kg (a load 10.5 % higher; `examples/coverage`), a0 came out +4 % and a1 −10 %
/// with the likelihood's intervals holding the truth on 1 and 0 of 5, while the loads'
/// line has a0 within ±10 … ±22 % (1σ) and holds it on 5 of 5. Taking the sinkages as
/// independent discards what the fit knows of their difference beyond each level; in every
/// case measured their covariance in the fit is positive (a1 is common to them; on the
/// +100 kg days with a0–a1 correlations down to −0.92 only just), so the line errs wide.
/// (With a correlation near −1 and loads far apart it could be negative.) At loads 20 % and
/// more apart (the sample and the open set) the line is some five times wider than the
/// likelihood's interval and still inside ±12 % for a0; the estimates are untouched.
struct LoadLine {
    ia0: usize,
    ia1: usize,
    report: LoadSinkages,
}

impl LoadLine {
    /// The line when a0 and a1 are both free and the fit runs have two or more distinct
    /// static loads (to 1e-9); `None` otherwise.
    fn of(runs: &[FitRun], fit: &FitSettings, res: &FitResult) -> Option<LoadLine> {
        let (ia0, ia1) = split_indices(fit)?;
        let mut loads = static_loads(runs);
        loads.sort_by(f64::total_cmp);
        loads.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs());
        let (a0, a1) = (res.estimate[ia0], res.estimate[ia1]);
        let sum: Vec<f64> = loads.iter().map(|f| a0 * f + a1).collect();
        let sd: Vec<f64> = loads.iter().map(|f| sum_std(res, (ia0, ia1), *f)).collect();
        let (sd0, sd1) = line_std(&loads, &sd)?;
        let ci = |x: f64, sd: f64, i: usize| {
            (
                (x - 1.96 * sd).max(fit.lower[i]),
                (x + 1.96 * sd).min(fit.upper[i]),
            )
        };
        Some(LoadLine {
            ia0,
            ia1,
            report: LoadSinkages {
                loads,
                sum,
                sum_std: sd,
                a0_ci95: ci(a0, sd0, ia0),
                a1_ci95: ci(a1, sd1, ia1),
            },
        })
    }

    /// Widens the intervals of a0 and a1 to hold the line's, makes their width warnings
    /// again, and reports the line.
    fn apply(self, res: &mut FitResult) {
        for (i, (l, h)) in [
            (self.ia0, self.report.a0_ci95),
            (self.ia1, self.report.a1_ci95),
        ] {
            let c = &mut res.ci95[i];
            *c = (c.0.min(l), c.1.max(h));
            let name = res.names[i];
            res.warnings
                .retain(|w| !w.starts_with(&format!("{name}: the 95 % interval")));
            res.warnings
                .extend(width_warning(name, res.estimate[i], res.ci95[i]));
        }
        if let Some(p) = res.pem.as_mut() {
            p.load_sinkages = Some(self.report);
        }
    }
}

/// Standard errors of the slope and the intercept of the weighted least-squares line
/// through points at `x` with independent errors `sd`; `None` with fewer than two distinct
/// `x` or an error that is not positive and finite.
fn line_std(x: &[f64], sd: &[f64]) -> Option<(f64, f64)> {
    if sd.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return None;
    }
    let w: Vec<f64> = sd.iter().map(|s| 1.0 / (s * s)).collect();
    let sw: f64 = w.iter().sum();
    let mean = x.iter().zip(&w).map(|(x, w)| x * w).sum::<f64>() / sw;
    let sxx: f64 = x.iter().zip(&w).map(|(x, w)| w * (x - mean).powi(2)).sum();
    if !(sxx > 0.0 && sxx.is_finite()) {
        return None;
    }
    Some(((1.0 / sxx).sqrt(), (1.0 / sw + mean * mean / sxx).sqrt()))
}

/// The warning for an interval wider than ±50 % of its estimate, if it is.
fn width_warning(name: &str, x: f64, (l, h): (f64, f64)) -> Option<String> {
    (h > x * 1.5 || l < x * 0.5 || !(l.is_finite() && h.is_finite())).then(|| {
        format!(
            "{name}: the 95 % interval [{l:.4e}, {h:.4e}] is wider than ±50 % of the estimate {x:.4e}: the data hardly determine it"
        )
    })
}

/// One prediction-error fit; `held` names the parameters a refit holds, for its progress.
/// A refit (`held` not empty) starts from the fit's estimate, the surface's corner included,
/// so it does not search the corner's grid for a start.
fn fit_once(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    progress: Option<ProgressFn>,
    held: Vec<(&'static str, f64)>,
) -> Result<FitResult, Error> {
    let problem = PemProblem::new(runs, fit, pem)?;
    let names = problem.names();
    let n = names.len();
    if n > MAX_FREE {
        return Err(Error::msg(format!(
            "{n} free parameters: the prediction-error fit takes at most {MAX_FREE}"
        )));
    }
    // The start is reported with the result; the problem itself goes to the solver.
    let mut x0 = problem.initial.clone();
    let (lower, upper) = (&problem.lower, &problem.upper);
    for (i, name) in names.iter().enumerate() {
        if !(lower[i] <= x0[i] && x0[i] <= upper[i]) {
            return Err(Error::msg(format!(
                "the start of `{name}` ({}) is outside its bounds [{}, {}]",
                x0[i], lower[i], upper[i]
            )));
        }
    }
    if held.is_empty() {
        corner_start(&problem, &mut x0)?;
    }
    let z0 = problem.to_opt(&x0);
    let r0 = problem.apply(&z0)?;
    let nll_initial = crate::lm::cost_of(&r0);
    // The negative log-likelihood is of the order of the number of samples (≈ 8e4 on the
    // open set); a relative decrease below 1e-8 is under 1e-3 of it, far below what moves
    // a parameter within its interval, and the last iterations of a 1e-10 tolerance were
    // a fifth of the fit's time there.
    // And the cost is a negative log-likelihood, so how far the optimum still is has an
    // absolute scale: when the Gauss–Newton model says at most 0.01 is left to gain, the
    // optimum lies within √0.02 = 0.14 standard errors (Fisher metric) of the current
    // point. On the sample set the last six iterations of 26 gained 0.09 together.
    let mut lm = LevenbergMarquardt::new(problem.to_opt(lower), problem.to_opt(upper));
    lm.ftol = 1e-8;
    lm.decrement_tol = 1e-2;
    // Run 01 of the open set alone (one load: a0 and a1 slide along a curved valley, a1 to
    // its bound): 80 iterations without the acceleration (the limit, not converged), 34 with
    // (31 since it is skipped after a useless one, `LevenbergMarquardt::geodesic`); on the
    // sample and the open set it changes the iterations by one and costs one filter pass per
    // iteration it is computed in.
    lm.geodesic = 0.1;
    // The sand parameters that may be zero (f0, c0, a0, a1) are lowered in the parameter
    // itself (`LevenbergMarquardt::linear_decrease`): run 01 alone 29 → 9 iterations (221 →
    // 105 passes), the sample set and the open set the same iterations and optima.
    let n_model = fit.free.len();
    lm.linear_decrease = (0..n)
        .map(|i| problem.log[i] && i < n_model && !fit.free[i].info().positive)
        .collect();
    let observer = progress.map(|report| ProgressObserver {
        start: 0,
        starts: 1,
        held,
        report,
    });
    let solved = crate::fit::solve(problem, lm, z0, fit.max_iters, observer)?;
    let (problem, z, iterations) = (solved.problem, solved.z, solved.iterations);
    let estimate = problem.from_opt(&z);
    // One filter run at the estimate gives the innovations and the residuals. The Jacobian
    // is the one the solver ended with there, else differenced on those residuals: nine
    // filter passes fewer (with the solver's first evaluation taken from `r0`, 185 → 175 on
    // the sample fit when it landed, the result the same bit for bit).
    let outs = problem.innovations(&estimate)?;
    let r = problem
        .last
        .residuals(&z, |_| Ok(problem.residuals_of(&outs)))?;
    let j = match solved.jacobian {
        Some(j) => j,
        None => problem.jacobian(&z)?,
    };
    let nll_final = crate::lm::cost_of(&r);

    // The Fisher information is JᵀJ of the Jacobian's rows ∂e/√S and ∂(ln S)/√2. The robust
    // middle B sums the score of ½(e²/S + ln S), Jᵀw row pair by row pair, over blocks of
    // `block` seconds within each run.
    let w = problem.working_residuals(&r);
    let mut info = Mat::<f64>::zeros(n, n);
    let mut bmat = Mat::<f64>::zeros(n, n);
    let add_outer = |m: &mut Mat<f64>, g: &[f64; MAX_FREE]| {
        for c in 0..n {
            for d in 0..n {
                m[(c, d)] += g[c] * g[d];
            }
        }
    };
    let mut offset = 0;
    for innov in &outs {
        let len = innov.len();
        let mut block = [0.0; MAX_FREE];
        let mut block_start = f64::NEG_INFINITY;
        for (k, inn) in innov.iter().enumerate() {
            if inn.t >= block_start + pem.block {
                add_outer(&mut bmat, &block);
                block = [0.0; MAX_FREE];
                block_start = inn.t;
            }
            let (a, b) = (offset + k, offset + len + k);
            let (mut g1, mut g2) = ([0.0; MAX_FREE], [0.0; MAX_FREE]);
            for c in 0..n {
                g1[c] = j[(a, c)];
                g2[c] = j[(b, c)];
                block[c] += g1[c] * w[a] + g2[c] * w[b];
            }
            add_outer(&mut info, &g1);
            add_outer(&mut info, &g2);
        }
        add_outer(&mut bmat, &block);
        offset += 2 * len;
    }
    let inv_info = crate::fit::invert(&info);
    let mut warnings = Vec::new();
    let (unc, fisher) = match &inv_info {
        Some(ii) => {
            let sw = ii * &bmat * ii;
            // Never narrower than the likelihood's own information says.
            let cov = Mat::from_fn(n, n, |a, b| {
                if a == b {
                    sw[(a, a)].max(ii[(a, a)])
                } else {
                    sw[(a, b)]
                }
            });
            (
                Uncertainty::from_cov(&z, &estimate, &problem.log, &cov),
                Uncertainty::from_cov(&z, &estimate, &problem.log, ii),
            )
        }
        None => {
            warnings.push(
                "the Fisher information is singular: the data cannot identify every free parameter"
                    .into(),
            );
            (Uncertainty::unknown(n), Uncertainty::unknown(n))
        }
    };
    warnings.extend(unc.warnings(&names, |a, ci| width_warning(names[a], estimate[a], ci)));
    warnings.extend(at_bounds(&problem, &z, &names, &unc.correlation));
    // Innovation statistics per run and channel.
    let mut innovations = Vec::new();
    for (run, innov) in problem.runs.iter().zip(&outs) {
        for (ci, ch) in CHANNELS.iter().enumerate() {
            if run.r[ci].is_nan() {
                continue;
            }
            let (t, e): (Vec<f64>, Vec<f64>) = innov
                .iter()
                .filter(|i| i.ch as usize == ci)
                .map(|i| (i.t, i.e / i.s.sqrt()))
                .unzip();
            let lags = 20;
            if e.len() < 30 {
                continue;
            }
            let (mean, std, lag1, q) = whiteness(&e, lags);
            innovations.push(InnovationStats {
                run: run.name.clone(),
                channel: ch.to_string(),
                noise: run.r[ci].sqrt(),
                noise_estimated: run.estimated[ci],
                mean,
                std,
                lag1,
                ljung_box: q,
                lags,
                p_value: chi2_sf(q, lags),
                t,
                normalized: e,
            });
        }
    }
    let coloured: Vec<String> = innovations
        .iter()
        .filter(|s| s.p_value < 0.01)
        .map(|s| format!("{}/{} (lag-1 {:.2})", s.run, s.channel, s.lag1))
        .collect();
    if !coloured.is_empty() {
        warnings.push(format!(
            "innovations not white (Ljung–Box, 1 %) for {} of {} channels: {}; the model does not explain all of the data, so treat the intervals with care",
            coloured.len(),
            innovations.len(),
            coloured.join(", ")
        ));
    }
    // The windowed fit percent at the estimate, as the output-error fit reports it, but with
    // each window on the surface the filter tracked under its run: on a flat surface the
    // windows miss the surface-driven part of the speeds, and on a sand with 20 % more slip
    // sinkage (c0) the 220 Nm run's motor speed fitted 79.8 % flat (below the calibration's
    // 90 % gate) although the estimate was within 1 % of the truth.
    let sm = problem.surface_of(&estimate);
    let fit_percent = crate::fit::FitProblem::new(runs, fit)?
        .with_surfaces(window_surfaces(runs, fit, pem, &estimate[..n_model], &sm))
        .fit_percent(&estimate[..n_model])?;
    let h_scale = height_rms_ratio(&sm);
    let surface_rms_ci95 = problem
        .extra
        .iter()
        .position(|p| *p == SurfaceParam::Rms)
        .map(|i| {
            let (l, h) = unc.ci95[n_model + i];
            (l * h_scale, h * h_scale)
        });
    let evaluations = problem.evaluations.load(Ordering::Relaxed);
    Ok(FitResult {
        names: names[..n_model].to_vec(),
        estimate: estimate[..n_model].to_vec(),
        std_error: unc.std_error[..n_model].to_vec(),
        ci95: unc.ci95[..n_model].to_vec(),
        correlation: unc.correlation[..n_model]
            .iter()
            .map(|row| row[..n_model].to_vec())
            .collect(),
        cost_initial: nll_initial,
        cost_final: nll_final,
        iterations,
        simulations: evaluations,
        fit_percent,
        warnings,
        starts: vec![Some(StartResult {
            initial: x0[..n_model].to_vec(),
            estimate: estimate[..n_model].to_vec(),
            cost_final: nll_final,
            iterations,
        })],
        method: crate::fit::Method::PredictionError,
        pem: Some(PemReport {
            model: sm,
            surface_rms: sm.rms * h_scale,
            surface_rms_ci95,
            torque_noise: problem.runs.first().map_or(0.0, |r| r.torque_sigma),
            nll_initial,
            nll_final,
            innovations,
            std_error_fisher: fisher.std_error[..n_model].to_vec(),
            static_sinkage: None,
            load_sinkages: None,
        }),
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_split_is_left_to_the_dynamics_at_one_load_or_close_loads() {
        // (loads, a0–a1 correlation, undetermined): one load whatever the correlation; two
        // loads only when a0 and a1 correlate beyond 0.95; no runs, no split.
        let cases: [(&[f64], f64, bool); 6] = [
            (&[9316.3, 9316.3, 9316.3], 0.2, true),
            (&[9316.3], f64::NAN, true),
            (&[9316.3, 9512.5], -0.97, true),
            (&[9316.3, 9512.5], -0.90, false),
            (&[9316.3, 11278.3], f64::NAN, false),
            (&[], 1.0, false),
        ];
        for (loads, rho, want) in cases {
            assert_eq!(split_undetermined(loads, rho), want, "{loads:?}, {rho}");
        }
    }

    #[test]
    fn the_loads_line_has_the_two_point_errors_and_needs_two_loads() {
        // Two points: slope (S2 − S1)/ΔF, so var = (σ1² + σ2²)/ΔF²; intercept
        // (F2 S1 − F1 S2)/ΔF, so var = (F2² σ1² + F1² σ2²)/ΔF².
        let (f, sd) = ([9000.0, 11000.0], [3e-4, 4e-4]);
        let (s0, s1) = line_std(&f, &sd).unwrap();
        let df: f64 = 2000.0;
        assert!((s0 - (3e-4f64.powi(2) + 4e-4f64.powi(2)).sqrt() / df).abs() < 1e-18);
        let v1 = (11000.0f64 * 3e-4).powi(2) + (9000.0f64 * 4e-4).powi(2);
        assert!((s1 - v1.sqrt() / df).abs() < 1e-15);
        // A third point at the mean only narrows the intercept.
        let (t0, t1) = line_std(&[9000.0, 10000.0, 11000.0], &[3e-4, 1e-4, 3e-4]).unwrap();
        assert!((t0 - (2.0 * 9e-8f64).sqrt() / df).abs() < 1e-18 && t1 < s1);
        assert_eq!(line_std(&[9000.0], &[3e-4]), None);
        assert_eq!(line_std(&[9000.0, 9000.0], &[3e-4, 3e-4]), None);
        assert_eq!(line_std(&f, &[3e-4, 0.0]), None);
        assert_eq!(line_std(&f, &[3e-4, f64::NAN]), None);
    }

    #[test]
    fn the_ends_of_the_split_lie_on_the_line_within_the_bounds() {
        let split = StaticSplit {
            ia0: 2,
            ia1: 3,
            load: 9316.3,
            loads: (9316.3, 9316.3),
            sum: 0.0318,
            sum_ci: (0.0311, 0.0325),
            a0_bounds: (1e-7, 4e-5),
            a1_bounds: (5e-4, 0.2),
        };
        for sum in [0.0311, 0.0318, 0.0325] {
            for max in [false, true] {
                let (a0, a1) = split.end(sum, max);
                assert!((a0 * split.load + a1 - sum).abs() < 1e-12, "{a0} {a1}");
                assert!((1e-7..=4e-5).contains(&a0) && (5e-4..=0.2).contains(&a1));
            }
        }
        // The low end takes a0 to its bound (a1 cannot reach 0.2), the high end a1 to its.
        assert_eq!(split.end(0.0318, false).0, 1e-7);
        assert!((split.end(0.0318, true).1 - 5e-4).abs() < 1e-15);
    }

    /// The sinkage's interval stays within what the bounds of a0 and a1 allow: a wide one
    /// (the motor speed alone) is cut at the least sinkage the bounds give, a wider one at
    /// the largest too, a narrow one not at all.
    #[test]
    fn the_static_sinkage_interval_stays_within_the_bounds() {
        let (a0_b, a1_b) = ((1e-7, 4e-5), (5e-4, 0.2));
        let load = 9316.3;
        let (lo, hi) = sinkage_interval(2.89e-2, 3.06e-2, load, a0_b, a1_b);
        assert!((lo - (1e-7 * load + 5e-4)).abs() < 1e-15 && (hi - 5.95e-2).abs() < 1e-12);
        let (lo, hi) = sinkage_interval(2.89e-2, 1.0, load, a0_b, a1_b);
        assert!((hi - (4e-5 * load + 0.2)).abs() < 1e-12 && lo > 0.0);
        assert_eq!(
            sinkage_interval(0.0318, 7e-4, load, a0_b, a1_b),
            (0.0318 - 7e-4, 0.0318 + 7e-4)
        );
    }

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

    use super::*;

    /// Without the low-passes (corner far below any wavelength) the OU process through the
    /// high-pass at its own corner keeps half its variance: ∫ 2α k²/(α² + k²)² dk / π = ½.
    #[test]
    fn height_rms_ratio_matches_the_closed_form() {
        let s = SurfaceModel {
            rms: 0.004,
            rms_free: true,
            wavelength_min: 1e-4,
            wavelength_min_free: false,
            wavelength_max: 10.0,
            wavelength_max_free: false,
        };
        let r = height_rms_ratio(&s);
        assert!((r - 0.5f64.sqrt()).abs() < 1e-4, "{r}");
    }

    /// The χ² tail at the 1 % point of 20 degrees of freedom (37.566, tables).
    #[test]
    fn chi2_tail_at_the_one_percent_point() {
        let p = chi2_sf(37.566, 20);
        assert!((p - 0.01).abs() < 0.0005, "{p}");
        assert!((chi2_sf(19.337, 20) - 0.5).abs() < 0.01);
    }
}
