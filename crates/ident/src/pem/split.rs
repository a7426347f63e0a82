//! The static sinkage `a0 F_z + a1` and its split between a0 and a1: at one load (or loads
//! too close) the data determine the sum but not the split (`StaticSplit`); at loads apart,
//! a0's and a1's intervals hold the line through the loads' sinkages (`LoadLine`).

use super::covariance::width_warning;
use super::prepare::PemSettings;
use super::refit::{Ends, Refits, refit_at_ends};
use super::vehicle::VehicleSplit;
use crate::error::IdentError;
use crate::estimates::{FitResult, IntervalMethod, LoadSinkages, StaticSinkage};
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
    /// static loads (to 1e-9); `None` otherwise.
    pub(super) fn of(runs: &[FitRun], fit: &FitSettings, res: &FitResult) -> Option<LoadLine> {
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
            sd: (sd0, sd1),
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
