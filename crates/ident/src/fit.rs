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

use crate::lm::{LevenbergMarquardt, fd_jacobian};
use argmin::core::{Error, Executor, Jacobian, Operator, State};
use faer::Mat;
use sandvib_model::sim::Sampled;
use sandvib_model::sim::idx;
use sandvib_model::{ParamId, Params, Plant, RunData, Simulator, Surface};
use std::sync::Mutex;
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
    last: Mutex<Option<(Vec<f64>, Vec<f64>)>>,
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
            last: Mutex::new(None),
        })
    }

    /// From physical values to the optimizer's coordinates and back.
    pub fn to_opt(&self, v: &[f64]) -> Vec<f64> {
        v.iter()
            .zip(&self.log)
            .map(|(x, l)| if *l { x.ln() } else { *x })
            .collect()
    }
    pub fn from_opt(&self, z: &[f64]) -> Vec<f64> {
        z.iter()
            .zip(&self.log)
            .map(|(x, l)| if *l { x.exp() } else { *x })
            .collect()
    }

    fn params_for(&self, base: &Params, values: &[f64]) -> Params {
        let mut p = *base;
        for (id, v) in self.settings.free.iter().zip(values) {
            p.set(*id, *v);
        }
        p
    }

    /// Window start indices of a run (grid samples).
    fn windows(&self, run: &RunData) -> Vec<usize> {
        let n = run.t.len();
        let w = (self.settings.window * run.rate) as usize;
        let stride = ((self.settings.window - self.settings.burn_in) * run.rate) as usize;
        let mut starts = Vec::new();
        let mut s = 0;
        while s + w < n {
            starts.push(s);
            s += stride.max(1);
        }
        starts
    }

    /// The scaled residuals, and per run and channel the (measured, simulated) pairs behind them.
    pub fn evaluate(
        &self,
        values: &[f64],
        mut record: Option<&mut Compared>,
    ) -> Result<Vec<f64>, Error> {
        let s = self.settings;
        let mut out = Vec::new();
        for (ri, run) in self.runs.iter().enumerate() {
            let p = self.params_for(&run.params, values);
            let plant = Plant::new(&p);
            let surface = Surface::flat();
            let sim = Simulator::new(&plant, &surface, sandvib_model::sim::DEFAULT_STEP)?;
            let d = &run.data;
            let tq = d
                .signal("motor_torque")
                .ok_or_else(|| Error::msg(format!("run `{}` has no motor_torque", d.name)))?;
            let input = Sampled::new(0.0, 1.0 / d.rate, tq.to_vec())?;
            let every = (d.rate / s.residual_rate).round().max(1.0) as usize;
            let (wm, ww, v) = (
                d.signal("motor_speed").unwrap_or(&[]),
                d.signal("wheel_speed").unwrap_or(&[]),
                d.signal("vehicle_speed").unwrap_or(&[]),
            );
            let mut pairs: Vec<(Vec<f64>, Vec<f64>)> =
                vec![(Vec::new(), Vec::new()); s.channels.len()];
            for start in self.windows(d) {
                let x0 = plant.window_state(wm[start], ww[start], v[start]);
                let n_out = ((s.window * s.residual_rate) as usize).max(2);
                let skip = (s.burn_in * s.residual_rate) as usize;
                let t0 = d.t[start];
                let mut k = 0usize;
                self.simulations.fetch_add(1, Ordering::Relaxed);
                sim.run(&input, x0, t0, 1.0 / s.residual_rate, n_out, |_, x, aux| {
                    let i = start + k * every;
                    if k >= skip && i < d.t.len() {
                        for (c, (ch, w)) in s.channels.iter().enumerate() {
                            let meas = d.signal(ch).map_or(f64::NAN, |m| m[i]);
                            let simv = model_output(ch, x, aux);
                            out.push(w * (meas - simv) / self.scales[c]);
                            pairs[c].0.push(meas);
                            pairs[c].1.push(simv);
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
                    Error::msg(format!("run `{}`: {e} with {}", d.name, named.join(", ")))
                })?;
            }
            if let Some(rec) = record.as_deref_mut() {
                if rec.len() <= ri {
                    rec.resize(ri + 1, Vec::new());
                }
                rec[ri] = pairs;
            }
        }
        Ok(out)
    }
}

impl Operator for FitProblem<'_> {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    fn apply(&self, z: &Vec<f64>) -> Result<Vec<f64>, Error> {
        let r = self.evaluate(&self.from_opt(z), None)?;
        *self.last.lock().expect("no panic holds this lock") = Some((z.clone(), r.clone()));
        Ok(r)
    }
}

