//! Output-error fit of the model's parameters against measured runs (SPEC §6).
//!
//! Why windows: the measured vibration is excited by the sand surface, which is not
//! measured, so one free-run simulation of a whole run drifts out of phase with the
//! measurement and its residuals say little about the parameters. Each run is cut into
//! windows; every window starts from the measured motor, wheel and vehicle speeds and the
//! quasi-static values of the unmeasured states *for the measured slip*
//! ([`Plant::window_state`]: traction at `F_ss(s)`, sinkage with its slip part `c_0 s`), and
//! its first `burn_in` seconds are left out of the residuals so that what remains of the
//! reset has died out (SPEC §6: windows long enough that the reset does not matter). The
//! first version reset sinkage to the static value without `c_0 s`; on the sample runs
//! that biased f0, c0 and a0 by 27–41 %, the slip-consistent start removed most of it.

use crate::lm::{LevenbergMarquardt, LmState, ResidualCache};
use argmin::core::observers::{Observe, ObserverMode};
use argmin::core::{Error, Executor, Jacobian, KV, Operator, State};
use faer::Mat;
use sandvib_model::sim::idx;
use sandvib_model::sim::{Grid, Sampled};
use sandvib_model::{ParamId, Params, Plant, RunData, Simulator, Surface};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Per run, per channel: the measured and the simulated samples behind the residuals.
pub type Compared = Vec<Vec<(Vec<f64>, Vec<f64>)>>;

/// One measured run with the parameters of the vehicle that drove it.
#[derive(Debug, Clone)]
pub struct FitRun {
    pub data: RunData,
    /// The vehicle's parameters; the sand part is the starting point and is replaced by the fit.
    pub params: Params,
}

/// Fit settings (the pipeline's `[fit]` table).
#[derive(Debug, Clone)]
pub struct FitSettings {
    pub free: Vec<ParamId>,
    /// Initial value and bounds per free parameter.
    pub initial: Vec<f64>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Window length and burn-in, s.
    pub window: f64,
    pub burn_in: f64,
    /// Rate at which residuals are taken, Hz.
    pub residual_rate: f64,
    /// Output channels compared, and their weights.
    pub channels: Vec<(String, f64)>,
    pub max_iters: u64,
    /// Loss applied to every scaled residual.
    pub loss: Loss,
    /// Scaled residual at which a robust loss turns linear (`δ` of [`Loss`]).
    pub loss_scale: f64,
    /// Number of starting points (the first is `initial`); the best result is kept.
    pub starts: usize,
}

/// The loss on each scaled residual `r`: least squares, or a robust loss that grows only
/// linearly for large residuals so that outliers (a dropped GNSS sample, a spike) do not
/// pull the fit. Each is applied as the residual `r̃` with `r̃²/2 = ρ(r)`, so the same
/// least-squares solver minimizes `Σ ρ(r)`.
/// The pipeline's `[fit] loss` names it directly (`"linear"`, `"huber"`, `"soft_l1"`);
/// its scale `δ` is `loss_scale`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Loss {
    #[default]
    Linear,
    /// `ρ = r²/2` for `|r| ≤ δ`, `δ (|r| − δ/2)` beyond.
    Huber,
    /// `ρ = δ² (√(1 + (r/δ)²) − 1)`.
    SoftL1,
}

impl Loss {
    /// The residual `r̃` with `r̃²/2 = ρ(r)` for the scale `d` (δ).
    pub fn apply(self, r: f64, d: f64) -> f64 {
        match self {
            Loss::Linear => r,
            Loss::Huber if r.abs() <= d => r,
            Loss::Huber => r.signum() * (d * (2.0 * r.abs() - d)).sqrt(),
            // Written without the difference `√(1 + x²) − 1`, which cancels for small r.
            Loss::SoftL1 => r * (2.0 / ((1.0 + (r / d).powi(2)).sqrt() + 1.0)).sqrt(),
        }
    }
}

/// The least-squares problem: parameters in the optimizer's coordinates (log for positive
/// parameters) to scaled residuals.
pub struct FitProblem<'a> {
    runs: &'a [FitRun],
    settings: &'a FitSettings,
    /// Per channel: the scale that residuals are divided by (its standard deviation).
    scales: Vec<f64>,
    log: Vec<bool>,
    pub simulations: AtomicUsize,
    /// The last point the solver evaluated and its residuals: the solver asks for the
    /// Jacobian right after the residuals at the same point, and the forward differences
    /// need exactly those as their base.
    last: ResidualCache,
    /// Per run, the surface its windows are simulated on (flat when absent).
    surfaces: Vec<Option<WindowSurface>>,
}

