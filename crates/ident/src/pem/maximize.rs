//! One maximum-likelihood fit: the start checked and the surface corner's chosen, the
//! Levenberg–Marquardt of [`crate::lm`] configured for a negative log-likelihood, and the
//! result assembled at the estimate (intervals, warnings, innovations, fit percents).

use super::covariance::{self, MAX_FREE, at_bounds, width_warning};
use super::mismatch;
use super::prepare::PemSettings;
use super::problem::{PemProblem, SurfaceParam};
use super::surface::{corner_start, height_rms, height_rms_ratio, window_surfaces};
use super::vehicle::{self, VehicleSplit};
use super::vehicle_report::VehicleReport;
use crate::error::IdentError;
use crate::estimates::{
    FitResult, IntervalMethod, MismatchCheck, PemReport, StartResult, SurfaceModel,
};
use crate::lm::{LevenbergMarquardt, ProgressObserver, cost_of, solve};
use crate::output_error::FitProblem;
use crate::settings::{FitRun, FitSettings, Method, ProgressFn};
use argmin::core::{Jacobian, Operator};
use faer::Mat;
use std::sync::atomic::Ordering;

/// How one fit is run: what a refit holds, which vehicle values it estimates, and what the
/// fit before it already knows.
pub(super) struct Stage<'v> {
    /// The parameters a refit holds, for its progress (a refit at a held split is judged
    /// by the fit it refits: no mismatch checks).
    pub(super) held: Vec<(&'static str, f64)>,
    /// Which vehicle values are estimated beside the model's parameters and which are held
    /// with their tolerance.
    pub(super) vehicle: &'v VehicleSplit,
    /// The fit starts from an earlier fit's estimate, the surface's corner included, so it
    /// does not search the corner's grid for a start (six filter passes for a start the
    /// estimate already is).
    pub(super) from_estimate: bool,
    /// The fit screens the vehicle values (every candidate held): where the data determine
    /// some of them ([`vehicle::choose`]), the fit that estimates them supersedes this one,
    /// so its mismatch checks and fit percents are not computed, and its end is kept
    /// ([`Screened`]) for that fit's start.
    pub(super) screening: bool,
    /// The fit only gives another its start (the n⁻² stage before the steeper part is
    /// freed): no mismatch checks, no fit percents.
    pub(super) start_only: bool,
    /// The screening fit this one continues from its estimate: its Jacobian and residuals
    /// there are this fit's at its start.
    pub(super) after: Option<&'v Screened>,
    /// The stage's name in the progress ([`crate::Progress::stage`]).
    pub(super) label: &'static str,
}

impl<'v> Stage<'v> {
    /// Whether this is a screening fit that the fit estimating the vehicle values its
    /// `report` says the data determine supersedes.
    fn superseded(&self, report: &VehicleReport) -> bool {
        self.start_only
            || self.screening
                && !vehicle::choose(self.vehicle.held.clone(), report.held_information.as_ref())
                    .free
                    .is_empty()
    }

    /// A fit from the configured start.
    pub(super) fn start(vehicle: &'v VehicleSplit) -> Self {
        Stage {
            held: Vec::new(),
            vehicle,
            from_estimate: false,
            screening: false,
            start_only: false,
            after: None,
            label: "",
        }
    }
}

/// The end of a screening fit whose result is superseded: the optimizer's point, the
/// Jacobian there (Fisher form; the model's and the surface's columns), each held vehicle
/// value's column, and the residuals. At that point the fit that frees vehicle values
/// starts (their factors at 1, the file values), so these are its Jacobian and residuals
/// there: one full Jacobian of filter passes (a column per free parameter) and one pass
/// saved.
pub(super) struct Screened {
    z: Vec<f64>,
    j: Mat<f64>,
    jh: Mat<f64>,
    r: Vec<f64>,
    held: Vec<sandvib_model::ParamId>,
}

impl Screened {
    /// The end of `problem`'s fit at `z`, where the residuals are `r`, the Jacobian `j` and
    /// the held values' columns `jh`.
    fn at(problem: &PemProblem, (z, r): (Vec<f64>, Vec<f64>), j: Mat<f64>, jh: Mat<f64>) -> Self {
        Screened {
            held: problem.held.iter().map(|v| v.id).collect(),
            z,
            j,
            jh,
            r,
        }
    }

