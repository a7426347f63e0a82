//! What the likelihood says about the estimate: the sandwich covariance `I⁻¹ B I⁻¹` (the
//! Fisher information of the Jacobian's rows, the score's covariance over blocks of
//! `block` seconds), the innovations' whiteness per run and channel (Ljung–Box), and the
//! warnings: at a bound, an interval too wide, innovations not white.

use super::filter::Innov;
use super::prepare::CHANNELS;
use super::problem::PemProblem;
use super::vehicle::{Propagation, propagate};
use crate::estimates::InnovationStats;
use crate::uncertainty::{Uncertainty, invert};
use faer::Mat;
use sandvib_model::warning::CORRELATION_LIMIT;
use sandvib_model::{Warning, WarningCode};

/// The most free parameters (model and surface) the fit takes: the score of one
/// innovation is a fixed-size array.
pub(super) const MAX_FREE: usize = 32;

/// An interval is "wide" beyond ±this fraction of its estimate.
pub const WIDE_FRACTION: f64 = 0.5;

/// Innovations are not white below this Ljung–Box p-value.
pub const WHITENESS_P: f64 = 0.01;

/// Lags of the Ljung–Box statistic, and the fewest innovations a channel needs for it.
const LAGS: usize = 20;
const MIN_INNOVATIONS: usize = 30;

/// What the likelihood says about the uncertainty at the estimate ([`intervals`]).
pub(super) struct Intervals {
    /// The sandwich with the held vehicle values' tolerance added, and the Fisher one.
    pub(super) unc: Uncertainty,
    pub(super) fisher: Uncertainty,
    /// A warning when the information is singular.
    pub(super) singular: Option<Warning>,
    /// The sandwich alone (optimizer coordinates), the inverse information it is made
    /// with, and what the held vehicle values add.
    pub(super) sandwich: Option<Mat<f64>>,
    pub(super) inverse_information: Option<Mat<f64>>,
    pub(super) held: Option<Propagation>,
    /// What the intervals are made of: the sandwich plus the held values' part.
    pub(super) covariance: Option<Mat<f64>>,
}

/// The estimate's uncertainty from the likelihood at `z` (optimizer coordinates), `j` the
/// Jacobian in Fisher-scoring form and `w` its working residuals, `jh` the held vehicle
/// values' columns: the sandwich (never narrower than the information alone says) plus
/// the held values' `S σ² Sᵀ`, and the Fisher one, and a warning when the information is
/// singular. The estimated vehicle values' prior rows count as information and, their
/// precision known, as the score's covariance too (so a value the data do not know keeps
/// its tolerance as its interval).
pub(super) fn intervals(
    problem: &PemProblem,
    outs: &[Vec<Innov>],
    (j, w): (&Mat<f64>, &[f64]),
    (z, estimate): (&[f64], &[f64]),
    jh: Option<&Mat<f64>>,
) -> Intervals {
    let n = z.len();
    let (info, bmat, _) = information(problem, outs, (j, w), estimate);
    let Some(ii) = invert(&info) else {
        return Intervals {
            unc: Uncertainty::unknown(n),
            fisher: Uncertainty::unknown(n),
            singular: Some(Warning::new(
                WarningCode::NotDetermined,
                "the Fisher information is singular: the data cannot identify every free parameter",
            )),
            sandwich: None,
            inverse_information: None,
            held: None,
            covariance: None,
        };
    };
    let sw = &ii * &bmat * &ii;
    // Never narrower than the likelihood's own information says.
    let sandwich = Mat::from_fn(n, n, |a, b| {
        if a == b {
            sw[(a, a)].max(ii[(a, a)])
        } else {
            sw[(a, b)]
        }
    });
    let held = jh.map(|jh| propagate(&problem.held, &ii, j, jh));
    let cov = match &held {
        Some(p) => &sandwich + &p.covariance(&problem.held),
        None => sandwich.clone(),
    };
    Intervals {
        unc: Uncertainty::from_cov(z, estimate, &problem.log, &cov),
        fisher: Uncertainty::from_cov(z, estimate, &problem.log, &ii),
        singular: None,
        sandwich: Some(sandwich),
        inverse_information: Some(ii),
        held,
        covariance: Some(cov),
    }
}