/// A run's surface for its windows: the profile along the run and the distance travelled at
/// each grid sample, so that a window starting at sample `i` starts at `distance[i]`.
#[derive(Debug, Clone)]
pub struct WindowSurface {
    pub surface: Surface,
    pub distance: Vec<f64>,
}

impl std::fmt::Debug for FitProblem<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FitProblem({} runs)", self.runs.len())
    }
}

/// A measured channel's value as the model computes it.
fn model_output(name: &str, x: &sandvib_model::State, aux: &sandvib_model::Aux) -> f64 {
    match name {
        "motor_speed" => x[idx::OMEGA_M],
        "wheel_speed" => x[idx::OMEGA_W],
        "vehicle_speed" => x[idx::V],
        "accel_body" => aux.a_body,
        "accel_tire" => aux.a_tire,
        _ => f64::NAN,
    }
}

impl<'a> FitProblem<'a> {
    pub fn new(runs: &'a [FitRun], settings: &'a FitSettings) -> Result<Self, Error> {
        let mut scales = Vec::new();
        for (ch, _) in &settings.channels {
            let all: Vec<f64> = runs
                .iter()
                .flat_map(|r| r.data.signal(ch).unwrap_or(&[]).iter().copied())
                .collect();
            if all.is_empty() {
                return Err(Error::msg(format!("no run has channel `{ch}`")));
            }
            let m = all.iter().sum::<f64>() / all.len() as f64;
            let sd = (all.iter().map(|v| (v - m).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
            scales.push(sd.max(1e-9));
        }
        let log = settings.free.iter().map(|id| id.info().positive).collect();
        Ok(FitProblem {
            runs,
            settings,
            scales,
            log,
            simulations: AtomicUsize::new(0),
            last: ResidualCache::default(),
            surfaces: Vec::new(),
        })
    }

    /// Simulates each run's windows on its surface (by run index; `None` or missing: flat).
    pub fn with_surfaces(mut self, surfaces: Vec<Option<WindowSurface>>) -> Self {
        self.surfaces = surfaces;
        self
    }

    /// The fit percent (SPEC §7) over the windows of every compared channel of the first
    /// run at `values`, in the order of the settings' channels: how a held-out run is
    /// validated the way the fit measures its own runs.
    pub fn window_fit_percent(&self, values: &[f64]) -> Result<Vec<Option<f64>>, Error> {
        let mut rec = Vec::new();
        self.evaluate(values, Some(&mut rec))?;
        Ok((0..self.settings.channels.len())
            .map(|c| {
                rec.first()
                    .and_then(|r| r.get(c))
                    .and_then(|(m, s)| sandvib_model::signal::fit_percent(m, s))
            })
            .collect())
    }

    /// From physical values to the optimizer's coordinates and back.
    pub fn to_opt(&self, v: &[f64]) -> Vec<f64> {
        to_log(v, &self.log)
    }
    pub fn from_opt(&self, z: &[f64]) -> Vec<f64> {
        from_log(z, &self.log)
    }

    /// Per run, per channel: the fit percent over the windows (SPEC §7) at `values`.
    pub fn fit_percent(&self, values: &[f64]) -> Result<Vec<Vec<Option<f64>>>, Error> {
        let mut rec = Vec::new();
        self.evaluate(values, Some(&mut rec))?;
        Ok(fit_percents(&rec))
    }

    fn params_for(&self, base: &Params, values: &[f64]) -> Params {
        let mut p = *base;
        for (id, v) in self.settings.free.iter().zip(values) {
            p.set(*id, *v);
        }
        p
    }

    /// Window start indices of a run (grid samples). A window does not start where a speed
    /// it starts from is masked (its start state would come from interpolated values).
    fn windows(&self, run: &RunData) -> Vec<usize> {
        let n = run.t.len();
        let w = (self.settings.window * run.rate) as usize;
        let stride = ((self.settings.window - self.settings.burn_in) * run.rate) as usize;
        let mut starts = Vec::new();
        let mut s = 0;
        while s + w < n {
            let t = run.t[s];
            let masked = ["motor_speed", "wheel_speed", "vehicle_speed"]
                .iter()
                .any(|ch| run.masked_between(ch, t - 0.03, t + 0.03));
            if !masked {
                starts.push(s);
            }
            s += stride.max(1);
        }
        starts
    }

    /// The scaled residuals, and per run and channel the (measured, simulated) pairs behind them.
    ///
    /// Runs and their windows are simulated in parallel (rayon); the results are put together
    /// in run and window order, so the residual vector does not depend on the thread count.
    pub fn evaluate(
        &self,
        values: &[f64],
        record: Option<&mut Compared>,
    ) -> Result<Vec<f64>, Error> {
        use rayon::prelude::*;
        let want_pairs = record.is_some();
        let per_run: Vec<Result<RunResiduals, Error>> = self
            .runs
            .par_iter()
            .enumerate()
            .map(|(i, run)| self.evaluate_run(i, run, values, want_pairs))
            .collect();
        let mut out = Vec::new();
        let mut compared = Vec::with_capacity(self.runs.len());
        for r in per_run {
            let (res, pairs) = r?;
            out.extend(res);
            compared.push(pairs);
        }
        if let Some(rec) = record {
            *rec = compared;
        }
        Ok(out)
    }

    fn evaluate_run(
        &self,
        index: usize,
        run: &FitRun,
        values: &[f64],
        want_pairs: bool,
    ) -> Result<RunResiduals, Error> {
        use rayon::prelude::*;
        let s = self.settings;
        let p = self.params_for(&run.params, values);
        let plant = Plant::new(&p);
        let flat = Surface::flat();
        let tracked = self.surfaces.get(index).and_then(Option::as_ref);
        let surface = tracked.map_or(&flat, |w| &w.surface);
        let sim = Simulator::new(&plant, surface, sandvib_model::sim::DEFAULT_STEP)?;
        let d = &run.data;
        let tq = d
            .signal("motor_torque")
            .ok_or_else(|| Error::msg(format!("run `{}` has no motor_torque", d.name)))?;
        let input = Sampled::new(0.0, 1.0 / d.rate, tq.to_vec())?;
        let every = (d.rate / s.residual_rate).round().max(1.0) as usize;
        let speeds = ["motor_speed", "wheel_speed", "vehicle_speed"].map(|c| d.signal(c));
        let [Some(_), Some(_), Some(_)] = speeds else {
            return Err(Error::msg(format!(
                "run `{}` needs motor_speed, wheel_speed and vehicle_speed for the window starts",
                d.name
            )));
        };
        let measured: Vec<Option<&[f64]>> = s.channels.iter().map(|(ch, _)| d.signal(ch)).collect();
        // Masked grid points (interpolated across bad samples or a long gap) are not
        // measurements: they are left out, the same ones at every evaluation.
        let valid: Vec<Option<Vec<bool>>> = s
            .channels
            .iter()
            .map(|(ch, _)| {
                d.masks
                    .iter()
                    .any(|m| &m.channel == ch)
                    .then(|| d.valid(ch))
            })
            .collect();
        let n_out = ((s.window * s.residual_rate) as usize).max(2);
        let skip = (s.burn_in * s.residual_rate) as usize;
        let per_window: Vec<Result<RunResiduals, Error>> = self
            .windows(d)
            .into_par_iter()
            .map(|start| {
                let mut x0 = start_state(&plant, d, start).expect("speeds checked above");
                if let Some(w) = tracked {
                    // The window starts where the run was, with the tire on the surface there.
                    let x = w.distance.get(start).copied().unwrap_or(0.0);
                    let h0 = w.surface.eval(x).0;
                    x0[idx::X] = x;
                    x0[idx::Z_T] += h0;
                    x0[idx::Z_M2] += h0;
                }
                let mut res = Vec::with_capacity(n_out * s.channels.len());
                let mut pairs: Vec<(Vec<f64>, Vec<f64>)> =
                    vec![(Vec::new(), Vec::new()); if want_pairs { s.channels.len() } else { 0 }];
                let mut k = 0usize;
                self.simulations.fetch_add(1, Ordering::Relaxed);
                let grid = Grid {
                    t0: d.t[start],
                    dt: 1.0 / s.residual_rate,
                    n: n_out,
                };
                sim.run(&input, x0, grid, |_, x, aux| {
                    let i = start + k * every;
                    if k >= skip && i < d.t.len() {
                        for (c, (ch, w)) in s.channels.iter().enumerate() {
                            if valid[c].as_ref().is_some_and(|v| !v[i]) {
                                continue;
                            }
                            let meas = measured[c].map_or(f64::NAN, |m| m[i]);
                            let simv = model_output(ch, x, aux);
                            res.push(
                                s.loss
                                    .apply(w * (meas - simv) / self.scales[c], s.loss_scale),
                            );
                            if want_pairs {
                                pairs[c].0.push(meas);
                                pairs[c].1.push(simv);
                            }
                        }
                    }
                    k += 1;
                })
                .map_err(|e| {
                    let named: Vec<String> = s
                        .free
                        .iter()
                        .zip(values)
                        .map(|(id, v)| format!("{} = {v:e}", id.name()))
                        .collect();
                    Error::msg(format!(
                        "run `{}`, window at {:.2} s: {e} with {}",
                        d.name,
                        d.t[start],
                        named.join(", ")
                    ))
                })?;
                Ok((res, pairs))
            })
            .collect();
        let mut out = Vec::new();
        let mut pairs: Vec<(Vec<f64>, Vec<f64>)> =
            vec![(Vec::new(), Vec::new()); if want_pairs { s.channels.len() } else { 0 }];
        // The first failing window in time order is reported, whatever thread found it first.
        for w in per_window {
            let (res, wp) = w?;
            out.extend(res);
            for (acc, (m, sm)) in pairs.iter_mut().zip(wp) {
                acc.0.extend(m);
                acc.1.extend(sm);
            }
        }
        Ok((out, pairs))
    }
}

/// The state a window (or a free run) starts from at grid index `start`: the median of the
/// measured motor, wheel and vehicle speeds over ±25 ms, and the quasi-static unmeasured
/// states for that slip ([`Plant::window_state`]). One noisy sample would put a wrong slip,
/// and so a wrong sinkage and traction, into the start (on the sample runs that alone biased
/// a1 by −12 %); a median, unlike a mean, also ignores an outlier. `None` when a speed is
/// not measured.
pub fn start_state(plant: &Plant, d: &RunData, start: usize) -> Option<sandvib_model::State> {
    let half = ((0.025 * d.rate) as usize).max(1);
    let (a, b) = (
        start.saturating_sub(half),
        (start + half + 1).min(d.t.len()),
    );
    let median = |ch: &str| {
        let mut w = d.signal(ch)?.get(a..b)?.to_vec();
        w.sort_by(f64::total_cmp);
        w.get(w.len() / 2).copied()
    };
    Some(plant.window_state(
        median("motor_speed")?,
        median("wheel_speed")?,
        median("vehicle_speed")?,
    ))
}

/// Per run, per channel: the fit percent (SPEC §7) of compared samples.
fn fit_percents(rec: &Compared) -> Vec<Vec<Option<f64>>> {
    rec.iter()
        .map(|chs| {
            chs.iter()
                .map(|(meas, sim)| sandvib_model::signal::fit_percent(meas, sim))
                .collect()
        })
        .collect()
}

/// Physical values to the optimizer's coordinates: the log of every value flagged in `log`.
pub(crate) fn to_log(v: &[f64], log: &[bool]) -> Vec<f64> {
    v.iter()
        .zip(log)
        .map(|(x, l)| if *l { x.ln() } else { *x })
        .collect()
}

/// The inverse of [`to_log`].
pub(crate) fn from_log(z: &[f64], log: &[bool]) -> Vec<f64> {
    z.iter()
        .zip(log)
        .map(|(x, l)| if *l { x.exp() } else { *x })
        .collect()
}

/// Standard errors, 95 % intervals and correlations from a covariance `cov` of the
/// optimizer's coordinates `z`. Intervals are symmetric in those coordinates, so for a
/// parameter fitted in log space it is asymmetric and never crosses zero.
#[derive(Debug, Clone)]
pub(crate) struct Uncertainty {
    pub std_error: Vec<f64>,
    pub ci95: Vec<(f64, f64)>,
    pub correlation: Vec<Vec<f64>>,
    /// Standard error in the optimizer's coordinate (relative, for a parameter fitted in log
    /// space), and whether it is that.
    pub coordinate_std: Vec<f64>,
    pub log: Vec<bool>,
}

impl Uncertainty {
    /// Every figure unknown (NaN): the covariance could not be computed.
    pub(crate) fn unknown(n: usize) -> Uncertainty {
        Uncertainty {
            std_error: vec![f64::NAN; n],
            ci95: vec![(f64::NAN, f64::NAN); n],
            correlation: vec![vec![f64::NAN; n]; n],
            coordinate_std: vec![f64::NAN; n],
            log: vec![false; n],
        }
    }

    pub(crate) fn from_cov(z: &[f64], estimate: &[f64], log: &[bool], cov: &Mat<f64>) -> Self {
        let n = z.len();
        let mut u = Uncertainty::unknown(n);
        for a in 0..n {
            let sz = cov[(a, a)].max(0.0).sqrt();
            u.coordinate_std[a] = sz;
            u.log[a] = log[a];
            let (lo, hi) = (z[a] - 1.96 * sz, z[a] + 1.96 * sz);
            let back = |v: f64| if log[a] { v.exp() } else { v };
            u.ci95[a] = (back(lo), back(hi));
            u.std_error[a] = if log[a] { estimate[a] * sz } else { sz };
            for b in 0..n {
                u.correlation[a][b] = cov[(a, b)] / (cov[(a, a)] * cov[(b, b)]).sqrt();
            }
        }
        u
    }

    /// For two parameters both fitted in log space and each known to ±50 % (95 %): their
    /// product (negative correlation) or ratio (positive), named, and the 95 % half-widths
    /// in per cent of it and of each, from the covariance of their logarithms.
    ///
    /// Why: a correlation beyond 0.95 is also what two parameters that are each known well
    /// give when the data know one combination of them far better still. On the open set f0 and c0 correlate at −0.993, each known to
    /// ±1.9 %, and their product (the slip-sinkage drag `r b f0 c0 s` of SPEC §3) to
    /// ±0.22 %; the warning then says that, not that the data hardly separate them.
    fn determined_combination(&self, a: usize, b: usize) -> Option<(&'static str, f64, f64, f64)> {
        if !(self.log[a] && self.log[b]) {
            return None;
        }
        let (sa, sb, c) = (
            self.coordinate_std[a],
            self.coordinate_std[b],
            self.correlation[a][b],
        );
        // The sum of the logarithms for a negative correlation, their difference for a
        // positive one: either way the covariance term is −2|c| σa σb.
        let var = sa * sa + sb * sb - 2.0 * c.abs() * sa * sb;
        let half = |sd: f64| 100.0 * (1.96 * sd).exp_m1();
        // Only where each is known to ±50 %: otherwise the data do hardly separate them (a0
        // and a1 at one load, whose determined combination is a sum, not a product).
        (var.is_finite() && var >= 0.0 && half(sa) < 50.0 && half(sb) < 50.0).then(|| {
            (
                if c < 0.0 {
                    "their product"
                } else {
                    "their ratio"
                },
                half(var.sqrt()),
                half(sa),
                half(sb),
            )
        })
    }

    /// Per parameter in order: a warning for every later parameter it is correlated with
    /// beyond 0.95, then the one `too_wide` gives for its interval, if any.
    pub(crate) fn warnings(
        &self,
        names: &[&str],
        too_wide: impl Fn(usize, (f64, f64)) -> Option<String>,
    ) -> Vec<String> {
        let n = names.len();
        let mut warnings = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                let c = self.correlation[a][b];
                // The intervals along such a valley are only as good as the model there: at
                // one static load (open-set runs 01 and 02 together) the prediction-error
                // likelihood put a0 at +52 % (+49 % once the noise was read right), the truth
                // outside its interval, and a0, a1 at the truth 24.5 higher in negative
                // log-likelihood (BENCHMARKS.md); `pem::fit` now reports that split as not
                // determined.
                if c.abs() > 0.95 {
                    let (na, nb) = (names[a], names[b]);
                    let what = match self.determined_combination(a, b) {
                        Some((combination, half, ha, hb)) => format!(
                            "the data determine {combination} (±{half:.2} %, 95 %) better than either (±{ha:.2} %, ±{hb:.2} %)"
                        ),
                        None => "the data hardly separate them".to_string(),
                    };
                    warnings.push(format!(
                        "{na} and {nb} are correlated ({c:.3}): {what}, and their intervals hold only as far as the model is right along that direction"
                    ));
                }
            }
            warnings.extend(too_wide(a, self.ci95[a]));
        }
        warnings
    }
}

