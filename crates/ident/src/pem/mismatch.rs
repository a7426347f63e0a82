//! Whether the surface model is the course's: per richer surface model one parameter away
//! from the fitted one, how much the data ask for it (a one-sided score test, robust over
//! blocks) and how far a step towards it (Gauss–Newton, line-searched on the likelihood)
//! would move each model parameter, in its own standard errors (the "expected parameter
//! change"); the warning where the data ask for one, naming the parameters that step moves
//! beyond a standard error.
//!
//! Why: the Ljung–Box test it replaces fired on every fit, the well-specified ones
//! included (on the independent `open-surfaces` days 3–6 of 15 run × channel pairs were
//! coloured on every day; the knuckle's statistic over 20 lags, its largest run's, was
//! 338–1 068, the control's 452–486, and the `steep` days, the most biased, were among the
//! lowest, 338 and 411): with thousands of samples it rejects trivial colour, and
//! colour is not bias. What biases c0 and e0 is a surface the model cannot take (issue
//! 32), and that is what this asks, one-sided: would the likelihood rise with more of what
//! the model lacks? Where the fitted model is the course's, the data never ask for more of
//! it: the score was negative on every one of 20 generated n⁻² days (−2.7 … −9.7) and on
//! the independent control, `rough`, `corrugated` and `soft_patch` days (every estimate
//! within 3.5 %); it was 7.8–10 on the independent `steep` and `dunes` days (c0 and e0
//! 6–10 % off) and 3.5–11 on 15 of 20 generated days of steeper or longer courses, among
//! them every day whose f0, c0 or e0 interval missed the truth. The figures are in
//! BENCHMARKS.md, "A mismatch warning with meaning".
//!
//! Where the data ask for an alternative, every model parameter's interval is widened to
//! hold itself moved by the step (`widen`): the union of what the fitted model and the
//! nearest richer one say. Over 20 generated days of steeper and longer courses that took
//! c0 from 16 to 20 days inside its interval and e0 from 15 to 20; on the independent days
//! the truth inside 81 of 84 intervals, from 77.
//!
//! The alternatives, each one-sided: the steeper in-band part of the surface model (its
//! variance a fraction of the n⁻² part's, 0 at the fit) where it is not already in the
//! model, and a longer corner λ_max (in its log) where that is fixed, the steeper part's
//! variance and corner kept. Why kept: that part's level is given at λ_max, so the corner
//! moved alone took the part's in-band intensity down by e⁻³ᵗ with it, and on long bands
//! the data did not ask for that pair. On 20 generated mixed days (the steeper part in the
//! model, `examples/coverage`, `COVERAGE_MIX=1 COVERAGE_REALISTIC=1 COVERAGE_STEEP=1`) the
//! warning was missing on 3 of the 7 days with an estimate beyond 3 standard errors (a1 on
//! two days of bands to 50 and 20 m, scores then below 3; now 3.2 and 3.1); with the part
//! kept, on 1 (BENCHMARKS.md, "The longer corner with the steeper part kept").
//!
//! And, where the steeper part is on the course (not at its lower bound) with its corner
//! fixed, a shorter corner of that part (in its log, its in-band level kept): a knee in the
//! band's slope. Why: on the one mixed day left unwarned (0.2–6 m at waviness 2.85, a0 3.3
//! standard errors off) its score was 4.3 (the warning then on 7 of the 7 such days), and
//! on the independent `steep` day 1 (c0 −4.5, e0 +4.2, tau_kt −0.6 %, all three outside
//! their intervals, unwarned) 11.7, the step moving c0 +2.0, e0 −1.9, f0 −1.3 standard
//! errors, each back towards the truth; the fit with that corner estimated had found it at
//! 3.3 m with f0, c0, e0 within 0.4 % (BENCHMARKS.md, "Courses of other spectra"). Where the
//! part ended at its lower bound (every well-specified day, the open set, the sample) it
//! does not apply (BENCHMARKS.md, "A knee in the steeper part").
//!
//! And, where the RMS's growth along a run is not estimated, a rising RMS (the growth above
//! the fitted one, in its log). Why one-sided, upwards: freed on stationary courses the
//! growth ends below 1 (0.83–0.99 on the independent ones: the surface model's shape against
//! the course's, read as a falling RMS as the car speeds up), so the data there never ask
//! for a rising RMS: its score was −2.1 … −5.7 on the ten stationary independent days and
//! −3.1 … −6.2 on 20 well-specified generated ones, and 4.9 and 4.1 on the independent
//! `soft_patch` days (3 → 7 mm over 180 m), 5.1 on the generated mixed day whose RMS doubles
//! over 100 m at waviness 1.53 (a0 −5.3 %, 3.3 standard errors, that no other check saw).
//!
//! Where the fit can estimate what a check asks for (the growth, the steeper part's corner:
//! [`Alternative::freed`]) it does so ([`crate::pem::fit`]), and the check, marked
//! `estimated`, warns and widens nothing: the result is the richer model's.