    /// Gives `problem`, which frees some of this fit's held vehicle values and starts at
    /// its estimate (`z0`, `x0`: the model's and the surface's coordinates within rounding
    /// of this fit's, every freed factor at 1), its Jacobian and residuals there: the model's
    /// and the surface's columns as they were, a freed value's its held column (the same
    /// forward difference, step 1e-5 in the log of the factor, that the solver's Jacobian
    /// takes), and the prior rows differenced as the solver differences them. Anywhere
    /// else nothing is given, and the solver evaluates them itself.
    fn seed(&self, problem: &PemProblem, z0: &[f64], x0: &[f64]) -> Result<(), IdentError> {
        let off = problem.vehicle_offset();
        let same_point = off == self.j.ncols()
            && z0.len() == off + problem.vehicle.len()
            && z0[..off]
                .iter()
                .zip(&self.z)
                .all(|(a, b)| (a - b).abs() <= 1e-12 * b.abs().max(1.0))
            && x0[off..].iter().all(|f| *f == 1.0);
        let columns: Option<Vec<usize>> = problem
            .vehicle
            .iter()
            .map(|v| self.held.iter().position(|h| *h == v.id))
            .collect();
        let (true, Some(columns)) = (same_point, columns) else {
            return Ok(());
        };
        let rows = self.r.len();
        let upper = problem.to_opt(&problem.upper);
        let mut j = Mat::<f64>::zeros(rows + columns.len(), z0.len());
        for c in 0..off {
            for k in 0..rows {
                j[(k, c)] = self.j[(k, c)];
            }
        }
        let mut r = self.r.clone();
        for (i, &h) in columns.iter().enumerate() {
            for k in 0..rows {
                j[(k, off + i)] = self.jh[(k, h)];
            }
            let sigma = problem.vehicle[i].sigma;
            let prior = |z: f64| (z.exp() - 1.0) / sigma;
            let zi = z0[off + i];
            let mut step = 1e-5 * zi.abs().max(1.0);
            if zi + step > upper[off + i] {
                step = -step;
            }
            j[(rows + i, off + i)] = (prior(zi + step) - prior(zi)) / step;
            r.push((x0[off + i] - 1.0) / sigma);
        }
        problem
            .last
            .residuals(z0, |_| Ok(r.clone()))
            .map_err(IdentError::from_solver)?;
        problem.seed_jacobian(z0, j);
        Ok(())
    }
}

/// One prediction-error fit.
pub(super) fn fit_once(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    progress: Option<ProgressFn>,
    stage: &Stage,
) -> Result<FitResult, IdentError> {
    Ok(run_stage(runs, (fit, pem), progress, stage)?.0)
}