/// One run's (or window's) scaled residuals and, when asked for, its compared samples.
type RunResiduals = (Vec<f64>, Vec<(Vec<f64>, Vec<f64>)>);

impl Operator for FitProblem<'_> {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    fn apply(&self, z: &Vec<f64>) -> Result<Vec<f64>, Error> {
        self.last
            .residuals(z, |x: &[f64]| self.evaluate(&self.from_opt(x), None))
    }
}

impl Jacobian for FitProblem<'_> {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, z: &Vec<f64>) -> Result<Mat<f64>, Error> {
        let upper = self.to_opt(&self.settings.upper);
        self.last.jacobian(
            z,
            &|x: &[f64]| self.evaluate(&self.from_opt(x), None),
            &upper,
        )
    }
}

/// Plain Gauss–Newton on the scaled residuals.
impl crate::lm::WorkingResiduals for FitProblem<'_> {}

/// What a fit found.
#[derive(Debug, Clone)]
pub struct FitResult {
    pub names: Vec<&'static str>,
    pub estimate: Vec<f64>,
    pub std_error: Vec<f64>,
    pub ci95: Vec<(f64, f64)>,
    pub correlation: Vec<Vec<f64>>,
    pub cost_initial: f64,
    pub cost_final: f64,
    pub iterations: u64,
    pub simulations: usize,
    /// Per run, per channel: fit percent over the windows.
    pub fit_percent: Vec<Vec<Option<f64>>>,
    pub warnings: Vec<String>,
    /// Every start of a multi-start fit, in order (`None`: that start failed).
    pub starts: Vec<Option<StartResult>>,
    /// The method that produced it.
    pub method: Method,
    /// What the prediction-error method adds (surface, noise, innovations).
    pub pem: Option<crate::estimates::PemReport>,
}