use super::covariance::{self, MAX_FREE, width_warning};
use super::filter::Innov;
use super::problem::{PemProblem, SurfaceParam};
use crate::error::IdentError;
use crate::estimates::{FitResult, IntervalMethod, MismatchCheck, SurfaceModel};
use crate::lm::cost_of;
use crate::uncertainty::invert;
use faer::Mat;
use sandvib_model::{Warning, WarningCode};

/// The robust score statistic (standard normal under the fitted model) beyond which the
/// data are said to ask for an alternative: the warning, and the intervals widened. The
/// one-sided 5 % point.
///
/// Why not 3 (as first set): on 20 generated mixed days two with an estimate beyond 3
/// standard errors (a1 3.9 and 3.1, bands to 50 and 20 m) had `longer_waves` scores of 1.7
/// and 2.8, and went unwarned; where the model is the course's the scores are far below the
/// standard normal's, not near this point: at most −3.1 on 20 well-specified generated
/// days (every alternative), −2.1 on the independent `control`, `corrugated` and `rough`
/// days, −1.3 on `steep` once its corner is estimated, −3.2 on the open set (BENCHMARKS.md, "The surface the data ask for").
pub const MISMATCH_SCORE: f64 = 1.645;

/// The score beyond which the fit estimates what an alternative asks for, where it can
/// ([`Alternative::freed`], [`crate::pem::fit`]): changing the model changes every estimate,
/// so only where the data ask clearly. The independent `soft_patch` days asked for a rising
/// RMS at 4.9 and 4.1, `steep` for the knee at 11.6 and 5.4; on the generated mixed days a
/// rising RMS asked at 2.0 on one day whose RMS doubles (a0 3.8 standard errors off,
/// warned by `longer_waves`).
pub const ESTIMATE_SCORE: f64 = 3.0;

/// A parameter is put in doubt when the step towards an alternative the data ask for moves
/// it by at least this many of its standard errors.
pub const MISMATCH_SHIFT: f64 = 1.0;

/// A richer surface model, one parameter away from the fitted one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alternative {
    /// The steeper in-band part (n⁻⁴ above the band's corner), its variance a fraction of
    /// the n⁻² part's.
    Steeper,
    /// A longer corner λ_max (long undulations).
    LongerWaves,
    /// A shorter corner of the steeper part (a knee in the band's slope), its in-band level
    /// kept.
    ShorterSteepCorner,
    /// An RMS that rises along the runs (the growth per 100 m above the fitted one, in its
    /// log).
    RisingRms,
}

impl Alternative {
    pub const ALL: [Alternative; 4] = [
        Alternative::Steeper,
        Alternative::LongerWaves,
        Alternative::ShorterSteepCorner,
        Alternative::RisingRms,
    ];