/// [`fit_once`], and where it is a screening fit that the estimate of vehicle values
/// supersedes, its end for that fit's start.
pub(super) fn run_stage(
    runs: &[FitRun],
    (fit, pem): (&FitSettings, &PemSettings),
    progress: Option<ProgressFn>,
    stage: &Stage,
) -> Result<(FitResult, Option<Screened>), IdentError> {
    let Solved {
        problem,
        z,
        iterations,
        jacobian,
        x0,
        nll_initial,
    } = solve_once(runs, (fit, pem), progress, stage)?;
    let estimate = problem.from_opt(&z);
    // One filter run at the estimate gives the innovations and the residuals; the Jacobian
    // is the solver's last (nine passes fewer on the sample fit, the result bit for bit).
    let outs = problem.innovations(&estimate)?;
    let r = problem
        .last
        .residuals(&z, |_| Ok(problem.residuals_of(&outs, &estimate)))
        .map_err(IdentError::from_solver)?;
    let j = match jacobian {
        Some(j) => j,
        None => problem.jacobian(&z).map_err(IdentError::from_solver)?,
    };
    let w = problem.working_residuals(&r);
    let jh = (!problem.held.is_empty())
        .then(|| problem.held_columns(&estimate, &r))
        .transpose()?;
    let iv = covariance::intervals(&problem, &outs, (&j, &w), (&z, &estimate), jh.as_ref());
    let innovations = covariance::innovation_stats(&problem, &outs);
    let at = mismatch::AtEstimate {
        outs: &outs,
        j: &j,
        w: &w,
        r: &r,
        z: &z,
        estimate: &estimate,
    };
    let n_model = fit.free.len();
    let report = VehicleReport::of(&problem, &iv, &estimate);
    let superseded = stage.superseded(&report);
    let sm = problem.surface_of(&estimate);
    let cov = iv.covariance.as_ref().filter(|_| stage.held.is_empty());
    let (mismatch, fit_percent) = match superseded {
        true => (Vec::new(), Vec::new()),
        false => reported_extras(&problem, (&at, cov), (runs, fit, pem), &report, &sm)?,
    };
    let warnings = warnings_at(&problem, &iv, (&z, &estimate), &mismatch, &report);
    let surface_rms_ci95 = surface_rms_interval(&problem, &iv.unc, &sm, &estimate);
    let model = |v: &[f64]| v[..n_model].to_vec();
    let nll_final = cost_of(&r);
    let mut res = FitResult {
        names: fit.free.iter().map(|id| id.name()).collect(),
        estimate: model(&estimate),
        std_error: model(&iv.unc.std_error),
        ci95: iv.unc.ci95[..n_model].to_vec(),
        correlation: iv.unc.correlation[..n_model]
            .iter()
            .map(|row| row[..n_model].to_vec())
            .collect(),
        cost_initial: nll_initial,
        cost_final: nll_final,
        iterations,
        simulations: problem.evaluations.load(Ordering::Relaxed),
        fit_percent,
        warnings,
        interval: vec![IntervalMethod::Sandwich; n_model],
        interval_std_error: vec![None; n_model],
        starts: vec![Some(StartResult {
            initial: model(&x0),
            estimate: model(&estimate),
            cost_final: nll_final,
            iterations,
        })],
        method: Method::PredictionError,
        pem: Some(PemReport {
            model: sm,
            surface_rms: height_rms(&sm),
            surface_rms_ci95,
            torque_noise: problem.runs.first().map_or(0.0, |r| r.torque_sigma),
            nll_initial,
            nll_final,
            innovations,
            mismatch,
            std_error_fisher: model(&iv.fisher.std_error),
            static_sinkage: None,
            load_sinkages: None,
        }),
        vehicle: report.values,
        uncertainty_parts: report.parts,
        held_information: report.held_information,
    };
    mismatch::widen(&mut res, &problem.log[..n_model]);
    let screened = jh
        .filter(|_| superseded)
        .map(|jh| Screened::at(&problem, (z, r), j, jh));
    Ok((res, screened))
}

/// The mismatch checks and the fit percents ([`reported_extras`]).
type Extras = (Vec<MismatchCheck>, Vec<Vec<Option<f64>>>);

/// What only a fit whose result is reported needs, at its estimate: the mismatch checks
/// (`cov`: none for a refit at a held split, which its fit judges) and the fit percents on
/// the surface the filter tracked.
fn reported_extras(
    problem: &PemProblem,
    (at, cov): (&mismatch::AtEstimate, Option<&Mat<f64>>),
    (runs, fit, pem): (&[FitRun], &FitSettings, &PemSettings),
    report: &VehicleReport,
    sm: &SurfaceModel,
) -> Result<Extras, IdentError> {
    let mismatch = mismatch::checks(problem, at, cov)?;
    let fitted_runs = vehicle::apply(runs, &report.values);
    let model = &at.estimate[..fit.free.len()];
    let fit_percent = tracked_fit_percent(&fitted_runs, fit, pem, model, sm)?;
    Ok((mismatch, fit_percent))
}

/// The negative log-likelihood at the start of `fit` (its estimate, for a fit from an
/// estimate) under `pem`'s surface model, every vehicle value at its file value: one filter
/// pass. With the filter passes it took, for the fit's count.
pub(super) fn nll_at_start(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
) -> Result<(f64, usize), IdentError> {
    let (nll, passes) = nll_at_starts(runs, (fit, pem), &[Vec::new()])?;
    Ok((nll[0], passes))
}