/// The estimator: `prediction_error` (the default; [`crate::pem`]) or the windowed
/// `output_error` fit of this module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    #[default]
    PredictionError,
    OutputError,
}

/// One line of progress: which start, which iteration, the cost and the relative step.
#[derive(Debug, Clone)]
pub struct Progress {
    pub start: usize,
    pub starts: usize,
    /// Parameters held at these values in a refit after the fit (for example the split of
    /// the static sinkage at one load, `pem::fit`); empty in the fit itself.
    pub held: Vec<(&'static str, f64)>,
    pub iteration: u64,
    pub cost: f64,
    pub step: f64,
}

/// Receives the progress of a fit; called from the solver threads.
pub type ProgressFn = Arc<dyn Fn(&Progress) + Send + Sync>;

/// Passes argmin's per-iteration state to a [`ProgressFn`].
pub(crate) struct ProgressObserver {
    pub(crate) start: usize,
    pub(crate) starts: usize,
    pub(crate) held: Vec<(&'static str, f64)>,
    pub(crate) report: ProgressFn,
}

impl Observe<LmState> for ProgressObserver {
    fn observe_iter(&mut self, state: &LmState, kv: &KV) -> Result<(), Error> {
        (self.report)(&Progress {
            start: self.start,
            starts: self.starts,
            held: self.held.clone(),
            iteration: state.get_iter(),
            cost: state.get_cost(),
            step: kv
                .get("step")
                .and_then(|v| v.get_float())
                .unwrap_or(f64::NAN),
        });
        Ok(())
    }
}

/// What [`solve`] ends with.
pub(crate) struct Solved<P> {
    /// The best point and its cost.
    pub z: Vec<f64>,
    pub cost: f64,
    pub iterations: u64,
    /// The problem back (for its counters and caches).
    pub problem: P,
    /// The Jacobian the solver holds at `z` (`None` when it ended elsewhere), so that the
    /// uncertainty need not difference the model once more.
    pub jacobian: Option<Mat<f64>>,
}

/// Runs the Levenberg–Marquardt solver on `problem` from `z0` under argmin's executor, with
/// progress when an observer is given.
pub(crate) fn solve<P>(
    problem: P,
    lm: LevenbergMarquardt,
    z0: Vec<f64>,
    max_iters: u64,
    observer: Option<ProgressObserver>,
) -> Result<Solved<P>, Error>
where
    P: Operator<Param = Vec<f64>, Output = Vec<f64>>
        + Jacobian<Param = Vec<f64>, Jacobian = Mat<f64>>
        + crate::lm::WorkingResiduals,
{
    let mut exec = Executor::new(problem, lm).configure(|s| s.param(z0).max_iters(max_iters));
    if let Some(obs) = observer {
        exec = exec.add_observer(obs, ObserverMode::Always);
    }
    let mut res = exec.run()?;
    let z = res
        .state
        .get_best_param()
        .ok_or_else(|| Error::msg("the fit produced no parameters"))?
        .clone();
    // The solver only ever moves to a point of lower cost, so its current point is the best
    // one; the check keeps that an assumption that cannot go wrong silently.
    let jacobian = if res.state.get_param() == Some(&z) {
        res.state.take_jacobian()
    } else {
        None
    };
    let problem = res
        .problem
        .problem
        .ok_or_else(|| Error::msg("the solver did not hand the problem back"))?;
    Ok(Solved {
        z,
        cost: res.state.get_best_cost(),
        iterations: res.state.get_iter(),
        problem,
        jacobian,
    })
}

/// How one start of a multi-start fit ended.
#[derive(Debug, Clone)]
pub struct StartResult {
    pub initial: Vec<f64>,
    pub estimate: Vec<f64>,
    pub cost_final: f64,
    pub iterations: u64,
}

/// The starting points of a multi-start fit: the settings' initial values, then points
/// spread over a factor of two either side of them (log coordinates; ±50 % of the value for
/// parameters that may be negative), clamped to the bounds. The spread comes from a fixed
/// sequence, so the starts, and the result, are the same on every run. Physical values.
pub fn starting_points(problem: &FitProblem, settings: &FitSettings) -> Vec<Vec<f64>> {
    let z0 = problem.to_opt(&settings.initial);
    let (lo, hi) = (
        problem.to_opt(&settings.lower),
        problem.to_opt(&settings.upper),
    );
    let mut rng = sandvib_model::rng::Gaussian::new(0x5EED_5A4D);
    let mut uniform = move || 2.0 * rng.uniform() - 1.0;
    let mut points = vec![settings.initial.clone()];
    for _ in 1..settings.starts.max(1) {
        let z = (0..z0.len())
            .map(|i| {
                let spread = if problem.log[i] {
                    std::f64::consts::LN_2
                } else {
                    0.5 * z0[i].abs().max(1e-12)
                };
                (z0[i] + spread * uniform()).clamp(lo[i], hi[i])
            })
            .collect::<Vec<f64>>();
        points.push(problem.from_opt(&z));
    }
    points
}

/// Runs the fit from the settings' initial values (and further starts when asked).
pub fn fit(runs: &[FitRun], settings: &FitSettings) -> Result<FitResult, Error> {
    fit_with_progress(runs, settings, None)
}

/// [`fit`], reporting every iteration of every start.
pub fn fit_with_progress(
    runs: &[FitRun],
    settings: &FitSettings,
    progress: Option<ProgressFn>,
) -> Result<FitResult, Error> {
    use rayon::prelude::*;
    let problem = FitProblem::new(runs, settings)?;
    let (lo, hi) = (
        problem.to_opt(&settings.lower),
        problem.to_opt(&settings.upper),
    );
    let points = starting_points(&problem, settings);
    let cost_initial = 0.5
        * problem
            .apply(&problem.to_opt(&points[0]))?
            .iter()
            .map(|r| r * r)
            .sum::<f64>();
    let n_starts = points.len();
    // Starts run in parallel; each has its own problem (the solver owns it) and so its own
    // residual cache. A start that fails is reported only when every start fails.
    // Per start: the optimum in optimizer coordinates, its cost, iterations, simulations
    // and the Jacobian the solver holds there.
    type Outcome = Result<(Vec<f64>, f64, u64, usize, Option<Mat<f64>>), Error>;
    let outcomes: Vec<Outcome> = points
        .par_iter()
        .enumerate()
        .map(|(k, x0)| {
            let problem = FitProblem::new(runs, settings)?;
            let z0 = problem.to_opt(x0);
            let observer = progress.as_ref().map(|report| ProgressObserver {
                start: k,
                starts: n_starts,
                held: Vec::new(),
                report: report.clone(),
            });
            let lm = LevenbergMarquardt::new(lo.clone(), hi.clone());
            let Solved {
                z,
                cost,
                iterations: iters,
                problem,
                jacobian,
            } = solve(problem, lm, z0, settings.max_iters, observer)?;
            let sims = problem.simulations.load(Ordering::Relaxed);
            Ok((z, cost, iters, sims, jacobian))
        })
        .collect();
    let mut starts = Vec::new();
    let mut jacobians = Vec::new();
    let mut best: Option<(usize, f64)> = None;
    let mut first_error = None;
    let mut simulations = problem.simulations.load(Ordering::Relaxed);
    for (k, o) in outcomes.into_iter().enumerate() {
        match o {
            Ok((z, cost, iters, sims, jacobian)) => {
                simulations += sims;
                jacobians.push(jacobian);
                // Ties go to the earlier start, so the choice is deterministic.
                if best.is_none_or(|(_, c)| cost < c) {
                    best = Some((k, cost));
                }
                starts.push(Some(StartResult {
                    initial: points[k].clone(),
                    estimate: problem.from_opt(&z),
                    cost_final: cost,
                    iterations: iters,
                }));
            }
            Err(e) => {
                first_error.get_or_insert(e);
                starts.push(None);
                jacobians.push(None);
            }
        }
    }
    let Some((best_k, _)) = best else {
        return Err(first_error.unwrap_or_else(|| Error::msg("no start ran")));
    };
    let chosen = starts[best_k].clone().expect("the best start succeeded");
    let estimate = chosen.estimate.clone();
    let z = problem.to_opt(&estimate);
    let iterations = chosen.iterations;
    let mut rec = Vec::new();
    let before = problem.simulations.load(Ordering::Relaxed);
    let r = problem.evaluate(&estimate, Some(&mut rec))?;
    // The Jacobian is the one the best start's solver ended with at its optimum (the same
    // forward differences of the same problem), else differenced again: n + 1 evaluations of
    // every window fewer.
    let j = match jacobians.swap_remove(best_k) {
        Some(j) => j,
        None => problem.jacobian(&z)?,
    };
    let simulations = simulations + problem.simulations.load(Ordering::Relaxed) - before;
    let (n, m) = (z.len(), r.len());
    let cost_final = crate::lm::cost_of(&r);
    // Residuals of neighbouring samples are correlated; count effective samples from the
    // lag-1 autocorrelation ρ: n_eff = n (1 − ρ)/(1 + ρ).
    let mean = r.iter().sum::<f64>() / m as f64;
    let var = r.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
    let rho = (r
        .windows(2)
        .map(|w| (w[0] - mean) * (w[1] - mean))
        .sum::<f64>()
        / var)
        .clamp(0.0, 0.99);
    let n_eff = (m as f64 * (1.0 - rho) / (1.0 + rho)).max(n as f64 + 1.0);
    let sigma2 = 2.0 * cost_final / (n_eff - n as f64);
    // Covariance in optimizer coordinates, inflated by m / n_eff for the correlation.
    let jtj = j.transpose() * &j;
    let cov_z = invert(&jtj).map(|inv| {
        let f = sigma2 * m as f64 / n_eff;
        Mat::from_fn(n, n, |a, b| inv[(a, b)] * f)
    });
    let mut warnings = Vec::new();
    let unc = match &cov_z {
        Some(c) => Uncertainty::from_cov(&z, &estimate, &problem.log, c),
        None => {
            warnings.push("JᵀJ is singular: the data cannot identify every free parameter".into());
            Uncertainty::unknown(n)
        }
    };
    let names: Vec<&'static str> = settings.free.iter().map(|id| id.name()).collect();
    warnings.extend(unc.warnings(&names, |a, (lo, hi)| {
        (hi - lo > estimate[a].abs())
            .then(|| format!("{}: the 95 % interval is wider than the estimate", names[a]))
    }));
    let Uncertainty {
        std_error,
        ci95,
        correlation,
        ..
    } = unc;
    let fit_percent = fit_percents(&rec);
    Ok(FitResult {
        names,
        estimate,
        std_error,
        ci95,
        correlation,
        cost_initial,
        cost_final,
        iterations,
        simulations,
        fit_percent,
        warnings,
        starts,
        method: Method::OutputError,
        pem: None,
    })
}

pub(crate) fn invert(a: &Mat<f64>) -> Option<Mat<f64>> {
    use faer::linalg::solvers::Solve;
    let n = a.nrows();
    let llt = a.llt(faer::Side::Lower).ok()?;
    Some(llt.solve(Mat::<f64>::identity(n, n)))
}

#[cfg(test)]
mod tests {
    use super::{Loss, Uncertainty};
    use faer::Mat;