    /// The stable name in `fit.json`.
    pub fn key(self) -> &'static str {
        match self {
            Alternative::Steeper => "steeper_slope",
            Alternative::LongerWaves => "longer_waves",
            Alternative::ShorterSteepCorner => "shorter_steep_corner",
            Alternative::RisingRms => "rising_rms",
        }
    }

    /// Whether the fitted model `s` lacks it (`steep_vanished`: the steeper part is at its
    /// lower bound, so its corner has no meaning).
    fn applies(self, s: &SurfaceModel, steep_vanished: bool) -> bool {
        match self {
            Alternative::Steeper => !s.steep_rms_free && s.steep_rms == 0.0,
            Alternative::LongerWaves => !s.wavelength_max_free,
            Alternative::ShorterSteepCorner => {
                s.steep_rms > 0.0 && !steep_vanished && !s.steep_wavelength_free
            }
            Alternative::RisingRms => !s.rms_growth_free,
        }
    }

    /// The surface model `s` a difference step towards it: where the checks' Jacobian
    /// column evaluates the likelihood.
    pub(super) fn probe(self, s: &SurfaceModel) -> SurfaceModel {
        self.at(s, self.h())
    }

    /// The difference step of its Jacobian column: for the steeper part 5 % of the n⁻²
    /// part's variance (small enough that the likelihood is linear in it, far above the
    /// filter's rounding), for the corners 10 % in their log.
    fn h(self) -> f64 {
        match self {
            Alternative::Steeper | Alternative::RisingRms => 0.05,
            Alternative::LongerWaves | Alternative::ShorterSteepCorner => 0.1,
        }
    }

    /// The surface model `s` moved to `t` in the alternative's coordinate.
    fn at(self, s: &SurfaceModel, t: f64) -> SurfaceModel {
        let mut a = *s;
        match self {
            Alternative::Steeper => {
                a.steep_rms = s.rms * t.max(0.0).sqrt();
                a.steep_wavelength = s.wavelength_max;
            }
            Alternative::LongerWaves => {
                a.wavelength_max = s.wavelength_max * t.exp();
                // The steeper part's level is given at the band's corner (its variance
                // `steep_rms² (λ_g/λ_max)³`), so the corner alone moved would take its
                // in-band intensity down by e^−3t: the alternative would be longer waves
                // and less of the steeper part at once, which the data on a long band do
                // not ask for. Its variance is kept, so only the n⁻² part reaches longer.
                a.steep_rms = s.steep_rms * (1.5 * t).exp();
            }
            // `steep_rms` is the part's level in the band whatever its corner, so moving the
            // corner alone keeps it.
            Alternative::ShorterSteepCorner => {
                a.steep_wavelength = s.steep_wavelength * (-t).exp();
            }
            Alternative::RisingRms => a.rms_growth = s.rms_growth * t.exp(),
        }
        a
    }

    /// The furthest the alternative goes from `s`: its surface parameter at that
    /// parameter's bound ([`SurfaceParam::bounds`]), where the filter is still defined.
    fn t_max(self, s: &SurfaceModel) -> f64 {
        match self {
            Alternative::Steeper => f64::INFINITY,
            Alternative::LongerWaves => {
                (SurfaceParam::WavelengthMax.bounds().1 / s.wavelength_max).ln()
            }
            Alternative::ShorterSteepCorner => {
                (s.steep_wavelength / SurfaceParam::SteepWavelength.bounds().0).ln()
            }
            Alternative::RisingRms => (SurfaceParam::RmsGrowth.bounds().1 / s.rms_growth).ln(),
        }
    }

    /// The surface model `s` with the alternative's parameter estimated, where the fit can
    /// estimate it from its estimate: the RMS's growth, the steeper part's corner. Not the
    /// steeper part itself (configured off, it stays off) nor the longer corner. Estimated,
    /// it went to 61–171 m on the independent `dunes` days and took a1 to its bound, c0 and
    /// e0 11–22 % off (BENCHMARKS.md, "Courses of other spectra"). Moved out to 20 m where
    /// asked (score ≥ 3), it took `dunes`' static sinkage within 5 % (day 2 +10.3 / +12.0 →
    /// +0.3 / +4.3 %) but on generated mixed days of bands to 20 m a0 +7 → +48 %, a1 −13 →
    /// −93 % (4.4 standard errors, and no check left to warn) and c0 +0.3 → −9.1 %, e0 +2.1
    /// → +6.7 % outside its interval (BENCHMARKS.md, "The longer corner where asked").
    pub fn freed(self, s: &SurfaceModel) -> Option<SurfaceModel> {
        let mut out = *s;
        match self {
            Alternative::RisingRms => out.rms_growth_free = true,
            Alternative::ShorterSteepCorner => out.steep_wavelength_free = true,
            Alternative::Steeper | Alternative::LongerWaves => return None,
        }
        Some(out)
    }

    /// The alternative of a check's `key`.
    pub fn of_key(key: &str) -> Option<Alternative> {
        Alternative::ALL.into_iter().find(|a| a.key() == key)
    }

    /// What the data would ask for, and what the user can do about it. For the longer
    /// waves no setting answers (see [`Alternative::freed`]); what does is the test day:
    /// each run's mean height under them reads as static sinkage, and runs at loads further
    /// apart split the sinkage against it (on the generated mix, the third run 500 kg
    /// heavier instead of 200 kg took a1's median error from 24.6 to 4.1 %, a0's from 7.2
    /// to 1.3 %; BENCHMARKS.md "What the data determine of a0 and a1"), as more runs over
    /// other stretches of the course average it.
    fn what(self) -> (&'static str, &'static str) {
        match self {
            Alternative::Steeper => (
                "a surface steeper than n⁻² in its band",
                "`[fit.surface] steep_rms_free = true` estimates that part",
            ),
            Alternative::LongerWaves => (
                "undulations longer than the surface model's corner",
                "the static sinkage (a0, a1) takes up their height under each run: runs at loads further apart (another sprung mass), or more runs over other stretches of the course, split it from them",
            ),
            Alternative::ShorterSteepCorner => (
                "a knee in the surface's slope inside its band (the steeper part's corner shorter)",
                "`[fit.surface] steep_wavelength_free = true` estimates that corner",
            ),
            Alternative::RisingRms => (
                "a surface whose RMS rises along the runs",
                "`[fit.surface] rms_growth_free = true` estimates its growth",
            ),
        }
    }
}

