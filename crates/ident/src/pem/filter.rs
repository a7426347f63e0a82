//! The filter: the augmented right-hand side (the model's eight states and the surface
//! chain), its exact Jacobian by dual numbers, and one pass over a run's measurements, each
//! sample an update at its own instant (SPEC §6.1).
//!
//! The surface chain is an Ornstein–Uhlenbeck height `h₁` in distance through two
//! second-order low-pass sections (height and slope each) and less its slow part; the
//! module docs of [`crate::pem`] give the equations.

use super::prepare::{Meas, PreparedRun};
use crate::error::FilterError;
use crate::estimates::SurfaceModel;
use sandvib_model::dual::{Dual, Scalar};
use sandvib_model::sim::{NSTATE, Sampled, idx};
use sandvib_model::{Params, Plant};

/// Filter states: the eight model states without the distance, then the surface chain
/// `h₁`, the two low-pass sections' height and slope `y₁, u₁, y₂, u₂`, and the slow part
/// `m` that the high-pass removes (`h = y₂ − m`).
pub use crate::kalman::NX;
use crate::kalman::{self, Mx, Vx};
/// The Ornstein–Uhlenbeck height `h₁`.
pub(super) const OU_HEIGHT: usize = 8;
/// The first low-pass section's height `y₁` and slope `u₁ = dy₁/dx`.
pub(super) const LP1_HEIGHT: usize = 9;
pub(super) const LP1_SLOPE: usize = 10;
/// The second section's height `y₂` and slope `u₂`.
pub(super) const LP2_HEIGHT: usize = 11;
pub(super) const LP2_SLOPE: usize = 12;
/// The slow part `m` of `y₂` that the high-pass removes: the surface is `h = y₂ − m`.
pub(super) const SLOW_HEIGHT: usize = 13;
/// The steeper in-band part: an OU height `g₁` at the band's corner and its first-order
/// low-pass `g₂`, added to `h₁` before the low-pass sections.
pub(super) const STEEP_OU: usize = 14;
pub(super) const STEEP_HEIGHT: usize = 15;
/// Damping ratios of the two second-order sections of the surface model's fourth-order
/// Butterworth low-pass.
pub const BUTTERWORTH: [f64; 2] = [0.923_879_532_511_286_7, 0.382_683_432_365_089_8];

/// A dual number carrying the gradient over the filter's state.
type Grad = Dual<NX>;

/// Per measurement in the likelihood: time, channel, innovation and its variance.
#[derive(Debug, Clone, Copy)]
pub(super) struct Innov {
    pub(super) t: f64,
    pub(super) ch: u8,
    pub(super) e: f64,
    pub(super) s: f64,
}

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
    /// The steeper part's corner and the variance of `g₁` (twice that of `g₂`).
    alpha_g: f64,
    sigma2_g1: f64,
    /// `2 ln(rms_growth) / 100 m`: the intensities' rate of change along the run, 1/m.
    growth_rate: f64,
    /// The surface chain's exact discretization ([`kalman::BlockSeries`]).
    series: kalman::BlockSeries,
}