/// The Fisher information of `j`'s columns and the score's covariance over blocks
/// ([`information_and_score`]), with the estimated vehicle values' prior rows and a
/// vanished surface part held ([`intervals`]), and the number of blocks.
pub(super) fn information(
    problem: &PemProblem,
    outs: &[Vec<Innov>],
    (j, w): (&Mat<f64>, &[f64]),
    estimate: &[f64],
) -> (Mat<f64>, Mat<f64>, usize) {
    let n = j.ncols();
    let (mut info, mut bmat, blocks) = information_and_score(outs, j, w, n, problem.pem.block);
    for k in problem.prior_rows(j.nrows()) {
        for a in 0..n {
            for b in 0..n {
                let x = j[(k, a)] * j[(k, b)];
                info[(a, b)] += x;
                bmat[(a, b)] += x;
            }
        }
    }
    // A vanished surface part's parameters are held at the estimate: no information to
    // or from the others, a unit variance in the optimizer's (log) coordinates of their own.
    for v in problem.vanished(estimate) {
        for a in 0..n {
            info[(v, a)] = 0.0;
            info[(a, v)] = 0.0;
            bmat[(v, a)] = 0.0;
            bmat[(a, v)] = 0.0;
        }
        info[(v, v)] = 1.0;
    }
    (info, bmat, blocks)
}