/// The fit at its estimate, as [`checks`] takes it: the innovations, the Jacobian in
/// Fisher-scoring form and its working residuals, the residuals, and the estimate in the
/// optimizer's coordinates and in physical values.
pub(super) struct AtEstimate<'a> {
    pub(super) outs: &'a [Vec<Innov>],
    pub(super) j: &'a Mat<f64>,
    pub(super) w: &'a [f64],
    pub(super) r: &'a [f64],
    pub(super) z: &'a [f64],
    pub(super) estimate: &'a [f64],
}

/// Per alternative the fitted model does not have, the score and the expected change of
/// the model parameters, `cov` the estimate's covariance in the optimizer's coordinates
/// (their standard errors; none where the information is singular, and then no checks).
/// One filter pass per alternative for the score, at most eight for the line search.
pub(super) fn checks(
    problem: &PemProblem,
    at: &AtEstimate,
    cov: Option<&Mat<f64>>,
) -> Result<Vec<MismatchCheck>, IdentError> {
    let n = at.z.len();
    let Some(cov) = cov.filter(|_| n < MAX_FREE) else {
        return Ok(Vec::new());
    };
    let surface = problem.surface_of(at.estimate);
    let n_model = problem.fit.free.len();
    let steep_vanished = problem
        .vanished(at.estimate)
        .iter()
        .any(|&i| problem.extra[i - n_model] == SurfaceParam::SteepRms);
    let which: Vec<Alternative> = Alternative::ALL
        .into_iter()
        .filter(|a| a.applies(&surface, steep_vanished))
        .collect();
    if which.is_empty() {
        return Ok(Vec::new());
    }
    let steps: Vec<(SurfaceModel, f64)> = which
        .iter()
        .map(|a| (a.at(&surface, a.h()), a.h()))
        .collect();
    let cols = problem.surface_columns(at.estimate, at.r, &steps)?;
    let mut out = Vec::new();
    for (k, &alt) in which.iter().enumerate() {
        let Some(step) = one_check(problem, at, alt, cols.col(k).iter().copied()) else {
            continue;
        };
        let (t, nll_decrease) = match step.t > 0.0 {
            true => line_search(problem, at, (alt, &surface), &step),
            false => (0.0, 0.0),
        };
        out.push(step.check(problem, at, cov, (t, nll_decrease)));
    }
    Ok(out)
}

/// The Gauss–Newton step towards an alternative: its robust score, where it goes in the
/// alternative's coordinate (`t`, 0 where the data do not ask for it) and the parameters'
/// change with it (optimizer coordinates, the whole vector).
struct Step {
    alt: Alternative,
    score: f64,
    t: f64,
    delta: Vec<f64>,
}

impl Step {
    /// The check with the step taken to `t` (`delta` scaled with it) and the negative
    /// log-likelihood `nll_decrease` lower there; `cov` the estimate's covariance in the
    /// optimizer's coordinates.
    fn check(
        &self,
        problem: &PemProblem,
        at: &AtEstimate,
        cov: &Mat<f64>,
        (t, nll_decrease): (f64, f64),
    ) -> MismatchCheck {
        let scale = if self.t > 0.0 { t / self.t } else { 0.0 };
        let n_model = problem.fit.free.len();
        let d: Vec<f64> = (0..n_model).map(|i| scale * self.delta[i]).collect();
        MismatchCheck {
            alternative: self.alt.key(),
            score: self.score,
            nll_decrease,
            step: t,
            change: (0..n_model)
                .map(|i| match problem.log[i] {
                    true => at.estimate[i] * d[i].exp_m1(),
                    false => d[i],
                })
                .collect(),
            change_std: (0..n_model).map(|i| d[i] / cov[(i, i)].sqrt()).collect(),
            estimated: false,
        }
    }
}

