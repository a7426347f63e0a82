//! The static sinkage `a0 F_z + a1` and its split between a0 and a1: at one load (or loads
//! too close) the data determine the sum but not the split (`StaticSplit`); at loads apart,
//! a0's and a1's intervals hold the line through the loads' sinkages (`LoadLine`).

use super::covariance::width_warning;
use super::prepare::PemSettings;
use super::refit::{Ends, Refits, refit_at_ends};
use super::vehicle::VehicleSplit;
use super::{maximize, surface};
use crate::error::IdentError;
use crate::estimates::{FitResult, IntervalMethod, LoadSinkages, RunLevel, StaticSinkage};
use crate::settings::{FitRun, FitSettings, ProgressFn};
use sandvib_model::Plant;
use sandvib_model::warning::CORRELATION_LIMIT;
use sandvib_model::{Warning, WarningCode};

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
#[derive(Debug)]
pub struct StaticSplit {
    pub(super) ia0: usize,
    pub(super) ia1: usize,
    /// The mean static load `(m_1 + m_2) g` of the fit runs, and the least and the
    /// largest, N.
    pub(super) load: f64,
    pub(super) loads: (f64, f64),
    pub(super) sum: f64,
    pub(super) sum_ci: (f64, f64),
    pub(super) a0_bounds: (f64, f64),
    pub(super) a1_bounds: (f64, f64),
}