/// The surface chain's `A` per unit speed (its rows of [`Filt::f`] are `|V|` times a linear
/// map of its states) and its noise intensity per unit speed, in the block's order
/// ([`kalman::BLOCK`] on): the input of [`kalman::BlockSeries`].
fn surface_block(
    alpha: f64,
    beta: f64,
    alpha_g: f64,
    sigma2: f64,
    sigma2_g1: f64,
) -> ([[f64; kalman::NB]; kalman::NB], [f64; kalman::NB]) {
    let at = |i: usize| i - kalman::BLOCK;
    let mut b = [[0.0; kalman::NB]; kalman::NB];
    let b2 = beta * beta;
    b[at(OU_HEIGHT)][at(OU_HEIGHT)] = -alpha;
    b[at(LP1_HEIGHT)][at(LP1_SLOPE)] = 1.0;
    b[at(LP1_SLOPE)][at(OU_HEIGHT)] = b2;
    b[at(LP1_SLOPE)][at(STEEP_HEIGHT)] = b2;
    b[at(LP1_SLOPE)][at(LP1_HEIGHT)] = -b2;
    b[at(LP1_SLOPE)][at(LP1_SLOPE)] = -2.0 * BUTTERWORTH[0] * beta;
    b[at(LP2_HEIGHT)][at(LP2_SLOPE)] = 1.0;
    b[at(LP2_SLOPE)][at(LP1_HEIGHT)] = b2;
    b[at(LP2_SLOPE)][at(LP2_HEIGHT)] = -b2;
    b[at(LP2_SLOPE)][at(LP2_SLOPE)] = -2.0 * BUTTERWORTH[1] * beta;
    b[at(SLOW_HEIGHT)][at(LP2_HEIGHT)] = alpha;
    b[at(SLOW_HEIGHT)][at(SLOW_HEIGHT)] = -alpha;
    b[at(STEEP_OU)][at(STEEP_OU)] = -alpha_g;
    b[at(STEEP_HEIGHT)][at(STEEP_OU)] = alpha_g;
    b[at(STEEP_HEIGHT)][at(STEEP_HEIGHT)] = -alpha_g;
    let mut q0 = [0.0; kalman::NB];
    q0[at(OU_HEIGHT)] = 2.0 * alpha * sigma2;
    q0[at(STEEP_OU)] = 2.0 * alpha_g * sigma2_g1;
    (b, q0)
}

impl<'p> Filt<'p> {
    fn new(plant: &'p Plant, surface: &SurfaceModel) -> Self {
        let tau = 2.0 * std::f64::consts::PI;
        let (alpha, beta, alpha_g) = (
            tau / surface.wavelength_max,
            tau / surface.wavelength_min,
            tau / surface.steep_wavelength,
        );
        let (sigma2, sigma2_g1) = (surface.rms * surface.rms, 2.0 * surface.steep_variance());
        let (b, q0) = surface_block(alpha, beta, alpha_g, sigma2, sigma2_g1);
        // B's eigenvalues: −α (twice), −α_g (twice) and the Butterworth sections' β e^{±iθ}.
        let rate = alpha.max(beta).max(alpha_g);
        Filt {
            plant,
            alpha,
            beta,
            sigma2,
            alpha_g,
            sigma2_g1,
            growth_rate: 2.0 * surface.rms_growth.ln() / 100.0,
            series: kalman::BlockSeries::new(&b, &q0, rate),
        }
    }

    /// The augmented right-hand side.
    #[inline(always)]
    fn f<T: Scalar>(&self, s: &[T; NX], t_m: f64) -> [T; NX] {
        let x = model_state(s);
        let ev = self
            .plant
            .eval_t(&x, T::cst(t_m), s[LP2_HEIGHT] - s[SLOW_HEIGHT]);
        let v = s[idx::V].abs();
        let mut out = [T::cst(0.0); NX];
        out[..8].copy_from_slice(&ev.dx[..8]);
        out[OU_HEIGHT] = -(v * self.alpha) * s[OU_HEIGHT];
        let (b2, z1, z2) = (
            self.beta * self.beta,
            2.0 * BUTTERWORTH[0] * self.beta,
            2.0 * BUTTERWORTH[1] * self.beta,
        );
        out[LP1_HEIGHT] = v * s[LP1_SLOPE];
        out[LP1_SLOPE] =
            v * ((s[OU_HEIGHT] + s[STEEP_HEIGHT] - s[LP1_HEIGHT]) * b2 - s[LP1_SLOPE] * z1);
        out[LP2_HEIGHT] = v * s[LP2_SLOPE];
        out[LP2_SLOPE] = v * ((s[LP1_HEIGHT] - s[LP2_HEIGHT]) * b2 - s[LP2_SLOPE] * z2);
        out[SLOW_HEIGHT] = v * self.alpha * (s[LP2_HEIGHT] - s[SLOW_HEIGHT]);
        out[STEEP_OU] = -(v * self.alpha_g) * s[STEEP_OU];
        out[STEEP_HEIGHT] = v * self.alpha_g * (s[STEEP_OU] - s[STEEP_HEIGHT]);
        out
    }

