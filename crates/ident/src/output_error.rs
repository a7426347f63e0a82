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

use crate::error::IdentError;
use crate::estimates::{FitResult, IntervalMethod, StartResult};
use crate::lm::{
    LevenbergMarquardt, ProgressObserver, ResidualCache, Solution, WorkingResiduals, solve,
};
use crate::settings::{FitRun, FitSettings, Method, ProgressFn};
use crate::uncertainty::{Uncertainty, from_log, invert, to_log};
use argmin::core::{Error, Jacobian, Operator};
use faer::Mat;
use sandvib_model::sim::Grid;
use sandvib_model::sim::idx;
use sandvib_model::{Params, Plant, RunData, Simulator, Surface, Warning, WarningCode};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Per run, per channel: the measured and the simulated samples behind the residuals.
pub type Compared = Vec<Vec<(Vec<f64>, Vec<f64>)>>;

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
    pub fn new(runs: &'a [FitRun], settings: &'a FitSettings) -> Result<Self, IdentError> {
        let mut scales = Vec::new();
        for (ch, _) in &settings.channels {
            let all: Vec<f64> = runs
                .iter()
                .flat_map(|r| r.data.signal(ch).unwrap_or(&[]).iter().copied())
                .collect();
            if all.is_empty() {
                return Err(IdentError::NoRunHasChannel {
                    channel: ch.clone(),
                });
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
    pub fn window_fit_percent(&self, values: &[f64]) -> Result<Vec<Option<f64>>, IdentError> {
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
    pub fn fit_percent(&self, values: &[f64]) -> Result<Vec<Vec<Option<f64>>>, IdentError> {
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
    ) -> Result<Vec<f64>, IdentError> {
        use rayon::prelude::*;
        let want_pairs = record.is_some();
        let per_run: Vec<Result<RunResiduals, IdentError>> = self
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
    ) -> Result<RunResiduals, IdentError> {
        use rayon::prelude::*;
        let s = self.settings;
        let p = self.params_for(&run.params, values);
        let plant = Plant::new(&p);
        let flat = Surface::flat();
        let tracked = self.surfaces.get(index).and_then(Option::as_ref);
        let surface = tracked.map_or(&flat, |w| &w.surface);
        let sim = Simulator::new(&plant, surface, sandvib_model::sim::DEFAULT_STEP)?;
        let d = &run.data;
        let input = run.torque_input()?;
        let every = (d.rate / s.residual_rate).round().max(1.0) as usize;
        let speeds = ["motor_speed", "wheel_speed", "vehicle_speed"].map(|c| d.signal(c));
        let [Some(_), Some(_), Some(_)] = speeds else {
            return Err(IdentError::WindowSpeeds {
                run: d.name.clone(),
            });
        };
        let measured: Vec<Option<&[f64]>> = s.channels.iter().map(|(ch, _)| d.signal(ch)).collect();
        // Masked grid points (interpolated across bad samples or a long gap) are not
        // measurements: they are left out, the same ones at every evaluation.
        let valid: Vec<Option<Vec<bool>>> = s.channels.iter().map(|(ch, _)| valid(d, ch)).collect();
        let n_out = ((s.window * s.residual_rate) as usize).max(2);
        let skip = (s.burn_in * s.residual_rate) as usize;
        let per_window: Vec<Result<RunResiduals, IdentError>> = self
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
                .map_err(|source| {
                    let names: Vec<&str> = s.free.iter().map(|id| id.name()).collect();
                    IdentError::Window {
                        run: d.name.clone(),
                        t: d.t[start],
                        parameters: crate::error::named_values(&names, values),
                        source: Box::new(source),
                    }
                })?;
                Ok((res, pairs))
            })
            .collect();
        merge_windows(per_window, if want_pairs { s.channels.len() } else { 0 })
    }
}

/// Per grid point of `d`, whether channel `ch` is measured there (not masked); `None`
/// where the channel has no mask.
fn valid(d: &RunData, ch: &str) -> Option<Vec<bool>> {
    d.masks.iter().any(|m| m.channel == ch).then(|| d.valid(ch))
}

/// A run's windows put together in time order: their residuals, and per channel (`pairs`
/// of them) the compared samples. The first failing window in time order is reported,
/// whatever thread found it first.
fn merge_windows(
    per_window: Vec<Result<RunResiduals, IdentError>>,
    pairs: usize,
) -> Result<RunResiduals, IdentError> {
    let mut out = Vec::new();
    let mut compared: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); pairs];
    for w in per_window {
        let (res, wp) = w?;
        out.extend(res);
        for (acc, (m, sm)) in compared.iter_mut().zip(wp) {
            acc.0.extend(m);
            acc.1.extend(sm);
        }
    }
    Ok((out, compared))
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

/// One run's (or window's) scaled residuals and, when asked for, its compared samples.
type RunResiduals = (Vec<f64>, Vec<(Vec<f64>, Vec<f64>)>);

impl Operator for FitProblem<'_> {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    fn apply(&self, z: &Vec<f64>) -> Result<Vec<f64>, Error> {
        self.last
            .residuals(z, |x: &[f64]| Ok(self.evaluate(&self.from_opt(x), None)?))
    }
}