/// The negative log-likelihood as [`nll_at_start`] has it at each of `starts`: the start
/// with its first values replaced by the start's (values of `fit.free`; an empty one is the
/// start itself), one problem made for them all and one filter pass each; with the passes.
pub(super) fn nll_at_starts(
    runs: &[FitRun],
    (fit, pem): (&FitSettings, &PemSettings),
    starts: &[Vec<f64>],
) -> Result<(Vec<f64>, usize), IdentError> {
    let problem = PemProblem::new(runs, fit, pem)?;
    let names = problem.names();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let x0 = checked_start(&problem, &names)?;
    let mut nll = Vec::with_capacity(starts.len());
    for start in starts {
        let mut x = x0.clone();
        x[..start.len()].copy_from_slice(start);
        let z = problem.to_opt(&checked_at(&problem, &names, x)?);
        nll.push(cost_of(
            &problem.apply(&z).map_err(IdentError::from_solver)?,
        ));
    }
    Ok((nll, problem.evaluations.load(Ordering::Relaxed)))
}

/// The solver's end: the problem, the estimate in the optimizer's coordinates, the
/// iterations, the Jacobian it ended with (where it kept one), the checked start and the negative log-likelihood there.
struct Solved<'a> {
    problem: PemProblem<'a>,
    z: Vec<f64>,
    iterations: u64,
    jacobian: Option<Mat<f64>>,
    x0: Vec<f64>,
    nll_initial: f64,
}

/// The problem made, its start checked (the corner's start by the likelihood, not for a
/// fit from an estimate) and solved.
fn solve_once<'a>(
    runs: &[FitRun],
    (fit, pem): (&'a FitSettings, &'a PemSettings),
    progress: Option<ProgressFn>,
    stage: &Stage,
) -> Result<Solved<'a>, IdentError> {
    let problem = PemProblem::new(runs, fit, pem)?.with_vehicle(stage.vehicle);
    let names = problem.names();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    // The start is reported with the result; the problem itself goes to the solver.
    let mut x0 = checked_start(&problem, &names)?;
    if !stage.from_estimate {
        corner_start(&problem, &mut x0)?;
    }
    let z0 = problem.to_opt(&x0);
    if let Some(s) = stage.after {
        s.seed(&problem, &z0, &x0)?;
    }
    let held = stage.held.clone();
    let r0 = problem.apply(&z0).map_err(IdentError::from_solver)?;
    let nll_initial = cost_of(&r0);
    let lm = solver(&problem, fit, names.len());
    let observer = progress.map(|report| ProgressObserver {
        start: 0,
        starts: 1,
        stage: stage.label,
        held,
        report,
    });
    let solved = solve(problem, lm, z0, fit.max_iters, observer)?;
    Ok(Solved {
        problem: solved.problem,
        z: solved.z,
        iterations: solved.iterations,
        jacobian: solved.jacobian,
        x0,
        nll_initial,
    })
}

/// The interval of the band part's contribution to the surface height's RMS, when its RMS
/// is free and has not vanished (scaled from the model's `h₁` to that contribution).
fn surface_rms_interval(
    problem: &PemProblem,
    unc: &crate::uncertainty::Uncertainty,
    sm: &SurfaceModel,
    estimate: &[f64],
) -> Option<(f64, f64)> {
    let n_model = problem.fit.free.len();
    let h_scale = height_rms_ratio(sm);
    problem
        .extra
        .iter()
        .position(|p| *p == SurfaceParam::Rms)
        .filter(|i| !problem.vanished(estimate).contains(&(n_model + i)))
        .map(|i| {
            let (l, h) = unc.ci95[n_model + i];
            (l * h_scale, h * h_scale)
        })
}