impl Jacobian for FitProblem<'_> {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, z: &Vec<f64>) -> Result<Mat<f64>, Error> {
        let cached = self.last.lock().expect("no panic holds this lock").clone();
        let r0 = match cached {
            Some((zc, r)) if zc == *z => r,
            _ => self.apply(z)?,
        };
        let upper = self.to_opt(&self.settings.upper);
        // The perturbed columns go straight to `evaluate`, so they do not replace the cache.
        fd_jacobian(
            &|x: &[f64]| self.evaluate(&self.from_opt(x), None),
            z,
            &r0,
            &upper,
            1e-5,
        )
    }
}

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
}

/// Runs the fit from the settings' initial values.
pub fn fit(runs: &[FitRun], settings: &FitSettings) -> Result<FitResult, Error> {
    let problem = FitProblem::new(runs, settings)?;
    let z0 = problem.to_opt(&settings.initial);
    let (lo, hi) = (
        problem.to_opt(&settings.lower),
        problem.to_opt(&settings.upper),
    );
    let cost_initial = 0.5 * problem.apply(&z0)?.iter().map(|r| r * r).sum::<f64>();
    let res = Executor::new(problem, LevenbergMarquardt::new(lo, hi))
        .configure(|s| s.param(z0).max_iters(settings.max_iters))
        .run()?;
    let state = &res.state;
    let z = state
        .get_best_param()
        .ok_or_else(|| Error::msg("the fit produced no parameters"))?
        .clone();
    let iterations = state.get_iter();
    let problem = res
        .problem
        .problem
        .ok_or_else(|| Error::msg("problem lost"))?;
    let estimate = problem.from_opt(&z);
    let mut rec = Vec::new();
    let r = problem.evaluate(&estimate, Some(&mut rec))?;
    let j = problem.jacobian(&z)?;
    let simulations = problem.simulations.load(Ordering::Relaxed);
    let (n, m) = (z.len(), r.len());
    let cost_final = 0.5 * r.iter().map(|v| v * v).sum::<f64>();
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
    let mut std_error = vec![f64::NAN; n];
    let mut correlation = vec![vec![f64::NAN; n]; n];
    let mut ci95 = vec![(f64::NAN, f64::NAN); n];
    let mut warnings = Vec::new();
    if let Some(c) = &cov_z {
        for a in 0..n {
            let sz = c[(a, a)].max(0.0).sqrt();
            // Intervals are symmetric in the optimizer's coordinates (log for positive parameters).
            let (lo, hi) = (z[a] - 1.96 * sz, z[a] + 1.96 * sz);
            let back = |v: f64| if problem.log[a] { v.exp() } else { v };
            ci95[a] = (back(lo), back(hi));
            std_error[a] = if problem.log[a] { estimate[a] * sz } else { sz };
            for b in 0..n {
                correlation[a][b] = c[(a, b)] / (c[(a, a)] * c[(b, b)]).sqrt();
            }
        }
    } else {
        warnings.push("JᵀJ is singular: the data cannot identify every free parameter".into());
    }
    let names: Vec<&'static str> = settings.free.iter().map(|id| id.name()).collect();
    for a in 0..n {
        for b in a + 1..n {
            if correlation[a][b].abs() > 0.95 {
                warnings.push(format!(
                    "{} and {} are correlated ({:.3}): the data hardly separate them",
                    names[a], names[b], correlation[a][b]
                ));
            }
        }
        if ci95[a].1 - ci95[a].0 > estimate[a].abs() {
            warnings.push(format!(
                "{}: the 95 % interval is wider than the estimate",
                names[a]
            ));
        }
    }
    let fit_percent = rec
        .iter()
        .map(|chs| {
            chs.iter()
                .map(|(meas, sim)| sandvib_model::signal::fit_percent(meas, sim))
                .collect()
        })
        .collect();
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
    })
}

fn invert(a: &Mat<f64>) -> Option<Mat<f64>> {
    use faer::linalg::solvers::Solve;
    let n = a.nrows();
    let llt = a.llt(faer::Side::Lower).ok()?;
    Some(llt.solve(Mat::<f64>::identity(n, n)))
}