impl Jacobian for FitProblem<'_> {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, z: &Vec<f64>) -> Result<Mat<f64>, Error> {
        let upper = self.to_opt(&self.settings.upper);
        self.last.jacobian(
            z,
            &|x: &[f64]| Ok(self.evaluate(&self.from_opt(x), None)?),
            &upper,
        )
    }
}

/// Plain Gauss–Newton on the scaled residuals.
impl WorkingResiduals for FitProblem<'_> {}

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

/// Per start of a multi-start fit: the optimum in optimizer coordinates, its cost,
/// iterations, simulations and the Jacobian the solver holds there.
type Outcome = Result<(Vec<f64>, f64, u64, usize, Option<Mat<f64>>), IdentError>;

/// Every start from its point, in parallel: each has its own problem (the solver owns it)
/// and so its own residual cache. A start that fails is reported only when every start
/// fails.
fn run_starts(
    runs: &[FitRun],
    settings: &FitSettings,
    points: &[Vec<f64>],
    progress: Option<&ProgressFn>,
    (lo, hi): (&[f64], &[f64]),
) -> Result<Vec<Outcome>, IdentError> {
    use rayon::prelude::*;
    let n_starts = points.len();
    let outcomes: Vec<Outcome> = points
        .par_iter()
        .enumerate()
        .map(|(k, x0)| {
            let problem = FitProblem::new(runs, settings)?;
            let z0 = problem.to_opt(x0);
            let observer = progress.map(|report| ProgressObserver {
                start: k,
                starts: n_starts,
                stage: "",
                held: Vec::new(),
                report: report.clone(),
            });
            let lm = LevenbergMarquardt::new(lo.to_vec(), hi.to_vec());
            let Solution {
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
    Ok(outcomes)
}

/// Runs the fit from the settings' initial values (and further starts when asked).
pub fn fit(runs: &[FitRun], settings: &FitSettings) -> Result<FitResult, IdentError> {
    fit_with_progress(runs, settings, None)
}

/// [`fit`], reporting every iteration of every start.
pub fn fit_with_progress(
    runs: &[FitRun],
    settings: &FitSettings,
    progress: Option<ProgressFn>,
) -> Result<FitResult, IdentError> {
    let problem = FitProblem::new(runs, settings)?;
    let points = starting_points(&problem, settings);
    let cost_initial = 0.5
        * problem
            .apply(&problem.to_opt(&points[0]))
            .map_err(IdentError::from_solver)?
            .iter()
            .map(|r| r * r)
            .sum::<f64>();
    // The bounds in the optimizer's coordinates, the same for every start.
    let (lo, hi) = (
        problem.to_opt(&settings.lower),
        problem.to_opt(&settings.upper),
    );
    let outcomes = run_starts(runs, settings, &points, progress.as_ref(), (&lo, &hi))?;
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
        return Err(first_error.unwrap_or(IdentError::NoStart));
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
        None => problem.jacobian(&z).map_err(IdentError::from_solver)?,
    };
    let simulations = simulations + problem.simulations.load(Ordering::Relaxed) - before;
    let names: Vec<&'static str> = settings.free.iter().map(|id| id.name()).collect();
    let (unc, warnings) = residual_uncertainty(&j, &r, (&z, &estimate), &problem.log, &names);
    let n = names.len();
    let cost_final = crate::lm::cost_of(&r);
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
        interval: vec![IntervalMethod::Residuals; n],
        interval_std_error: vec![None; n],
        starts,
        method: Method::OutputError,
        pem: None,
        vehicle: Vec::new(),
        uncertainty_parts: None,
        held_information: None,
    })
}

/// The output-error fit's uncertainty at `z` (optimizer coordinates; `estimate` the same
/// in physical values): `σ² (JᵀJ)⁻¹`, inflated for the residuals' lag-1 autocorrelation,
/// with the correlation and width warnings.
fn residual_uncertainty(
    j: &Mat<f64>,
    r: &[f64],
    (z, estimate): (&[f64], &[f64]),
    log: &[bool],
    names: &[&'static str],
) -> (Uncertainty, Vec<Warning>) {
    let (n, m) = (z.len(), r.len());
    let cost_final = crate::lm::cost_of(r);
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
    let jtj = j.transpose() * j;
    let cov_z = invert(&jtj).map(|inv| {
        let f = sigma2 * m as f64 / n_eff;
        Mat::from_fn(n, n, |a, b| inv[(a, b)] * f)
    });
    let mut warnings = Vec::new();
    let unc = match &cov_z {
        Some(c) => Uncertainty::from_cov(z, estimate, log, c),
        None => {
            warnings.push(Warning::new(
                WarningCode::NotDetermined,
                "JᵀJ is singular: the data cannot identify every free parameter",
            ));
            Uncertainty::unknown(n)
        }
    };
    warnings.extend(unc.warnings(names, |a, (lo, hi)| {
        (hi - lo > estimate[a].abs()).then(|| {
            Warning::new(
                WarningCode::WideInterval,
                format!("{}: the 95 % interval is wider than the estimate", names[a]),
            )
            .parameters([names[a]])
        })
    }));
    (unc, warnings)
}