/// The fit's warnings at the estimate (`z` in the optimizer's coordinates, `estimate` in
/// physical values): a singular information, wide intervals (of the model's and the
/// surface's parameters; a vehicle value's is judged against its tolerance), correlations
/// (not between two vehicle values: they put no model parameter in doubt), bounds, a
/// richer surface model the data ask for ([`mismatch`]), and the vehicle values'.
fn warnings_at(
    problem: &PemProblem,
    iv: &covariance::Intervals,
    (z, estimate): (&[f64], &[f64]),
    mismatch: &[MismatchCheck],
    report: &VehicleReport,
) -> Vec<sandvib_model::Warning> {
    let names = problem.names();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let unc = &iv.unc;
    let mut warnings: Vec<_> = iv.singular.clone().into_iter().collect();
    let off = problem.vehicle_offset();
    let is_vehicle = |p: &String| names[off..].contains(&p.as_str());
    let vanished = problem.vanished(estimate);
    let names_vanished = |w: &sandvib_model::Warning| {
        w.parameters
            .iter()
            .any(|p| vanished.iter().any(|&v| names[v] == p.as_str()))
    };
    warnings.extend(
        unc.warnings(&names, |a, ci| {
            (a < off && !vanished.contains(&a))
                .then(|| width_warning(names[a], estimate[a], ci))
                .flatten()
        })
        .into_iter()
        .filter(|w| !(w.parameters.len() > 1 && w.parameters.iter().all(is_vehicle)))
        .filter(|w| !names_vanished(w)),
    );
    warnings.extend(at_bounds(problem, z, &names, &unc.correlation));
    let n_model = problem.fit.free.len();
    warnings.extend(
        mismatch
            .iter()
            .filter_map(|c| mismatch::warning(c, &names[..n_model], &estimate[..n_model])),
    );
    warnings.extend(report.warnings(&names[..n_model]));
    warnings
}

/// The windowed fit percent at the estimate, as the output-error fit reports it, but with
/// each window on the surface the filter tracked under its run: on a flat surface the
/// windows miss the surface-driven part of the speeds, and on a sand with 20 % more slip
/// sinkage (c0) the 220 Nm run's motor speed fitted 79.8 % flat (below the calibration's
/// 90 % gate) although the estimate was within 1 % of the truth.
fn tracked_fit_percent(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    estimate: &[f64],
    surface: &SurfaceModel,
) -> Result<Vec<Vec<Option<f64>>>, IdentError> {
    FitProblem::new(runs, fit)?
        .with_surfaces(window_surfaces(runs, fit, pem, estimate, surface))
        .fit_percent(estimate)
}

/// The problem's start, every value inside its bounds, and at most [`MAX_FREE`] of them.
fn checked_start(problem: &PemProblem, names: &[&str]) -> Result<Vec<f64>, IdentError> {
    if names.len() > MAX_FREE {
        return Err(IdentError::TooManyFree {
            free: names.len(),
            max: MAX_FREE,
        });
    }
    checked_at(problem, names, problem.initial.clone())
}

/// `x0`, every value inside the problem's bounds.
fn checked_at(problem: &PemProblem, names: &[&str], x0: Vec<f64>) -> Result<Vec<f64>, IdentError> {
    let (lower, upper) = (&problem.lower, &problem.upper);
    for (i, name) in names.iter().enumerate() {
        if !(lower[i] <= x0[i] && x0[i] <= upper[i]) {
            return Err(IdentError::StartOutsideBounds {
                name: name.to_string(),
                value: x0[i],
                lower: lower[i],
                upper: upper[i],
            });
        }
    }
    Ok(x0)
}