/// How far along the Gauss–Newton step the likelihood keeps falling: the step doubled up
/// to 16 times its length (each one filter pass) while the negative log-likelihood falls,
/// or, where the step itself does not lower it, halved down to an eighth until it does;
/// never beyond the alternative's bound ([`Alternative::t_max`]), and a point where the
/// filter fails ends the search as one where the likelihood rises. The step and how much
/// lower the likelihood is there.
///
/// Why the bound and the failure: on a generated course from the filter's own surface
/// model the steeper part ended at its 0.1 m bound and the knee's step asked for a corner
/// of 44 nm, where the filter's state is not finite at once; the fit failed there, in a
/// check, with its estimate in hand.
///
/// Why: the likelihood is far from quadratic in the steeper part's variance (steepest at
/// none of it), so the step from there falls short. On the independent `steep` days it
/// moved c0 by 1.2–1.5 of its standard errors, where the fit with the part estimated moved
/// it by 13.7 % (about 7).
fn line_search(
    problem: &PemProblem,
    at: &AtEstimate,
    (alt, surface): (Alternative, &SurfaceModel),
    step: &Step,
) -> (f64, f64) {
    let (lower, upper) = (
        problem.to_opt(&problem.lower),
        problem.to_opt(&problem.upper),
    );
    let nll_at = |t: f64| -> Result<f64, IdentError> {
        let s = t / step.t;
        let z: Vec<f64> = (0..at.z.len())
            .map(|i| (at.z[i] + s * step.delta[i]).clamp(lower[i], upper[i]))
            .collect();
        let values = problem.from_opt(&z);
        let surface = alt.at(&problem.surface_of(&values), t);
        let outs = problem.innovations_on(&values, None, &surface)?;
        Ok(cost_of(&problem.residuals_of(&outs, &values)))
    };
    let base = cost_of(at.r);
    let t_max = alt.t_max(surface);
    let (mut best, mut best_nll) = (0.0, base);
    if t_max <= 0.0 {
        return (best, 0.0);
    }
    // Longer while it falls; where the step itself rises, shorter until it falls.
    for factor in [2.0, 0.5] {
        let mut t = if factor > 1.0 { step.t } else { 0.5 * step.t }.min(t_max);
        for _ in 0..if factor > 1.0 { 5 } else { 3 } {
            let nll = nll_at(t).unwrap_or(f64::INFINITY);
            if nll.is_nan() || nll >= best_nll {
                break;
            }
            (best, best_nll) = (t, nll);
            if t >= t_max {
                break;
            }
            t = (t * factor).min(t_max);
        }
        if best > 0.0 {
            break;
        }
    }
    (best, base - best_nll)
}

/// The Gauss–Newton step towards `alt`, `col` its Jacobian column; none where the
/// augmented information is singular.
fn one_check(
    problem: &PemProblem,
    at: &AtEstimate,
    alt: Alternative,
    col: impl Iterator<Item = f64>,
) -> Option<Step> {
    let n = at.z.len();
    let col: Vec<f64> = col.collect();
    let ja = Mat::from_fn(at.j.nrows(), n + 1, |r, c| {
        if c < n { at.j[(r, c)] } else { col[r] }
    });
    let (mut info, mut bmat, blocks) =
        covariance::information(problem, at.outs, (&ja, at.w), at.estimate);
    // The gradient of the negative log-likelihood, the alternative's last.
    let mut grad: Vec<f64> = (0..=n)
        .map(|c| (0..ja.nrows()).map(|r| ja[(r, c)] * at.w[r]).sum())
        .collect();
    // A parameter on a bound stays there: the step could only push it further.
    let (lower, upper) = (
        problem.to_opt(&problem.lower),
        problem.to_opt(&problem.upper),
    );
    for i in (0..n).filter(|&i| at.z[i] <= lower[i] || at.z[i] >= upper[i]) {
        for c in 0..=n {
            info[(i, c)] = 0.0;
            info[(c, i)] = 0.0;
            bmat[(i, c)] = 0.0;
            bmat[(c, i)] = 0.0;
        }
        info[(i, i)] = 1.0;
        grad[i] = 0.0;
    }
    let ii = invert(&info)?;
    // The efficient score `g − I_sθ I_θθ⁻¹ g_θ` is `a·grad` with `a` the alternative's row
    // of the inverse over its diagonal; its variance is `aᵀ B a` over the blocks, less its
    // mean's part. Why centred: the raw sum of squares holds `e²/K` itself, so the
    // statistic could never pass √K (K = 40 one-second blocks on an open-surfaces day: every
    // day's score was 2.4–6, the control's as the `dunes`'). Where rounding leaves no
    // variance, the information's.
    let a: Vec<f64> = (0..=n).map(|c| ii[(n, c)] / ii[(n, n)]).collect();
    let e: f64 = a.iter().zip(&grad).map(|(a, g)| a * g).sum();
    let raw: f64 = (0..=n)
        .flat_map(|p| (0..=n).map(move |q| (p, q)))
        .map(|(p, q)| a[p] * bmat[(p, q)] * a[q])
        .sum();
    let k = blocks.max(2) as f64;
    let centred = (raw - e * e / k) * k / (k - 1.0);
    let var = if centred > 0.0 {
        centred
    } else {
        1.0 / ii[(n, n)]
    };
    let score = -e / var.sqrt();
    // Only the alternative's positive side is one: a variance cannot be negative, and a
    // shorter corner is not what biases the estimate. On generated n⁻² days of 0.4–6 m
    // (the band the model was chosen on, every estimate within 2.5 standard errors) the data
    // asked for a shorter corner on every day (score 7.5–9.7: the band's sharp end against
    // the model's smooth corner), which would have moved a parameter by 0.8–1.8 of them.
    let wanted = e < 0.0;
    Some(Step {
        alt,
        score,
        t: if wanted { -ii[(n, n)] * e } else { 0.0 },
        delta: (0..n)
            .map(|i| if wanted { -ii[(i, n)] * e } else { 0.0 })
            .collect(),
    })
}