    /// The correlation warning of two log-space parameters names the combination the data
    /// know best when each is known to ±50 %, and says that they hardly separate otherwise.
    #[test]
    fn a_correlation_warning_says_which_combination_is_known() {
        let warn = |sa: f64, sb: f64, c: f64| {
            let cov = Mat::from_fn(2, 2, |i, j| match (i, j) {
                (0, 0) => sa * sa,
                (1, 1) => sb * sb,
                _ => c * sa * sb,
            });
            let u = Uncertainty::from_cov(&[0.0, 0.0], &[1.0, 1.0], &[true, true], &cov);
            u.warnings(&["f0", "c0"], |_, _| None)
        };
        // The open set's f0 and c0: each ±1.9 %, their product ±0.22 % (95 %).
        let w = warn(0.0096, 0.0097, -0.993);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with("f0 and c0 are correlated (-0.993): the data determine their product (±0.22 %, 95 %) better than either (±1.90 %, ±1.92 %)"),
            "{w:?}"
        );
        // Positive: the ratio.
        assert!(warn(0.0096, 0.0097, 0.993)[0].contains("their ratio (±0.22 %"));
        // One of them beyond ±50 %: not separated.
        assert!(warn(0.0096, 0.3, -0.99)[0].contains("the data hardly separate them"));
        assert!(warn(0.0096, 0.0097, -0.9).is_empty());
    }

    /// `r̃²/2` must equal the loss `ρ(r)` and keep the sign of `r`.
    fn check((loss, d): (Loss, f64), r: f64, rho: f64) {
        let t = loss.apply(r, d);
        assert!(
            (0.5 * t * t - rho).abs() <= 1e-12 * rho.max(1.0),
            "{loss:?} at {r}: {t}"
        );
        assert_eq!(t.signum(), r.signum());
    }

    #[test]
    fn robust_losses_match_their_definitions() {
        check((Loss::Linear, 1.0), -2.5, 3.125);
        check((Loss::Huber, 1.0), 0.5, 0.125);
        check((Loss::Huber, 1.0), -4.0, 3.5);
        check(
            (Loss::SoftL1, 2.0),
            3.0,
            4.0 * ((1.0f64 + 2.25).sqrt() - 1.0),
        );
        // Small residuals behave as least squares, without cancellation.
        check((Loss::SoftL1, 2.0), 1e-9, 0.5e-18);
        assert!((Loss::SoftL1.apply(1e-9, 2.0) - 1e-9).abs() < 1e-20);
    }
}