/// The solver, set for a negative log-likelihood of `n` parameters.
fn solver(problem: &PemProblem, fit: &FitSettings, n: usize) -> LevenbergMarquardt {
    // The negative log-likelihood is of the order of the number of samples (≈ 8e4 on the
    // open set); a relative decrease below 1e-8 is under 1e-3 of it, far below what moves
    // a parameter within its interval, and the last iterations of a 1e-10 tolerance were
    // a fifth of the fit's time there.
    // And the cost is a negative log-likelihood, so how far the optimum still is has an
    // absolute scale: when the Gauss–Newton model says at most 0.01 is left to gain, the
    // optimum lies within √0.02 = 0.14 standard errors (Fisher metric) of the current
    // point. On the sample set the last six iterations of 26 gained 0.09 together.
    let mut lm = LevenbergMarquardt::new(
        problem.to_opt(&problem.lower),
        problem.to_opt(&problem.upper),
    );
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
    // So are the surface parts' RMS, which go to their bound where the course has none of
    // that part.
    lm.linear_decrease = (0..n)
        .map(|i| {
            problem.log[i]
                && if i < n_model {
                    !fit.free[i].info().positive
                } else {
                    problem
                        .extra
                        .get(i - n_model)
                        .is_some_and(|p| p.is_part_rms())
                }
        })
        .collect();
    lm
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pem::fixtures::{f0_c0_fit, n2_pem, sample_run};
    use sandvib_model::ParamId;

    /// The Jacobian a fit that frees vehicle values is given at its start from the screening
    /// fit ([`Screened::seed`]) is the one its solver would difference there, column for
    /// column (the model's, the surface's, the freed values' with their prior rows), and it
    /// is given only there.
    #[test]
    fn the_seeded_jacobian_is_the_one_the_solver_differences() {
        let runs = [sample_run()];
        let fit = f0_c0_fit(&runs[0]);
        let pem = n2_pem();
        let wanted = [
            ParamId::MotorInertia,
            ParamId::TireRadius,
            ParamId::DamperRate,
        ];
        let candidates: Vec<_> = vehicle::candidates(&runs, &fit)
            .into_iter()
            .filter(|v| wanted.contains(&v.id))
            .collect();
        assert_eq!(candidates.len(), 3);
        let screen = VehicleSplit {
            free: Vec::new(),
            held: candidates.clone(),
        };
        let problem = PemProblem::new(&runs, &fit, &pem)
            .unwrap()
            .with_vehicle(&screen);
        // As a screening fit ends: the residuals and the held columns at the estimate as the
        // solver's point gives it.
        let z = problem.to_opt(&problem.initial);
        let r = problem.apply(&z).unwrap();
        let screened = Screened {
            j: problem.jacobian(&z).unwrap(),
            jh: problem.held_columns(&problem.from_opt(&z), &r).unwrap(),
            held: candidates.iter().map(|v| v.id).collect(),
            z,
            r,
        };
        // Free the tyre radius and the damper, in the other order than screened.
        let split = VehicleSplit {
            free: vec![candidates[2].clone(), candidates[1].clone()],
            held: vec![candidates[0].clone()],
        };
        let next = PemProblem::new(&runs, &fit, &pem)
            .unwrap()
            .with_vehicle(&split);
        let x0 = next.initial.clone();
        let z0 = next.to_opt(&x0);
        screened.seed(&next, &z0, &x0).unwrap();
        let seeded = next.jacobian(&z0).unwrap();
        let passes = next.evaluations.load(Ordering::Relaxed);
        let fresh = next.jacobian(&z0).unwrap();
        assert_eq!(passes, 0, "the seed needs no filter pass");
        assert_eq!(
            (seeded.nrows(), seeded.ncols()),
            (fresh.nrows(), fresh.ncols())
        );
        assert_eq!(fresh.ncols(), 5, "f0, c0, the surface RMS and two factors");
        for c in 0..fresh.ncols() {
            let scale = (0..fresh.nrows())
                .map(|k| fresh[(k, c)].abs())
                .fold(0.0, f64::max);
            let worst = (0..fresh.nrows())
                .map(|k| (seeded[(k, c)] - fresh[(k, c)]).abs())
                .fold(0.0, f64::max);
            let at = (0..fresh.nrows())
                .max_by(|a, b| {
                    (seeded[(*a, c)] - fresh[(*a, c)])
                        .abs()
                        .total_cmp(&(seeded[(*b, c)] - fresh[(*b, c)]).abs())
                })
                .unwrap();
            assert!(
                scale > 0.0 && worst <= 1e-12 * scale,
                "column {c}: {worst} of {scale} at row {at} of {}: {} against {}",
                fresh.nrows(),
                seeded[(at, c)],
                fresh[(at, c)]
            );
        }
        // The residuals there are given too; elsewhere the solver differences itself.
        assert_eq!(next.apply(&z0).unwrap(), {
            let mut r = screened.r.clone();
            r.extend([0.0, 0.0]);
            r
        });
        let mut z1 = z0.clone();
        z1[0] += 1e-3;
        let before = next.evaluations.load(Ordering::Relaxed);
        next.jacobian(&z1).unwrap();
        assert!(next.evaluations.load(Ordering::Relaxed) > before);
    }
}