/// The warning for an alternative the data ask for (score beyond [`MISMATCH_SCORE`]),
/// naming the model parameters the step towards it moves by [`MISMATCH_SHIFT`] standard
/// errors or more (`names` the model parameters'). Where it moves none that far the
/// warning still stands, and says so: the step is local.
///
/// Why the score alone decides: on the independent `dunes` days the data asked for both
/// alternatives (score 8.5–10, the negative log-likelihood 620–2 500 lower a step away),
/// and c0 was 9–10 % off (outside its interval on day 2), yet the step moved no parameter
/// by half a standard error; the fit with the steeper part estimated moved c0 to −1.7 %.
/// And the score alone is silent where the model is the course's: negative on every one of
/// 20 generated n⁻² days and on the independent control, `rough`, `corrugated` and
/// `soft_patch` days (every estimate there within 3.5 %).
pub(super) fn warning(c: &MismatchCheck, names: &[&str], estimate: &[f64]) -> Option<Warning> {
    if c.score < MISMATCH_SCORE || c.estimated {
        return None;
    }
    let alt = Alternative::of_key(c.alternative)?;
    let doubt: Vec<usize> = (0..names.len())
        .filter(|&i| c.change_std[i].abs() >= MISMATCH_SHIFT)
        .collect();
    let moves = |which: &[usize]| -> Vec<String> {
        which
            .iter()
            .map(|&i| {
                format!(
                    "{} by {:+.1} % ({:+.1} standard errors)",
                    names[i],
                    100.0 * c.change[i] / estimate[i],
                    c.change_std[i]
                )
            })
            .collect()
    };
    let doubt_text = if doubt.is_empty() {
        let largest = (0..names.len())
            .max_by(|&a, &b| c.change_std[a].abs().total_cmp(&c.change_std[b].abs()));
        format!(
            "a step towards it moves no parameter by {MISMATCH_SHIFT} standard error or more (the most {}), but the step is local: a fit with it can move the estimates further",
            largest.map_or_else(|| "none".to_string(), |i| moves(&[i]).join(""))
        )
    } else {
        format!(
            "a step towards it would move {}: their intervals may not hold the truth",
            moves(&doubt).join(", ")
        )
    };
    let (what, advice) = alt.what();
    Some(
        Warning::new(
            WarningCode::SurfaceMismatch,
            format!(
                "the surface model may not be the course's: the data ask for {what} (score {:.1}; the negative log-likelihood {:.0} lower a step towards it); {doubt_text}; {advice}",
                c.score, c.nll_decrease,
            ),
        )
        .parameters(doubt.iter().map(|&i| names[i])),
    )
}

/// What the fit estimated because the data asked for it (a check marked `estimated`), for
/// the user: what they asked for, the score, and the value the fit gave it in `s`, the
/// fitted surface model. None for a check that was not estimated.
pub fn estimated_note(c: &MismatchCheck, s: &SurfaceModel) -> Option<String> {
    let alt = Alternative::of_key(c.alternative).filter(|_| c.estimated)?;
    let value = match alt {
        Alternative::RisingRms => format!("the RMS's growth {:.3} per 100 m", s.rms_growth),
        Alternative::ShorterSteepCorner => {
            format!("the steeper part's corner {:.2} m", s.steep_wavelength)
        }
        Alternative::Steeper | Alternative::LongerWaves => return None,
    };
    Some(format!(
        "the data ask for {} (`{}`, score {:.1}), so the fit estimated it: {value}",
        alt.what().0,
        c.alternative,
        c.score
    ))
}

/// [`estimated_note`] of every check of `res` the fit estimated.
pub fn estimated_notes(res: &FitResult) -> Vec<String> {
    res.pem.as_ref().map_or_else(Vec::new, |p| {
        (p.mismatch.iter())
            .filter_map(|c| estimated_note(c, &p.model))
            .collect()
    })
}

