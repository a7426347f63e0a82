//! Standard errors, 95 % intervals and correlations from a covariance in the optimizer's
//! coordinates (the logarithm of a positive parameter), and the correlation warnings, which
//! both estimators share.

use faer::Mat;
use sandvib_model::warning::CORRELATION_LIMIT;
use sandvib_model::{Warning, WarningCode};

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
    /// beyond [`CORRELATION_LIMIT`], then the one `too_wide` gives for its interval, if any.
    pub(crate) fn warnings(
        &self,
        names: &[&str],
        too_wide: impl Fn(usize, (f64, f64)) -> Option<Warning>,
    ) -> Vec<Warning> {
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
                if c.abs() > CORRELATION_LIMIT {
                    let (na, nb) = (names[a], names[b]);
                    let what = match self.determined_combination(a, b) {
                        Some((combination, half, ha, hb)) => format!(
                            "the data determine {combination} (±{half:.2} %, 95 %) better than either (±{ha:.2} %, ±{hb:.2} %)"
                        ),
                        None => "the data hardly separate them".to_string(),
                    };
                    warnings.push(
                        Warning::new(
                            WarningCode::Correlated,
                            format!(
                                "{na} and {nb} are correlated ({c:.3}): {what}, and their intervals hold only as far as the model is right along that direction"
                            ),
                        )
                        .parameters([na, nb]),
                    );
                }
            }
            warnings.extend(too_wide(a, self.ci95[a]));
        }
        warnings
    }
}

pub(crate) fn invert(a: &Mat<f64>) -> Option<Mat<f64>> {
    use faer::linalg::solvers::Solve;
    let n = a.nrows();
    let llt = a.llt(faer::Side::Lower).ok()?;
    Some(llt.solve(Mat::<f64>::identity(n, n)))
}

/// Complementary error function (Numerical Recipes' erfcc, |rel. error| < 1.2e-7).
pub(crate) fn erfc(x: f64) -> f64 {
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

/// The standard normal's upper quantile: `z` with `P(Z > z) = p` (bisection on [`erfc`],
/// to 1e-9 in `z`), for `p` in (0, 0.5].
pub(crate) fn normal_upper_quantile(p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0_f64, 40.0_f64);
    while hi - lo > 1e-9 {
        let mid = 0.5 * (lo + hi);
        if 0.5 * erfc(mid / std::f64::consts::SQRT_2) > p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_normal_quantiles_are_the_tables() {
        // 1.959964 at 2.5 %, 2.575829 at 0.5 %, 3.290527 at 0.05 % (any table).
        for (p, z) in [(0.025, 1.959964), (0.005, 2.575829), (0.0005, 3.290527)] {
            let q = super::normal_upper_quantile(p);
            assert!((q - z).abs() < 1e-5, "{p}: {q} against {z}");
        }
    }

    use super::Uncertainty;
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
            w[0].message.starts_with("f0 and c0 are correlated (-0.993): the data determine their product (±0.22 %, 95 %) better than either (±1.90 %, ±1.92 %)"),
            "{w:?}"
        );
        // Positive: the ratio.
        assert!(
            warn(0.0096, 0.0097, 0.993)[0]
                .message
                .contains("their ratio (±0.22 %")
        );
        // One of them beyond ±50 %: not separated.
        assert!(
            warn(0.0096, 0.3, -0.99)[0]
                .message
                .contains("the data hardly separate them")
        );
        assert!(warn(0.0096, 0.0097, -0.9).is_empty());
    }
}