/// Whether the static loads of the fit runs leave the split of `a0 F_z + a1` to the
/// dynamics: one load (equal to 1e-9), or loads that differ too little for the data to
/// split the sinkage, which the correlation of a0 and a1 beyond [`CORRELATION_LIMIT`] (the identifiability
/// warning's threshold) says. Why the second: a second load of +2 % and +5 %
/// (`examples/coverage` with its third run at +20 and +50 kg) put a0 at +38 and +13 %, the
/// truth outside its interval on 5 of 5 days each.
fn split_undetermined(loads: &[f64], a0_a1_correlation: f64) -> bool {
    let (lo, hi) = load_range(loads);
    !loads.is_empty() && (hi - lo <= 1e-9 * hi.abs() || a0_a1_correlation.abs() > CORRELATION_LIMIT)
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

/// The variance of the static sinkage `a0 F_z + a1` at `load` that the vehicle values'
/// tolerances give (`FitResult::uncertainty_parts`, each value's signed part); 0 without
/// them.
fn vehicle_sum_var(res: &FitResult, (ia0, ia1): (usize, usize), load: f64) -> f64 {
    res.uncertainty_parts.as_ref().map_or(0.0, |p| {
        (p.from_vehicle.iter())
            .map(|row| (load * row[ia0] + row[ia1]).powi(2))
            .sum()
    })
}

/// The standard error `total` of a sinkage with the part that is not the vehicle values'
/// (variance `vehicle`) scaled by `scale`: what the runs' levels' scatter says of the data's
/// errors. The tolerances are common to the runs (one file value per vehicle), so they do
/// not scatter the levels and the χ² says nothing of them. Why: scaling the whole error,
/// as first built, took the independent `dunes` day 1's sinkage at the EV's load to
/// ±78.5 mm (95 %) on 31.7 mm, 93 % of its variance the tolerances'; with their part
/// unscaled ±22.3 mm (day 2, 21 % the tolerances': ±38.8 → ±34.5 mm). The truth inside on
/// both (errors +1.4 and +10.3 %).
fn scaled_sum_std(total: f64, vehicle: f64, scale: f64) -> f64 {
    let vehicle = vehicle.min(total * total);
    (vehicle + scale * scale * (total * total - vehicle)).sqrt()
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
    /// (to 1e-9), or the loads differ but a0 and a1 correlate beyond [`CORRELATION_LIMIT`]; `None`
    /// otherwise.
    pub(super) fn of(runs: &[FitRun], fit: &FitSettings, res: &FitResult) -> Option<StaticSplit> {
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
    pub(super) fn end(&self, sum: f64, max: bool) -> (f64, f64) {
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

    pub(super) fn apply(
        &self,
        (runs, vehicle): (&[FitRun], &VehicleSplit),
        fit: &FitSettings,
        pem: &PemSettings,
        progress: Option<ProgressFn>,
        res: &mut FitResult,
    ) -> Result<(), IdentError> {
        let (ia0, ia1) = (self.ia0, self.ia1);
        // a0 and a1 over the line, S anywhere in its interval.
        let (s_lo, s_hi) = self.sum_ci;
        res.ci95[ia0] = (self.end(s_lo, false).0, self.end(s_hi, true).0);
        res.ci95[ia1] = (self.end(s_lo, true).1, self.end(s_hi, false).1);
        for i in [ia0, ia1] {
            res.interval[i] = IntervalMethod::StaticSplit;
            res.interval_std_error[i] = None;
        }
        let ends = Ends {
            ia0,
            ia1,
            at: [self.end(self.sum, false), self.end(self.sum, true)],
        };
        let refits = refit_at_ends(ends, (runs, vehicle), fit, pem, progress, res);
        if let Some(p) = res.pem.as_mut() {
            p.static_sinkage = Some(StaticSinkage {
                load: self.load,
                sum: self.sum,
                sum_ci95: self.sum_ci,
                refits: refits.ends.clone(),
            });
        }
        // The bound warnings of a0 and a1 said their intervals assume the bound; they no
        // longer do. The width warnings are those of the intervals before: made again.
        let (n0, n1) = (res.names[ia0], res.names[ia1]);
        let names = res.names.clone();
        res.warnings.retain(|w| {
            let about = w.parameters.first().map(String::as_str);
            let bound = w.code == WarningCode::AtBound && (about == Some(n0) || about == Some(n1));
            let width =
                w.code == WarningCode::WideInterval && about.is_some_and(|a| names.contains(&a));
            !(bound || width)
        });
        for (i, name) in names.iter().enumerate() {
            res.warnings
                .extend(width_warning(name, res.estimate[i], res.ci95[i]));
        }
        res.warnings.push(self.warning(res, &refits));
        res.warnings.extend(refits.failed);
        Ok(())
    }

    /// The `not_determined` warning: the static sinkage the data determine, the split they
    /// do not, and the refits the other intervals hold.
    fn warning(&self, res: &FitResult, refits: &Refits) -> Warning {
        let (n0, n1) = (res.names[self.ia0], res.names[self.ia1]);
        let others: Vec<&str> = (0..res.names.len())
            .filter(|i| *i != self.ia0 && *i != self.ia1)
            .map(|i| res.names[i])
            .collect();
        let which = if self.loads.1 - self.loads.0 > 1e-9 * self.load {
            format!(
                "the fit runs' static loads ({:.0} … {:.0} N) differ too little to split the static sinkage ({n0} and {n1} correlated beyond {CORRELATION_LIMIT})",
                self.loads.0, self.loads.1
            )
        } else {
            format!("every fit run has one static load ({:.0} N)", self.load)
        };
        let at = if refits.ends.is_empty() && refits.failed.is_empty() {
            "the estimate".to_string()
        } else if refits.ends.is_empty() {
            "neither end (below)".to_string()
        } else {
            refits
                .ends
                .iter()
                .map(|(a0, a1)| format!("{n0} = {a0:.4e}, {n1} = {a1:.4e}"))
                .collect::<Vec<_>>()
                .join(" and ")
        };
        Warning::new(
            WarningCode::NotDetermined,
            format!(
                "{which}: the data determine the static sinkage {n0} F_z + {n1} = {:.4e} m [{:.4e}, {:.4e}] at {:.0} N but not how it splits; {n0} and {n1} are given over that line within their bounds, and the intervals of {} also hold the refits with the split at {at}. Runs at a load some 20 % apart (another sprung mass) separate them",
                self.sum,
                self.sum_ci.0,
                self.sum_ci.1,
                self.load,
                others.join(", "),
            ),
        )
        .parameters([n0, n1])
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
///
/// The sinkages' errors are the fit's, their data's part scaled up where the runs' own levels
/// (`run_levels`) scatter about their line beyond their errors (the χ² beyond its 95 %
/// point): the fit's covariance knows a run's mean height only as far as the surface model
/// has waves that long. Measured (BENCHMARKS.md, "The runs' own levels"): on the
/// independent `open-surfaces` days it fires on both `dunes` days (χ² 154 and 45 on one
/// degree of freedom, the errors ×12.4 and ×6.7) and on none of the other ten (χ² ≤ 1.4);
/// on the sample, the open set and the MDF pipeline χ² 0.30, 0.18, 0.32 (factor 1); on
/// the generated mix with the third run +500 kg on 2 of the 10 days with a line, taking
/// a0's and a1's intervals from 19 to 20 of 20 (day 17: a1 at its bound, −93 %, now inside).
/// The χ² compares the levels' scatter with each level's error with every other value
/// held, and the factor multiplies the sinkage's error with them free, which is far
/// larger: conservative by construction (`dunes` day 2: levels 0.24 mm off their line,
/// the sinkage ±34 mm), kept because it is what holds the truth on the mix; the
/// `levels_scatter` warning says how wide it leaves the sinkage.
#[derive(Debug)]
pub struct LoadLine {
    ia0: usize,
    ia1: usize,
    /// The standard errors of the line's slope (a0) and intercept (a1).
    sd: (f64, f64),
    report: LoadSinkages,
}

impl LoadLine {
    /// The line when a0 and a1 are both free and the fit runs have two or more distinct
    /// static loads (to 1e-9); `None` otherwise. Reads each run's own level
    /// ([`run_levels`]; its filter passes are added to `res.simulations`, a reading that
    /// fails to its warnings).
    pub(super) fn of(
        runs: &[FitRun],
        (fit, pem): (&FitSettings, &PemSettings),
        res: &mut FitResult,
    ) -> Option<LoadLine> {
        let (ia0, ia1) = split_indices(fit)?;
        let run_loads = static_loads(runs);
        let mut loads = run_loads.clone();
        loads.sort_by(f64::total_cmp);
        loads.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs());
        let (a0, a1) = (res.estimate[ia0], res.estimate[ia1]);
        let sum: Vec<f64> = loads.iter().map(|f| a0 * f + a1).collect();
        let sd: Vec<f64> = loads.iter().map(|f| sum_std(res, (ia0, ia1), *f)).collect();
        let mut line = line_std(&loads, &sd)?;
        // A reading that fails leaves the line as the fit has it, and says so: the check
        // must not cost the fit.
        let (run_levels, passes) = match run_levels((runs, &run_loads), (fit, pem), res, (ia0, ia1))
        {
            Ok(read) => read,
            Err(e) => {
                let (n0, n1) = (res.names[ia0], res.names[ia1]);
                res.warnings.push(
                    Warning::new(
                        WarningCode::RefitFailed,
                        format!(
                            "the runs' own static levels could not be read ({e}): the intervals of {n0} and {n1} do not hold a scatter of the runs' levels beyond the fit's errors"
                        ),
                    )
                    .parameters([n0, n1]),
                );
                (Vec::new(), 0)
            }
        };
        res.simulations += passes;
        let level_scatter = level_scatter(&run_levels);
        let scale = level_scatter.map_or(1.0, |(chi2, dof)| scatter_scale(chi2, dof));
        // Scaled only where the levels scatter, so that a factor of 1 leaves the fit's
        // errors bit for bit.
        let sd = if scale > 1.0 {
            let scaled: Vec<f64> = (loads.iter().zip(&sd))
                .map(|(f, s)| scaled_sum_std(*s, vehicle_sum_var(res, (ia0, ia1), *f), scale))
                .collect();
            line = line_std(&loads, &scaled)?;
            scaled
        } else {
            sd
        };
        let (sd0, sd1) = line;
        let ci = |x: f64, sd: f64, i: usize| {
            (
                (x - 1.96 * sd).max(fit.lower[i]),
                (x + 1.96 * sd).min(fit.upper[i]),
            )
        };
        Some(LoadLine {
            ia0,
            ia1,
            sd: (sd0, sd1),
            report: LoadSinkages {
                loads,
                sum,
                sum_std: sd,
                run_levels,
                level_scatter,
                scale,
                a0_ci95: ci(a0, sd0, ia0),
                a1_ci95: ci(a1, sd1, ia1),
            },
        })
    }

    /// Widens the intervals of a0 and a1 to hold the line's, makes their width warnings
    /// again, and reports the line.
    pub(super) fn apply(self, res: &mut FitResult) {
        for (i, (l, h), sd) in [
            (self.ia0, self.report.a0_ci95, self.sd.0),
            (self.ia1, self.report.a1_ci95, self.sd.1),
        ] {
            let c = &mut res.ci95[i];
            let widened = (c.0.min(l), c.1.max(h));
            if widened != *c {
                res.interval[i] = IntervalMethod::LoadsLine;
                res.interval_std_error[i] = Some(sd);
            }
            *c = widened;
            let name = res.names[i];
            res.warnings.retain(|w| {
                !(w.code == WarningCode::WideInterval
                    && w.parameters.first().is_some_and(|p| p == name))
            });
            res.warnings
                .extend(width_warning(name, res.estimate[i], res.ci95[i]));
        }
        res.warnings.extend(scatter_warning(
            &self.report,
            (res.names[self.ia0], res.names[self.ia1]),
        ));
        if let Some(p) = res.pem.as_mut() {
            p.load_sinkages = Some(self.report);
        }
    }
}

/// Where the runs' own levels widened the loads' line (`scale` above 1), the warning that
/// says the static sinkage itself is in doubt: at each load its value and 95 % interval,
/// the runs' levels and their χ², naming a0 and a1 (`names`). `None` otherwise.
///
/// Why a warning and not only a note: on the independent `dunes` days the fit's static
/// sinkage is +1.4 / +3.2 % and +10.3 / +12.0 % off (the truth inside its widened
/// interval on both), and nothing else in `fit.json` said that the sinkage, rather than
/// the split, is what the course leaves uncertain; the gate and `history` key on codes.
/// It is silent wherever the levels agree: the sample, the open set, the MDF pipeline, the
/// other ten independent days and the 20 well-specified generated days (BENCHMARKS.md,
/// "The runs' own levels").
fn scatter_warning(line: &LoadSinkages, (n0, n1): (&str, &str)) -> Option<Warning> {
    let note = line.scatter_note()?;
    let at: Vec<String> = (line.loads.iter().zip(&line.sum).zip(&line.sum_std))
        .map(|((f, s), sd)| format!("{:.2} ± {:.2} mm at {f:.0} N", 1e3 * s, 1.96e3 * sd))
        .collect();
    Some(
        Warning::new(
            WarningCode::LevelsScatter,
            format!(
                "the static sinkage is known only to {} (95 %): the runs' own levels {note}; more runs at each load, over other stretches of the course, average the course's levels out",
                at.join(" and ")
            ),
        )
        .parameters([n0, n1]),
    )
}

/// Half the spacing of the three values of a1 at which each run's likelihood is read for
/// its level, m: 0.5 mm, 1.7 % of the generated static sinkage (28.6 mm). The resistance is
/// linear in the sinkage, so the likelihood is near quadratic in the level over it.
const LEVEL_STEP: f64 = 5e-4;

/// Each fit run's own reading of its static level (`loads`: the runs' static loads), and the
/// filter passes it took (in passes over every run: three). Per run its likelihood alone, at the fit's estimate
/// (`res`, the settings `fit`, `pem`) with a1 at three values `LEVEL_STEP` apart inside
/// its bounds; the parabola through them gives the shift `d` the run prefers and its
/// standard error (its curvature). Empty where a run's likelihood is not convex in it or
/// the bounds leave no room for the three values.
///
/// Why: the loads' line takes its points' errors from the fit's covariance, which knows a
/// run's mean height only as far as the surface model has waves that long. Under waves
/// longer than the model's corner each run reads a level of its own (a run's mean height
/// is a sinkage at its load), and the line's interval was too narrow there: generated mix
/// day 17 with 500 kg more on the third run (a band out to 50 m, the runs' mean heights
/// −2.5, +3.9, +7.0 mm) had a1 at its lower bound, −93 %, outside its interval
/// (BENCHMARKS.md, "What the data determine of a0 and a1"). The runs' own levels show that
/// scatter where the runs share a load, or lie off the line through the loads.
pub(super) fn run_levels(
    (runs, loads): (&[FitRun], &[f64]),
    (fit, pem): (&FitSettings, &PemSettings),
    res: &FitResult,
    (ia0, ia1): (usize, usize),
) -> Result<(Vec<RunLevel>, usize), IdentError> {
    let (at, at_pem) = (
        fit.starting_at(&res.estimate),
        surface::pem_at_estimate(pem, res),
    );
    let (lo, hi) = (at.lower[ia1], at.upper[ia1]);
    let first = (at.initial[ia1] - LEVEL_STEP)
        .min(hi - 2.0 * LEVEL_STEP)
        .max(lo);
    let xs = [first, first + LEVEL_STEP, first + 2.0 * LEVEL_STEP];
    if xs[2] > hi || runs.is_empty() {
        return Ok((Vec::new(), 0));
    }
    let a0 = at.initial[ia0];
    let starts: Vec<Vec<f64>> = (xs.iter())
        .map(|x| {
            let mut v = at.initial.clone();
            v[ia1] = *x;
            v
        })
        .collect();
    let mut levels = Vec::with_capacity(runs.len());
    let mut run_passes = 0;
    for (run, load) in runs.iter().zip(loads) {
        let (nll, passes) =
            maximize::nll_at_starts(std::slice::from_ref(run), (&at, &at_pem), &starts)?;
        run_passes += passes;
        let curvature = (nll[0] - 2.0 * nll[1] + nll[2]) / (LEVEL_STEP * LEVEL_STEP);
        if !(curvature > 0.0 && curvature.is_finite()) {
            return Ok((Vec::new(), run_passes.div_ceil(runs.len())));
        }
        let slope = (nll[2] - nll[0]) / (2.0 * LEVEL_STEP);
        levels.push(RunLevel {
            run: run.data.name.clone(),
            load: *load,
            level: a0 * load + xs[1] - slope / curvature,
            level_std: curvature.sqrt().recip(),
        });
    }
    Ok((levels, run_passes.div_ceil(runs.len())))
}

/// The χ² of the levels about the weighted least-squares line through them (weights
/// `1/level_std²`) and its degrees of freedom, levels − 2; `None` with fewer than three
/// levels or fewer than two distinct loads.
fn level_scatter(levels: &[RunLevel]) -> Option<(f64, usize)> {
    if levels.len() < 3 {
        return None;
    }
    let w: Vec<f64> = levels.iter().map(|l| l.level_std.powi(-2)).collect();
    let loads: Vec<f64> = levels.iter().map(|l| l.load).collect();
    let (sw, mx, sxx) = weighted_spread(&loads, &w);
    let my = levels.iter().zip(&w).map(|(l, w)| w * l.level).sum::<f64>() / sw;
    if !(sxx > 1e-18 * sw * mx * mx && sxx.is_finite()) {
        return None;
    }
    let sxy: f64 = (levels.iter().zip(&w))
        .map(|(l, w)| w * (l.load - mx) * (l.level - my))
        .sum();
    let slope = sxy / sxx;
    let chi2 = (levels.iter().zip(&w))
        .map(|(l, w)| w * (l.level - my - slope * (l.load - mx)).powi(2))
        .sum();
    Some((chi2, levels.len() - 2))
}

/// The 95 % point of the χ² distribution with `k` degrees of freedom: tables to 10, the
/// Wilson–Hilferty approximation beyond (within 0.2 % there).
fn chi2_95(k: usize) -> f64 {
    const TABLE: [f64; 10] = [
        3.841, 5.991, 7.815, 9.488, 11.070, 12.592, 14.067, 15.507, 16.919, 18.307,
    ];
    match k {
        0 => f64::INFINITY,
        1..=10 => TABLE[k - 1],
        _ => {
            let a = 2.0 / (9.0 * k as f64);
            k as f64 * (1.0 - a + 1.644_854 * a.sqrt()).powi(3)
        }
    }
}

/// The factor on the loads' line's errors: `sqrt(χ²/dof)` where the runs' levels scatter
/// beyond their errors (the χ² beyond its 95 % point), 1 otherwise (the line's errors are
/// never made narrower, and a scatter the errors explain leaves them as the fit has them).
fn scatter_scale(chi2: f64, dof: usize) -> f64 {
    if chi2.is_finite() && chi2 > chi2_95(dof) {
        (chi2 / dof as f64).sqrt()
    } else {
        1.0
    }
}

/// The sum of the weights `w`, the weighted mean of `x` and the weighted sum of squares
/// about it: what a weighted least-squares line through points at `x` is made of.
fn weighted_spread(x: &[f64], w: &[f64]) -> (f64, f64, f64) {
    let sw: f64 = w.iter().sum();
    let mean = x.iter().zip(w).map(|(x, w)| x * w).sum::<f64>() / sw;
    let sxx: f64 = x.iter().zip(w).map(|(x, w)| w * (x - mean).powi(2)).sum();
    (sw, mean, sxx)
}

/// Standard errors of the slope and the intercept of the weighted least-squares line
/// through points at `x` with independent errors `sd`; `None` with fewer than two distinct
/// `x` or an error that is not positive and finite.
fn line_std(x: &[f64], sd: &[f64]) -> Option<(f64, f64)> {
    if sd.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return None;
    }
    let w: Vec<f64> = sd.iter().map(|s| 1.0 / (s * s)).collect();
    let (sw, mean, sxx) = weighted_spread(x, &w);
    if !(sxx > 0.0 && sxx.is_finite()) {
        return None;
    }
    Some(((1.0 / sxx).sqrt(), (1.0 / sw + mean * mean / sxx).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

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

    fn level(load: f64, level: f64, level_std: f64) -> RunLevel {
        RunLevel {
            run: String::new(),
            load,
            level,
            level_std,
        }
    }

    /// The runs' levels against their line: on it, a χ² of 0; two runs at one load 6.4 mm
    /// apart with errors of 0.2 mm (generated mix day 17's mean heights), far beyond the
    /// 95 % point and the errors scaled by sqrt(χ²); a scatter within the errors leaves
    /// them; fewer than three levels or one load, no scatter to read.
    #[test]
    fn the_runs_levels_widen_the_line_only_where_they_scatter_beyond_their_errors() {
        let on = [
            level(9316.3, 0.0286, 2e-4),
            level(9316.3, 0.0286, 2e-4),
            level(14221.3, 0.0384, 2e-4),
        ];
        let (chi2, dof) = level_scatter(&on).unwrap();
        assert!(chi2 < 1e-12 && dof == 1, "{chi2} {dof}");
        assert_eq!(scatter_scale(chi2, dof), 1.0);
        // Two at one load: the line goes through their mean, each 3.2 mm off it.
        let apart = [
            level(9316.3, 0.0254, 2e-4),
            level(9316.3, 0.0318, 2e-4),
            level(14221.3, 0.0384, 2e-4),
        ];
        let (chi2, dof) = level_scatter(&apart).unwrap();
        let want = 2.0 * (3.2e-3f64 / 2e-4).powi(2);
        assert!((chi2 - want).abs() < 1e-6 * want && dof == 1, "{chi2}");
        assert!((scatter_scale(chi2, dof) - want.sqrt()).abs() < 1e-9);
        // 0.25 mm apart: χ² 0.78, within the 95 % point of one degree of freedom (3.84).
        let near = [
            level(9316.3, 0.028475, 2e-4),
            level(9316.3, 0.028725, 2e-4),
            level(14221.3, 0.0384, 2e-4),
        ];
        let (chi2, dof) = level_scatter(&near).unwrap();
        assert!(
            chi2 < chi2_95(1) && scatter_scale(chi2, dof) == 1.0,
            "{chi2}"
        );
        assert_eq!(level_scatter(&apart[..2]), None);
        let one_load = [
            apart[0].clone(),
            apart[1].clone(),
            level(9316.3, 0.03, 2e-4),
        ];
        assert_eq!(level_scatter(&one_load), None);
    }

    /// The warning is there only where the levels widened the line, names a0 and a1, and
    /// gives the static sinkage at each load with its 95 % interval (`sum_std` already
    /// scaled): `dunes` day 2's figures.
    #[test]
    fn the_scatter_warning_gives_the_sinkage_at_each_load_where_the_levels_widened_it() {
        let mut line = LoadSinkages {
            loads: vec![9319.5, 14224.5],
            sum: vec![0.034192, 0.044107],
            sum_std: vec![0.0029422, 0.0035207],
            run_levels: vec![
                level(9319.5, 0.034517, 4e-4),
                level(9319.5, 0.034036, 4e-4),
                level(14224.5, 0.043937, 5e-4),
            ],
            level_scatter: Some((45.2, 1)),
            scale: 45.2f64.sqrt(),
            a0_ci95: (1e-7, 1.5e-5),
            a1_ci95: (5e-4, 0.159),
        };
        let w = scatter_warning(&line, ("a0", "a1")).unwrap();
        assert_eq!(w.code, WarningCode::LevelsScatter);
        assert_eq!(w.parameters, ["a0", "a1"]);
        for part in [
            "34.19 ± 5.77 mm at 9320 N",
            "44.11 ± 6.90 mm at 14224 N",
            "χ² 45.2 on 1 degree of freedom",
        ] {
            assert!(w.message.contains(part), "{part:?} not in {:?}", w.message);
        }
        line.scale = 1.0;
        assert_eq!(scatter_warning(&line, ("a0", "a1")), None);
    }

    /// The 95 % points: the table's, and beyond it the approximation against tables
    /// (20: 31.410, 50: 67.505).
    #[test]
    fn the_chi2_95_percent_points() {
        assert_eq!(chi2_95(1), 3.841);
        assert!(chi2_95(0).is_infinite());
        assert!((chi2_95(20) / 31.410 - 1.0).abs() < 2e-3, "{}", chi2_95(20));
        assert!((chi2_95(50) / 67.505 - 1.0).abs() < 2e-3, "{}", chi2_95(50));
        assert!(chi2_95(11) > chi2_95(10));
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
}