/// Widens each model parameter's interval to hold the same interval moved by the step
/// towards every alternative the data ask for (score beyond [`MISMATCH_SCORE`]): the
/// union of what the fitted model and the nearest richer one say (`log` per parameter:
/// estimated in its log, so moved by the factor). The width warnings are made again.
///
/// Why: the step is the likelihood's own estimate of where the parameters go under the
/// richer model; an interval that holds only the fitted model's claims more than the data
/// say where they ask for the other. On the independent `steep` days c0 and e0 were 6–9 %
/// off with their intervals ±3–6 %, the step moving c0 5–6.5 % back.
pub(super) fn widen(res: &mut FitResult, log: &[bool]) {
    let Some(checks) = res.pem.as_ref().map(|p| p.mismatch.clone()) else {
        return;
    };
    for c in checks
        .iter()
        .filter(|c| c.score >= MISMATCH_SCORE && !c.estimated)
    {
        for i in 0..res.estimate.len() {
            let x = res.estimate[i];
            let (l, h) = res.ci95[i];
            let moved = match log[i] {
                true => {
                    let f = (x + c.change[i]) / x;
                    (l * f, h * f)
                }
                false => (l + c.change[i], h + c.change[i]),
            };
            let widened = (l.min(moved.0), h.max(moved.1));
            if widened == (l, h) {
                continue;
            }
            res.ci95[i] = widened;
            res.interval[i] = IntervalMethod::SurfaceMismatch;
            let name = res.names[i];
            res.warnings.retain(|w| {
                !(w.code == WarningCode::WideInterval
                    && w.parameters.first().is_some_and(|p| p == name))
            });
            res.warnings.extend(width_warning(name, x, widened));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(score: f64, change_std: [f64; 3]) -> MismatchCheck {
        MismatchCheck {
            alternative: Alternative::Steeper.key(),
            score,
            nll_decrease: 120.0,
            step: 1.5,
            change: change_std.iter().map(|c| 0.01 * c).collect(),
            change_std: change_std.to_vec(),
            estimated: false,
        }
    }

    /// A score below [`MISMATCH_SCORE`] says nothing however far the step goes; beyond it
    /// the warning names exactly the parameters moved by [`MISMATCH_SHIFT`] standard errors
    /// or more, and none where the step moves none that far.
    #[test]
    fn warns_only_where_the_data_ask_and_the_step_moves_a_parameter() {
        let names = ["f0", "c0", "e0"];
        let estimate = [4.5e5, 0.03, 4.5];
        // (score, change in standard errors, the parameters named; none: no warning)
        type Case<'a> = (f64, [f64; 3], Option<&'a [&'a str]>);
        let cases: [Case; 5] = [
            (1.6, [0.2, -2.4, 2.2], None),
            (8.0, [0.2, -0.9, 0.99], Some(&[])),
            (8.0, [0.2, -2.4, 2.2], Some(&["c0", "e0"])),
            (MISMATCH_SCORE, [-1.0, 0.0, 0.0], Some(&["f0"])),
            (-8.0, [5.0, 5.0, 5.0], None),
        ];
        for (score, change_std, named) in cases {
            let w = warning(&check(score, change_std), &names, &estimate);
            match named {
                None => assert!(w.is_none(), "score {score}, {change_std:?}: {w:?}"),
                Some(named) => {
                    let w = w.unwrap_or_else(|| panic!("score {score}, {change_std:?}: none"));
                    assert_eq!(w.code, WarningCode::SurfaceMismatch);
                    assert_eq!(
                        w.parameters,
                        named.iter().map(|n| n.to_string()).collect::<Vec<_>>()
                    );
                    for n in named {
                        assert!(w.message.contains(n), "{}", w.message);
                    }
                }
            }
        }
        // A check the fit then estimated is answered: the result is the richer model's, and
        // what it estimated is said instead.
        let answered = MismatchCheck {
            alternative: Alternative::RisingRms.key(),
            estimated: true,
            ..check(8.0, [0.2, -2.4, 2.2])
        };
        assert!(warning(&answered, &names, &estimate).is_none());
        let s = SurfaceModel {
            rms_growth: 1.31,
            rms_growth_free: true,
            ..SurfaceModel::n2_for_tests(0.4)
        };
        let note = estimated_note(&answered, &s).expect("a note for an estimated check");
        assert!(
            note.contains("rising_rms") && note.contains("1.310"),
            "{note}"
        );
        let not_estimated = MismatchCheck {
            estimated: false,
            ..answered
        };
        assert_eq!(estimated_note(&not_estimated, &s), None);
    }

    /// The alternatives move the surface model in their own coordinate and apply only
    /// where the fitted model lacks them.
    #[test]
    fn alternatives_apply_where_the_model_lacks_them() {
        let s = SurfaceModel::n2_for_tests(0.4);
        assert!(
            Alternative::Steeper.applies(&s, false) && Alternative::LongerWaves.applies(&s, false)
        );
        assert!(!Alternative::ShorterSteepCorner.applies(&s, false));
        let steeper = Alternative::Steeper.at(&s, 0.25);
        assert!((steeper.steep_rms - 0.5 * s.rms).abs() < 1e-15);
        assert_eq!(steeper.steep_wavelength, s.wavelength_max);
        assert!(!Alternative::Steeper.applies(&steeper, false));
        // The steeper part's corner shorter, its level kept; not where the part vanished.
        assert!(Alternative::ShorterSteepCorner.applies(&steeper, false));
        assert!(!Alternative::ShorterSteepCorner.applies(&steeper, true));
        let knee = Alternative::ShorterSteepCorner.at(&steeper, 0.5);
        assert!((knee.steep_wavelength / steeper.steep_wavelength - (-0.5f64).exp()).abs() < 1e-12);
        assert_eq!(
            (knee.steep_rms, knee.rms, knee.wavelength_max),
            (steeper.steep_rms, steeper.rms, steeper.wavelength_max)
        );
        let longer = Alternative::LongerWaves.at(&s, 1.0);
        assert!((longer.wavelength_max / s.wavelength_max - 1f64.exp()).abs() < 1e-12);
        // With the steeper part in the model, a longer corner leaves that part as it was.
        let with_steep = SurfaceModel {
            steep_rms: 0.002,
            steep_rms_free: true,
            ..s
        };
        let longer = Alternative::LongerWaves.at(&with_steep, 0.7);
        let kept = longer.steep_variance() / with_steep.steep_variance() - 1.0;
        assert!(
            kept.abs() < 1e-12,
            "the steeper part's variance moved by {kept}"
        );
        assert_eq!(longer.steep_wavelength, with_steep.steep_wavelength);
        // A rising RMS: the growth's factor, every other surface parameter as it was.
        assert!(Alternative::RisingRms.applies(&s, false));
        let rising = Alternative::RisingRms.at(&s, 0.3);
        assert!((rising.rms_growth - 0.3f64.exp()).abs() < 1e-12);
        assert_eq!(
            SurfaceModel {
                rms_growth: s.rms_growth,
                ..rising
            },
            s
        );
        let free = SurfaceModel {
            wavelength_max_free: true,
            steep_rms: 0.002,
            steep_rms_free: true,
            steep_wavelength_free: true,
            rms_growth_free: true,
            ..s
        };
        assert!(Alternative::ALL.iter().all(|a| !a.applies(&free, false)));
    }

    /// What a fit estimates where the data ask: the growth and the steeper part's corner,
    /// each alone, and neither the steeper part nor the longer corner; an alternative so
    /// freed no longer applies.
    #[test]
    fn the_fit_estimates_the_growth_and_the_knee_where_asked() {
        let s = SurfaceModel {
            steep_rms: 0.002,
            steep_rms_free: true,
            ..SurfaceModel::n2_for_tests(0.4)
        };
        let grown = Alternative::RisingRms
            .freed(&s)
            .expect("the growth is estimable");
        assert_eq!(
            grown,
            SurfaceModel {
                rms_growth_free: true,
                ..s
            }
        );
        assert!(!Alternative::RisingRms.applies(&grown, false));
        let knee = Alternative::ShorterSteepCorner
            .freed(&s)
            .expect("the corner is estimable");
        assert_eq!(
            knee,
            SurfaceModel {
                steep_wavelength_free: true,
                ..s
            }
        );
        assert!(!Alternative::ShorterSteepCorner.applies(&knee, false));
        assert_eq!(Alternative::Steeper.freed(&s), None);
        assert_eq!(Alternative::LongerWaves.freed(&s), None);
        for a in Alternative::ALL {
            assert_eq!(Alternative::of_key(a.key()), Some(a));
        }
        assert_eq!(Alternative::of_key("flatter"), None);
    }

    /// The line search goes no further than the alternative's surface parameter's bound.
    #[test]
    fn an_alternative_ends_at_its_bound() {
        let s = SurfaceModel {
            steep_rms: 0.002,
            ..SurfaceModel::n2_for_tests(0.4)
        };
        let knee = Alternative::ShorterSteepCorner;
        let at_bound = knee.at(&s, knee.t_max(&s)).steep_wavelength;
        assert!((at_bound - SurfaceParam::SteepWavelength.bounds().0).abs() < 1e-12);
        let longer = Alternative::LongerWaves;
        let at_bound = longer.at(&s, longer.t_max(&s)).wavelength_max;
        assert!((at_bound - SurfaceParam::WavelengthMax.bounds().1).abs() < 1e-9);
        assert_eq!(Alternative::Steeper.t_max(&s), f64::INFINITY);
        let rising = Alternative::RisingRms;
        let at_bound = rising.at(&s, rising.t_max(&s)).rms_growth;
        assert!((at_bound - SurfaceParam::RmsGrowth.bounds().1).abs() < 1e-9);
    }
}