    /// The acceleration an accelerometer channel measures (`ch` 3: the body's, 4: the
    /// knuckle's); each speed channel measures a state and is read off directly.
    #[inline(always)]
    fn h<T: Scalar>(&self, s: &[T; NX], t_m: f64, ch: u8) -> T {
        let x = model_state(s);
        let ev = self
            .plant
            .eval_t(&x, T::cst(t_m), s[LP2_HEIGHT] - s[SLOW_HEIGHT]);
        if ch == 3 {
            -ev.dx[idx::V_M2]
        } else {
            let v = s[idx::V].abs();
            let h_dot = v * s[LP2_SLOPE] - v * self.alpha * (s[LP2_HEIGHT] - s[SLOW_HEIGHT]);
            self.plant.a_tire_t(&x, &ev, h_dot)
        }
    }

    /// `∂f/∂x` at `s`, written into `a`.
    #[inline(always)]
    fn jac_f(&self, s: &Vx, t_m: f64, a: &mut Mx) {
        let sd: [Grad; NX] = std::array::from_fn(|i| Grad::var(s[i], i));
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
pub(super) fn filter_run(
    run: &PreparedRun,
    params: &Params,
    surface: &SurfaceModel,
    track: Option<&mut SurfaceTrack>,
) -> Result<Vec<Innov>, FilterError> {
    struct Pass<'a, 'b> {
        run: &'a PreparedRun,
        params: &'a Params,
        surface: &'a SurfaceModel,
        track: Option<&'b mut SurfaceTrack>,
    }
    impl pulp::WithSimd for Pass<'_, '_> {
        type Output = Result<Vec<Innov>, FilterError>;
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
) -> Result<Vec<Innov>, FilterError> {
    let plant = Plant::new(params);
    let filt = Filt::new(&plant, surface);
    let mut w = Working::start(run, params, &filt);
    let mut innov = Vec::with_capacity(run.meas.len() - run.first.min(run.meas.len()));
    let mut t = 0.0;
    let mut distance = 0.0;
    for (k, m) in run.meas.iter().enumerate() {
        // Propagate to the measurement in intervals of at most 2 ms, each with its own A.
        while m.t > t + 1e-12 {
            let dt = (m.t - t).min(MAX_DT);
            distance += w.propagate(&filt, run, t, dt, distance);
            t += dt;
            if !w.s.iter().all(|v| v.is_finite()) {
                return Err(FilterError::StateNotFinite { t });
            }
        }
        let (e, sv) = w.measure(&filt, run, m);
        if !(sv.is_finite() && sv > 0.0) {
            return Err(FilterError::InnovationVariance { t: m.t });
        }
        if let Some(tr) = track.as_deref_mut() {
            tr.record(distance, w.s[LP2_HEIGHT] - w.s[SLOW_HEIGHT], m.t);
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

/// The longest interval of one covariance step, s.
const MAX_DT: f64 = 2e-3;

/// What a pass carries from step to step: the state, its covariance, the process noise,
/// and the covariance step's working arrays and the nonzero lists of `A`.
struct Working {
    s: Vx,
    p: Mx,
    q: Vx,
    scratch: kalman::Scratch,
    sparse: kalman::SparseA,
    block: kalman::ExactBlock,
}

impl Working {
    /// The start: the first measured speeds and the quasi-static states for that slip, a
    /// diagonal covariance of the measurement noise and the surface's variance, the
    /// sinkage and the surface chain correlated.
    #[inline(always)]
    fn start(run: &PreparedRun, params: &Params, filt: &Filt) -> Working {
        let first_of = |ch: u8| run.meas.iter().find(|m| m.ch == ch).map(|m| m.y);
        let v0 = first_of(2).unwrap_or(0.0);
        let ww0 = first_of(1).unwrap_or(v0 / params.vehicle.tire_radius);
        let wm0 = first_of(0).unwrap_or(ww0 * params.vehicle.gear_ratio);
        let x0 = filt.plant.window_state(wm0, ww0, v0);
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
            filt.sigma2_g1,
            0.5 * filt.sigma2_g1,
        ];
        for i in 0..NX {
            p[i][i] = if diag0[i].is_finite() { diag0[i] } else { 1.0 };
        }
        // The sinkage and the surface start correlated: z_t = z_0 + h.
        for &(a, b) in &[
            (5usize, 6usize),
            (OU_HEIGHT, LP1_HEIGHT),
            (OU_HEIGHT, LP2_HEIGHT),
            (LP1_HEIGHT, LP2_HEIGHT),
            (LP1_HEIGHT, SLOW_HEIGHT),
            (LP2_HEIGHT, SLOW_HEIGHT),
            (OU_HEIGHT, SLOW_HEIGHT),
            (STEEP_OU, STEEP_HEIGHT),
        ] {
            let c = 0.9 * (p[a][a] * p[b][b]).sqrt();
            p[a][b] = c;
            p[b][a] = c;
        }
        let mut q = [0.0; NX];
        q[idx::OMEGA_M] = run.q_motor;
        Working {
            s,
            p,
            q,
            scratch: kalman::Scratch::default(),
            sparse: kalman::SparseA::default(),
            block: kalman::ExactBlock::default(),
        }
    }

    /// One step of `dt` from `t`: the covariance by [`kalman::propagate`] with `A` at the
    /// step's start, the mean by RK4, the surface's intensities at `distance` from the run's
    /// start. Returns the distance travelled (trapezoid in speed).
    #[inline(always)]
    fn propagate(&mut self, filt: &Filt, run: &PreparedRun, t: f64, dt: f64, distance: f64) -> f64 {
        let s = &mut self.s;
        let growth = if filt.growth_rate == 0.0 {
            1.0
        } else {
            (filt.growth_rate * distance).exp()
        };
        filt.jac_f(s, run.input.at(t), self.sparse.values_mut());
        self.sparse.refresh();
        // The surface's noise is the exact block's (`q` holds the motor's alone).
        filt.series
            .fill(s[idx::V].abs() * dt, growth, &mut self.block);
        let gi = ((t * run.grid_rate) as usize).min(run.q_input.len().saturating_sub(1));
        self.q[idx::OMEGA_M] = run.q_motor + run.q_input.get(gi).copied().unwrap_or(0.0);
        kalman::propagate(
            &mut self.p,
            &self.sparse,
            &self.q,
            dt,
            &self.block,
            &mut self.scratch,
        );
        let v_before = s[idx::V];
        filt.advance_mean(s, t, dt, &run.input);
        0.5 * (v_before + s[idx::V]) * dt
    }

    /// The update with measurement `m`: its innovation and the innovation's variance.
    #[inline(always)]
    fn measure(&mut self, filt: &Filt, run: &PreparedRun, m: &Meas) -> (f64, f64) {
        let s = &self.s;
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
                let sd: [Grad; NX] = std::array::from_fn(|i| Grad::var(s[i], i));
                let hd = filt.h(&sd, run.input.at(m.t), m.ch);
                (hd.v, hd.d)
            }
        };
        let e = m.y - hv;
        let r = run.r[m.ch as usize];
        let sv = kalman::update(&mut self.s, &mut self.p, &hrow, e, r);
        (e, sv)
    }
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
    /// One point per distinct distance: measurements at one instant update in turn, and the
    /// last one's height stands.
    #[inline(always)]
    fn record(&mut self, distance: f64, h: f64, t: f64) {
        match self.x.last() {
            Some(&x) if x >= distance => *self.h.last_mut().expect("as long as x") = h,
            _ => {
                self.x.push(distance);
                self.h.push(h);
                self.t.push(t);
            }
        }
    }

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pem::fixtures::sample_run;
    use crate::pem::prepare::{CHANNELS, PemSettings, prepare};
    use crate::settings::FitRun;

    /// The knuckle accelerometer's innovation variances (`accel_tire`, channel 4) over the
    /// run's first and last seconds, and the distance the run covers.
    fn knuckle_variances(run: &FitRun, surface: &SurfaceModel) -> (f64, f64, f64) {
        let pem = PemSettings {
            surface: *surface,
            channels: CHANNELS.iter().map(|c| c.to_string()).collect(),
            noise: Vec::new(),
            block: 1.0,
            burn_in: 0.2,
            estimate_asked: false,
        };
        let prepared = prepare(run, &pem).unwrap();
        let mut track = SurfaceTrack::default();
        let innov = filter_run(&prepared, &run.params, surface, Some(&mut track)).unwrap();
        let end = innov.last().unwrap().t;
        let mean = |from: f64, to: f64| {
            let s: Vec<f64> = innov
                .iter()
                .filter(|i| i.ch == 4 && i.t >= from && i.t < to)
                .map(|i| i.s)
                .collect();
            s.iter().sum::<f64>() / s.len() as f64
        };
        (
            mean(0.5, 1.5),
            mean(end - 1.0, end),
            *track.x.last().unwrap(),
        )
    }

    /// The exact block's `B` is the surface chain's rows of the state Jacobian per unit
    /// speed, to the last bit but for rounding in the product with `|V|`, with the steeper
    /// part on: a change to [`Filt::f`] that `surface_block` did not follow fails here.
    #[test]
    fn the_surface_block_is_the_jacobian_per_unit_speed() {
        let run = sample_run();
        let plant = Plant::new(&run.params);
        let surface = SurfaceModel {
            steep_rms: 0.002,
            steep_wavelength: 2.5,
            ..SurfaceModel::n2_for_tests(0.6)
        };
        let filt = Filt::new(&plant, &surface);
        let v = 12.3;
        let vehicle = &run.params.vehicle;
        let x0 = plant.window_state(
            v / vehicle.tire_radius * vehicle.gear_ratio,
            v / vehicle.tire_radius,
            v,
        );
        let mut s = [0.0; NX];
        s[..8].copy_from_slice(&x0[..8]);
        for (k, x) in s[kalman::BLOCK..].iter_mut().enumerate() {
            *x = 1e-3 * (k as f64 - 3.5);
        }
        let mut a = [[0.0; NX]; NX];
        filt.jac_f(&s, 120.0, &mut a);
        let (b, _) = surface_block(
            filt.alpha,
            filt.beta,
            filt.alpha_g,
            filt.sigma2,
            filt.sigma2_g1,
        );
        for i in 0..kalman::NB {
            for j in 0..kalman::NB {
                let (want, got) = (v * b[i][j], a[kalman::BLOCK + i][kalman::BLOCK + j]);
                assert!(
                    (got - want).abs() <= 1e-12 * want.abs(),
                    "A[{}][{}] = {got}, |V| B = {want}",
                    kalman::BLOCK + i,
                    kalman::BLOCK + j
                );
            }
        }
    }

    /// The RMS growth scales the surface's intensity by `growth^(2x/100 m)` along the run:
    /// nothing at its start; where the run has gone 88 m, ×3.4 for a growth of 2 and ×1/3.4
    /// for 0.5. The knuckle accelerometer's innovation variance follows it in part (the
    /// measurement noise and what the filter already knows of the surface take the rest):
    /// measured ×1.63 in the last second for 2, ×0.66 for 0.5 (×1.67 and ×0.65 before the
    /// surface block was discretized exactly).
    #[test]
    fn the_rms_growth_raises_the_surface_intensity_along_the_run() {
        let run = sample_run();
        let still = SurfaceModel::n2_for_tests(0.6);
        let with = |g: f64| SurfaceModel {
            rms_growth: g,
            ..still
        };
        let (start_1, end_1, distance) = knuckle_variances(&run, &still);
        assert!(distance > 50.0, "the run covers {distance} m");
        let ratios = |g: f64| {
            let (start_g, end_g, _) = knuckle_variances(&run, &with(g));
            (start_g / start_1, end_g / end_1)
        };
        let (start_up, end_up) = ratios(2.0);
        let (start_down, end_down) = ratios(0.5);
        for (g, r) in [(2.0, start_up), (0.5, start_down)] {
            assert!((r - 1.0).abs() < 0.1, "growth {g}, first second: ×{r}");
        }
        assert!(end_up > 1.4, "growth 2, last second: ×{end_up}");
        assert!(end_down < 0.75, "growth 0.5, last second: ×{end_down}");
    }
}
