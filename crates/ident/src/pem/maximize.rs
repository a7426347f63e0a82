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

/// One prediction-error fit; `held` names the parameters a refit holds, for its progress.
/// A refit (`held` not empty) starts from the fit's estimate, the surface's corner included,
/// so it does not search the corner's grid for a start. `vehicle` says which vehicle values
/// are estimated beside the model's parameters and which are held with their tolerance.
pub(super) fn fit_once(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    progress: Option<ProgressFn>,
    (held, vehicle): (Vec<(&'static str, f64)>, &VehicleSplit),
) -> Result<FitResult, IdentError> {
    // A refit at a held split is judged by the fit it refits: no mismatch checks.
    let held_refit = !held.is_empty();
    let Solved {
        problem,
        z,
        iterations,
        jacobian,
        x0,
        nll_initial,
    } = solve_once(runs, (fit, pem), progress, (held, vehicle))?;
    let estimate = problem.from_opt(&z);
    // One filter run at the estimate gives the innovations and the residuals. The Jacobian
    // is the one the solver ended with there, else differenced on those residuals: nine
    // filter passes fewer (with the solver's first evaluation taken from `r0`, 185 → 175 on
    // the sample fit when it landed, the result the same bit for bit).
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
    let jh = match problem.held.is_empty() {
        true => None,
        false => Some(problem.held_columns(&estimate, &r)?),
    };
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
    let cov = iv.covariance.as_ref().filter(|_| !held_refit);
    let mismatch = mismatch::checks(&problem, &at, cov)?;
    let n_model = fit.free.len();
    let report = VehicleReport::of(&problem, &iv, &estimate);
    let warnings = warnings_at(&problem, &iv, (&z, &estimate), &mismatch, &report);
    let sm = problem.surface_of(&estimate);
    let fitted_runs = vehicle::apply(runs, &report.values);
    let fit_percent = tracked_fit_percent(&fitted_runs, fit, pem, &estimate[..n_model], &sm)?;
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
    };
    mismatch::widen(&mut res, &problem.log[..n_model]);
    Ok(res)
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
/// refit at a held split) and solved.
fn solve_once<'a>(
    runs: &[FitRun],
    (fit, pem): (&'a FitSettings, &'a PemSettings),
    progress: Option<ProgressFn>,
    (held, vehicle): (Vec<(&'static str, f64)>, &VehicleSplit),
) -> Result<Solved<'a>, IdentError> {
    let problem = PemProblem::new(runs, fit, pem)?.with_vehicle(vehicle);
    let names = problem.names();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    // The start is reported with the result; the problem itself goes to the solver.
    let mut x0 = checked_start(&problem, &names)?;
    if held.is_empty() {
        corner_start(&problem, &mut x0)?;
    }
    let z0 = problem.to_opt(&x0);
    let r0 = problem.apply(&z0).map_err(IdentError::from_solver)?;
    let nll_initial = cost_of(&r0);
    let lm = solver(&problem, fit, names.len());
    let observer = progress.map(|report| ProgressObserver {
        start: 0,
        starts: 1,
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
    let x0 = problem.initial.clone();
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