/// The Fisher information `JᵀJ` of the Jacobian's rows `∂e/√S` and `∂(ln S)/√2`, and the
/// robust middle `B`: the score of `½(e²/S + ln S)`, `Jᵀw` row pair by row pair, summed over
/// blocks of `block` seconds within each run, its outer products summed; and how many
/// blocks there were.
fn information_and_score(
    outs: &[Vec<Innov>],
    j: &Mat<f64>,
    w: &[f64],
    n: usize,
    block_s: f64,
) -> (Mat<f64>, Mat<f64>, usize) {
    let mut info = Mat::<f64>::zeros(n, n);
    let mut bmat = Mat::<f64>::zeros(n, n);
    let add_outer = |m: &mut Mat<f64>, g: &[f64; MAX_FREE]| {
        for c in 0..n {
            for d in 0..n {
                m[(c, d)] += g[c] * g[d];
            }
        }
    };
    let (mut offset, mut blocks) = (0, 0);
    for innov in outs {
        let len = innov.len();
        let mut block = [0.0; MAX_FREE];
        let mut block_start = f64::NEG_INFINITY;
        for (k, inn) in innov.iter().enumerate() {
            if inn.t >= block_start + block_s {
                add_outer(&mut bmat, &block);
                block = [0.0; MAX_FREE];
                block_start = inn.t;
                blocks += 1;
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
    (info, bmat, blocks)
}

/// Per run and channel in the likelihood (with at least [`MIN_INNOVATIONS`]), the
/// normalized innovations' statistics.
pub(super) fn innovation_stats(problem: &PemProblem, outs: &[Vec<Innov>]) -> Vec<InnovationStats> {
    let mut innovations = Vec::new();
    for (run, innov) in problem.runs.iter().zip(outs) {
        for (ci, ch) in CHANNELS.iter().enumerate() {
            if run.r[ci].is_nan() {
                continue;
            }
            let (t, e): (Vec<f64>, Vec<f64>) = innov
                .iter()
                .filter(|i| i.ch as usize == ci)
                .map(|i| (i.t, i.e / i.s.sqrt()))
                .unzip();
            if e.len() < MIN_INNOVATIONS {
                continue;
            }
            let (mean, std, lag1, q) = whiteness(&e, LAGS);
            innovations.push(InnovationStats {
                run: run.name.clone(),
                channel: ch.to_string(),
                noise: run.r[ci].sqrt(),
                noise_estimated: run.estimated[ci],
                mean,
                std,
                lag1,
                ljung_box: q,
                lags: LAGS,
                p_value: chi2_sf(q, LAGS),
                t,
                normalized: e,
            });
        }
    }
    innovations
}

/// A warning per parameter that ended on one of its bounds (`z` in the solver's
/// coordinates), naming the parameters correlated with it beyond [`CORRELATION_LIMIT`].
///
/// Why: there the likelihood would move it further, so the estimate is the bound's, not
/// the data's, and the intervals, from the curvature at that point, are conditional on it.
/// Measured on generated days with all three runs at one load (`examples/coverage`,
/// `COVERAGE_OTHER_LOAD=vehicles/ev-csuv.toml`, 10 days): a1 at its lower bound every day,
/// a0 +50 % with the truth outside its interval every day, e0 +4.8 % likewise; with a0 and a1
/// held at the truth the negative log-likelihood is 51–56 higher, so no interval from this
/// likelihood would hold the truth there: the fit must say that it does not know.
pub(super) fn at_bounds(
    problem: &PemProblem,
    z: &[f64],
    names: &[&str],
    correlation: &[Vec<f64>],
) -> Vec<Warning> {
    let (lower, upper) = (
        problem.to_opt(&problem.lower),
        problem.to_opt(&problem.upper),
    );
    let vanished = problem.vanished(&problem.from_opt(z));
    (0..z.len())
        .filter(|i| !vanished.contains(i))
        .filter_map(|i| {
            let (side, bound) = if z[i] <= lower[i] {
                ("lower", problem.lower[i])
            } else if z[i] >= upper[i] {
                ("upper", problem.upper[i])
            } else {
                return None;
            };
            let linked: Vec<&str> = (0..z.len())
                .filter(|&j| j != i && correlation[i][j].abs() > CORRELATION_LIMIT)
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
            Some(
                Warning::new(
                    WarningCode::AtBound,
                    format!(
                        "{}: ended at its {side} bound {bound:.4e}: the likelihood would move it further, so the estimate is the bound's, not the data's{others}",
                        names[i]
                    ),
                )
                .parameters(std::iter::once(names[i]).chain(linked.iter().copied())),
            )
        })
        .collect()
}

/// Upper tail of the χ² distribution with `k` degrees of freedom at `x` (Wilson–Hilferty
/// normal approximation, accurate to a few per cent of p for k ≥ 10, which is enough to
/// decide at 1 %).
fn chi2_sf(x: f64, k: usize) -> f64 {
    let k = k as f64;
    let z = ((x / k).cbrt() - (1.0 - 2.0 / (9.0 * k))) / (2.0 / (9.0 * k)).sqrt();
    0.5 * crate::uncertainty::erfc(z / std::f64::consts::SQRT_2)
}

/// Mean, standard deviation, lag-1 autocorrelation and the Ljung–Box statistic over `lags`.
fn whiteness(x: &[f64], lags: usize) -> (f64, f64, f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let std = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    let acf = crate::replay::autocorrelation(x, lags);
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

/// The warning for an interval wider than ±[`WIDE_FRACTION`] of its estimate, if it is.
pub(super) fn width_warning(name: &str, x: f64, (l, h): (f64, f64)) -> Option<Warning> {
    let wide = h > x * (1.0 + WIDE_FRACTION) || l < x * (1.0 - WIDE_FRACTION);
    (wide || !(l.is_finite() && h.is_finite())).then(|| {
        Warning::new(WarningCode::WideInterval, format!(
            "{name}: the 95 % interval [{l:.4e}, {h:.4e}] is wider than ±50 % of the estimate {x:.4e}: the data hardly determine it"
        ))
        .parameters([name])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The χ² tail at the 1 % point of 20 degrees of freedom (37.566, tables).
    #[test]
    fn chi2_tail_at_the_one_percent_point() {
        let p = chi2_sf(37.566, 20);
        assert!((p - 0.01).abs() < 0.0005, "{p}");
        assert!((chi2_sf(19.337, 20) - 0.5).abs() < 0.01);
    }
}
