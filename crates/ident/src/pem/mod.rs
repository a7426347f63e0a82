//! Maximum likelihood by the prediction-error method with a continuous–discrete extended
//! Kalman filter (SPEC §6, §6.1): the default estimator of `fit` and `run`.
//!
//! Why: the measured vibration is driven by the sand surface, which nobody measures. An
//! output-error fit ([`crate::output_error`]) calls everything the surface does a residual
//! (on an in-band surface that biased e0 by −69 %); here, as CTSM-R does for grey-box
//! models, the surface is a state the filter tracks, and the parameters maximize the
//! likelihood of the innovations `Σ ln S_k + e_k²/S_k`.
//!
//! The surface model: an Ornstein–Uhlenbeck height in distance (corner λ_max, RMS σ_h) plus
//! a steeper part `g₂` (a second-order process at its own corner λ_g, level σ_s), through a
//! fourth-order Butterworth low-pass at λ_c (two sections, ζ = 0.924, 0.383), less its slow
//! part (a first-order high-pass at λ_max): a spectrum `A n⁻² + B n⁻⁴` over the band (any
//! local slope between 2 and 4, a knee where λ_g is short), rising below 1/λ_max, falling as
//! n⁻¹⁰ above 1/λ_c. In time, with `dx = V dt`:
//!
//! ```text
//! ḣ₁ = −α V h₁ + σ_h √(2αV) w(t)               α = 2π/λ_max
//! ġ₁ = −α_g V g₁ + σ_g √(4α_g V) w_g(t)         α_g = 2π/λ_g, σ_g² = σ_s² (λ_g/λ_max)³
//! ġ₂ =  α_g V (g₁ − g₂)
//! ẏ₁ = V u₁,  u̇₁ = V (β² (h₁ + g₂ − y₁) − 2ζ₁β u₁)    β = 2π/λ_c
//! ẏ₂ = V u₂,  u̇₂ = V (β² (y₁ − y₂) − 2ζ₂β u₂)
//! ṁ  =  α V (y₂ − m)                           h = y₂ − m
//! ```
//!
//! λ_c and σ_h are estimated (properties of the course), λ_max fixed at 6 m (longer waves
//! stand in for the static sinkage); the steeper part is on in `sandvib fit`'s defaults and
//! off in [`PemSettings`] built by hand unless configured (σ_s = 0); σ_s, λ_g are estimated
//! when it is on, from the n⁻² fit's estimate (`screening_fit`).
//! A part whose RMS ends at its lower bound is not on that course: it is held there for the
//! intervals and draws no warning. Where asked (`rms_growth_free`), both parts' intensities
//! change along a run by `g^(2x/100 m)` (`g` the RMS's factor per 100 m, `x` the distance
//! from the run's start): the noise of `h₁` and `g₁` above times that factor.
//!
//! Why the growth is not free on every fit: on every stationary course it ends below 1,
//! ours and the independent ones alike (well specified: 0.83–0.86; the ten stationary
//! independent days 0.81–0.92, 0.83–0.99 with the exact block): something that changes with
//! the speed, which rises along every run, reads as a falling RMS. On the filter's own
//! surface model (0.94) that was the covariance step's error, which grew with the speed; with
//! the surface block exact ([`crate::kalman::BlockSeries`]) it ends at 0.98–0.99 there, so
//! what is left on the other courses is the surface model's. Freed on every fit it moved the
//! open set's f0 by +0.54 points and made the vehicle mass's tolerance 92 % of f0's variance
//! (BENCHMARKS.md, "A growing RMS along the run"). So it is estimated only where the data ask
//! for a rising RMS (the `rising_rms` check of [`mismatch`], one-sided, so the falling
//! artifact never asks), as the steeper part's corner only where they ask for a knee
//! (`estimate_asked`, on in `sandvib fit`): on the independent `soft_patch` days (the RMS
//! rising 3 → 7 mm over 180 m) the static sinkage went from −5.5 … −6.9 % to −3.0 … −3.2 %,
//! on `steep` day 1 (the knee) f0, c0, e0 from +4.9, −4.7, +4.4 % to +0.2, −0.2, −0.4 %
//! (BENCHMARKS.md, "The surface the data ask for").
//!
//! Why the steeper part (issue 32): the in-band slope is confounded with the sinkage lag
//! e0 (both shape how the surface reaches z_t in distance), so a course steeper than n⁻²
//! moved c0 and e0 against each other with the truth outside their intervals. On the
//! independent `open-surfaces` days, with the n⁻² model alone: `steep` (n⁻²·⁸) f0 −8.4,
//! c0 +9.2, e0 −8.9 %, static sinkage +9.9 %; `dunes` (n⁻²·³ out to 40 m) c0 +9.0, e0 −9.2 %.
//! A long-wave part with its own corner instead (tried first: a second-order process at
//! λ_L, free) took the static sinkage's level (dunes a0 +288 %, c0 +42 %), as a longer fixed
//! λ_max did (20 m: dunes c0 +15 %); the steeper part is high-passed with the rest, so it
//! cannot. Freed at once on generated courses of shallow waviness (1.5) or bands out to
//! 20–50 m it moved f0 by 2–23 % with the truth outside, so it is freed from the n⁻² fit.
//! On our generator's first draw (48 log-spaced sinusoids of fixed amplitude, no tyre) f0
//! still left its interval on 4 of 20 mixed days; drawn as the independent generator draws
//! courses (uniform random sinusoids, a 0.2 m tyre envelope) it held on 20 of 20, and c0's
//! median error fell from 3.9 to 1.2 %, e0's from 2.7 to 0.6 % (`examples/coverage`,
//! `COVERAGE_MIX=1 COVERAGE_REALISTIC=1 [COVERAGE_STEEP=1]`; BENCHMARKS.md, "The steeper
//! part as the default"), so `sandvib fit` has it on. What
//! decided the rest of the shape, the corner and the steps is measured in BENCHMARKS.md,
//! "Design of the prediction-error fit" and "Courses of other spectra".
//!
//! The rooms, in the order a fit goes through them:
//! - [`prepare`]: a run's measurements in time order, each channel's noise (given, or
//!   [`estimate_noise`] from the samples), the input and its uncertainty.
//! - [`filter`]: the augmented right-hand side, exact Jacobians by dual numbers, one pass
//!   over a run (every sample an update at its own instant, Joseph form, nothing allocated
//!   per step), compiled for AVX2 where the CPU has it with the same bits.
//! - [`problem`]: the parameter vector and the residuals whose squares sum to the negative
//!   log-likelihood, with the Jacobian in Fisher-scoring form, for the solver.
//! - [`surface`]: the start of the corner λ_c by the likelihood, the track under a run at
//!   the estimate (replays and the windowed fit percent drive on it).
//! - [`maximize`]: one fit by the Levenberg–Marquardt of [`crate::lm`].
//! - [`covariance`]: the sandwich covariance over blocks, the innovations' statistics, the
//!   interval and bound warnings.
//! - [`mismatch`]: whether a richer surface model would move the estimate beyond its
//!   intervals (the `surface_mismatch` warning).
//! - [`split`] and [`refit`]: the static sinkage `a0 F_z + a1` at one load (reported as the
//!   sum, intervals that hold refits at the split's extremes) and at loads apart (a0's and
//!   a1's intervals hold the line through the loads' sinkages).

pub mod covariance;
pub mod filter;
#[cfg(test)]
mod fixtures;
pub mod maximize;
pub mod mismatch;
pub mod prepare;
pub mod problem;
pub mod refit;
pub mod split;
pub mod surface;
pub mod vehicle;
mod vehicle_report;

pub use crate::estimates::{
    InnovationStats, LoadSinkages, MismatchCheck, PemReport, RunLevel, StaticSinkage, SurfaceModel,
};
pub use covariance::{WHITENESS_P, WIDE_FRACTION};
pub use filter::{BUTTERWORTH, NX, SurfaceTrack};
pub use prepare::{CHANNELS, PemSettings, estimate_noise};
pub use problem::PemProblem;
pub use surface::{surface_track, window_surfaces};

use crate::error::IdentError;
use crate::estimates::FitResult;
use crate::settings::{FitRun, FitSettings, ProgressFn};
use maximize::{Screened, Stage};
use problem::SurfaceParam;
use sandvib_model::{Warning, WarningCode};
use split::{LoadLine, StaticSplit};
use vehicle::VehicleSplit;

/// The prediction-error fit. `fit` gives the free model parameters, their start and bounds
/// and the iteration limit (its window settings are used only for the windowed fit percent
/// reported beside the likelihood, so that the calibration gate reads the same figure for
/// both methods). The runs' vehicle tolerances decide which vehicle values are estimated
/// and which widen the intervals ([`vehicle`]).
pub fn fit(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    progress: Option<ProgressFn>,
) -> Result<FitResult, IdentError> {
    let candidates = vehicle::candidates(runs, fit);
    let screen = VehicleSplit {
        free: Vec::new(),
        held: candidates.clone(),
    };
    let (res, screened) = screening_fit(runs, (fit, pem), progress.clone(), &screen)?;
    let (fit, pem, chosen, mut res) = vehicle_stage(
        runs,
        (fit, pem),
        progress.clone(),
        &candidates,
        (res, screened),
    )?;
    let (fit, pem, chosen) = match pem.estimate_asked {
        true => estimate_asked(
            runs,
            (&fit, &pem),
            progress.clone(),
            (&candidates, chosen),
            &mut res,
        )?,
        false => (fit, pem, chosen),
    };
    let fitted = vehicle::apply(runs, &res.vehicle);
    if let Some(split) = StaticSplit::of(&fitted, &fit, &res) {
        split.apply((&fitted, &chosen), &fit, &pem, progress, &mut res)?;
    } else if let Some(line) = LoadLine::of(&fitted, (&fit, &pem), &mut res) {
        line.apply(&mut res);
    }
    Ok(res)
}

/// After a screening fit `res` (every vehicle value held), the values its data determine
/// ([`vehicle::choose`]) estimated beside the model's parameters, from its estimate; the
/// screening fit itself where there are none. The settings, the split and the result.
fn vehicle_stage(
    runs: &[FitRun],
    (fit, pem): (&FitSettings, &PemSettings),
    progress: Option<ProgressFn>,
    candidates: &[vehicle::VehicleValue],
    (res, screened): (FitResult, Option<Screened>),
) -> Result<(FitSettings, PemSettings, VehicleSplit, FitResult), IdentError> {
    let chosen = vehicle::choose(candidates.to_vec(), res.held_information.as_ref());
    if chosen.free.is_empty() {
        return Ok((fit.clone(), pem.clone(), chosen, res));
    }
    let (fit, pem) = from_estimate(fit, pem, &res);
    let stage = Stage {
        from_estimate: true,
        after: screened.as_ref(),
        label: "vehicle values",
        ..Stage::start(&chosen)
    };
    let mut out = maximize::fit_once(runs, &fit, &pem, progress, &stage)?;
    out.cost_initial = res.cost_initial;
    out.iterations += res.iterations;
    out.simulations += res.simulations;
    out.starts = res.starts;
    Ok((fit, pem, chosen, out))
}

/// The fit with every vehicle value held. With the surface's steeper part free, first
/// without it, then with it from that estimate (its level from the configured start).
///
/// Why: freed from the recovery start together with the sand parameters, on a generated
/// course of waviness 1.53 with a rising RMS the part grew to a model height of 43 mm RMS
/// (4–8 mm true) and the fit ended at its 60-iteration limit with f0 −22.8, c0 +20.9,
/// e0 −23.0 % (BENCHMARKS.md, "Courses of other spectra").
fn screening_fit(
    runs: &[FitRun],
    (fit, pem): (&FitSettings, &PemSettings),
    progress: Option<ProgressFn>,
    screen: &VehicleSplit,
) -> Result<(FitResult, Option<Screened>), IdentError> {
    let stage = Stage {
        screening: true,
        ..Stage::start(screen)
    };
    if !pem.surface.steep_rms_free {
        return maximize::run_stage(runs, (fit, pem), progress, &stage);
    }
    let mut off = pem.clone();
    off.surface.steep_rms = 0.0;
    off.surface.steep_rms_free = false;
    off.surface.steep_wavelength_free = false;
    off.surface.rms_growth = 1.0;
    off.surface.rms_growth_free = false;
    // Its vehicle values held without their columns: they do not move its estimate, and
    // the stage after screens them (13 filter passes fewer on the open set).
    let none = VehicleSplit::default();
    let first_stage = Stage {
        start_only: true,
        label: "n⁻² surface",
        ..Stage::start(&none)
    };
    let first = maximize::fit_once(runs, fit, &off, progress.clone(), &first_stage)?;
    let (fit, mut with) = from_estimate(fit, pem, &first);
    let (asked, probe_passes) = steeper_part_asked(runs, (&fit, &off), &first)?;
    with.surface.steep_rms = match asked {
        true => pem.surface.steep_rms,
        false => SurfaceParam::SteepRms.bounds().0,
    };
    with.surface.steep_wavelength = pem.surface.steep_wavelength;
    with.surface.rms_growth = pem.surface.rms_growth;
    let stage = Stage {
        from_estimate: true,
        label: match asked {
            true => "steeper part",
            false => "steeper part, from its bound",
        },
        ..stage
    };
    let (mut res, screened) = maximize::run_stage(runs, (&fit, &with), progress, &stage)?;
    res.cost_initial = first.cost_initial;
    res.iterations += first.iterations;
    res.simulations += first.simulations + probe_passes;
    res.starts = first.starts;
    Ok((res, screened))
}

/// Whether the data at the n⁻² fit `first` (its settings `fit`, `off`) ask for the
/// steeper part: the likelihood higher a difference step of the part in (the mismatch
/// checks' [`mismatch::Alternative::Steeper`] column, one filter pass); and the passes.
/// Where they do not, the part's stage starts at its lower bound, where the fit holds it
/// unless the likelihood pulls it in, instead of at the configured level.
///
/// Why: on the open set the part's stage from its configured level (2 mm) took 7
/// iterations, three of them rejected steps, to end at its bound with the likelihood as
/// before it (6.246117e4), and issue 32's changes cost 1.57× the fit before them, over
/// its 1.5×. The probe's cost is 5.1 above the n⁻² fit's there (3.0 on the independent
/// `control` day 1), and from the bound the stage takes no iteration: 252 → 201 filter
/// passes, every estimate within 3e-5 of before, 1.27× the fit before issue 32. The
/// independent `steep` and `dunes` days ask and fit as before; on five of the other eight
/// (compared) passes −6 … −18 %, estimates within 6e-5; on 20 generated mixed days 4 start
/// at the bound, their estimates within 0.1 point of before (BENCHMARKS.md, "The steeper
/// part from its bound where the data do not ask for it").
fn steeper_part_asked(
    runs: &[FitRun],
    (fit, off): (&FitSettings, &PemSettings),
    first: &FitResult,
) -> Result<(bool, usize), IdentError> {
    let mut probe = surface::pem_at_estimate(off, first);
    probe.surface = mismatch::Alternative::Steeper.probe(&probe.surface);
    let (nll, passes) = maximize::nll_at_start(runs, fit, &probe)?;
    Ok((nll < first.cost_final, passes))
}

/// Where the data ask for a surface parameter the model holds and the fit can estimate
/// (a check of [`mismatch`] beyond [`mismatch::ESTIMATE_SCORE`] whose alternative is
/// [`mismatch::Alternative::freed`]), the fit again from `res`'s estimate with it
/// estimated, its vehicle values screened again (every candidate held, then those its data
/// determine estimated, as [`fit`] does first); kept where its likelihood is the higher,
/// the checks that asked for it then in its report marked `estimated`. The settings and
/// the vehicle split of the fit kept.
///
/// Why screened again: the surface decides what the data say about the vehicle. On the
/// independent `steep` day 2 the vehicle mass was held by its tolerance under the model
/// without the knee and is determined by the data with it; refitted with the first split,
/// f0, c0, e0 ended +3.7, −2.8, +2.8 % and the static sinkage −5.2 %, screened again +1.8,
/// −2.1, +2.0 % and −4.5 % (BENCHMARKS.md, "The vehicle screened again where the surface
/// changed").
///
/// Why: the score says where the data ask for more of the model; estimating what they ask
/// for there, and only there, leaves every fit where no check fires as it was (the open set,
/// the sample, every well-specified generated day) and takes the model to the course where
/// one does. Freed on every fit, the RMS's growth ended at 0.83–0.99 on stationary courses
/// and moved the open set's f0 by 0.5 points; the steeper part's corner took a knee on n⁻²
/// courses at 3.5 times the fit's time (BENCHMARKS.md, "Courses of other spectra", "A
/// growing RMS along the run").
fn estimate_asked(
    runs: &[FitRun],
    (fit, pem): (&FitSettings, &PemSettings),
    progress: Option<ProgressFn>,
    (candidates, chosen): (&[vehicle::VehicleValue], VehicleSplit),
    res: &mut FitResult,
) -> Result<(FitSettings, PemSettings, VehicleSplit), IdentError> {
    let unchanged = |chosen| Ok((fit.clone(), pem.clone(), chosen));
    let Some(report) = res.pem.as_ref() else {
        return unchanged(chosen);
    };
    let mut richer = pem.clone();
    let mut asked = Vec::new();
    for c in &report.mismatch {
        let freed = mismatch::Alternative::of_key(c.alternative)
            .filter(|_| c.score >= mismatch::ESTIMATE_SCORE)
            .and_then(|a| a.freed(&richer.surface));
        if let Some(s) = freed {
            richer.surface = s;
            asked.push(MismatchCheck {
                estimated: true,
                ..c.clone()
            });
        }
    }
    if asked.is_empty() {
        return unchanged(chosen);
    }
    // The richer model screens the vehicle values again: the surface decides what the
    // data say about them (the independent `steep` day 2: with the knee's corner
    // estimated the data determine the vehicle mass, held before).
    let (fit2, pem2) = from_estimate(fit, &richer, res);
    let screen = VehicleSplit {
        free: Vec::new(),
        held: candidates.to_vec(),
    };
    let stage = Stage {
        from_estimate: true,
        screening: true,
        label: "the surface the data ask for",
        ..Stage::start(&screen)
    };
    let refit = maximize::run_stage(runs, (&fit2, &pem2), progress.clone(), &stage).and_then(
        |(scr, screened)| {
            vehicle_stage(runs, (&fit2, &pem2), progress, candidates, (scr, screened))
        },
    );
    let (fit2, pem2, chosen2, mut refit) = match refit {
        Ok(r) => r,
        Err(e) => {
            let which: Vec<&str> = asked.iter().map(|c| c.alternative).collect();
            res.warnings.push(Warning::new(
                WarningCode::RefitFailed,
                format!(
                    "the fit with the surface the data ask for ({}) failed ({}), so the result is the simpler model's",
                    which.join(", "),
                    crate::error::chain(&e)
                ),
            ));
            return unchanged(chosen);
        }
    };
    let nll = |r: &FitResult| r.pem.as_ref().map_or(f64::INFINITY, |p| p.nll_final);
    if nll(&refit) >= nll(res) {
        return unchanged(chosen);
    }
    refit.cost_initial = res.cost_initial;
    refit.iterations += res.iterations;
    refit.simulations += res.simulations;
    refit.starts = res.starts.clone();
    if let Some(p) = refit.pem.as_mut() {
        p.nll_initial = res.pem.as_ref().map_or(p.nll_initial, |q| q.nll_initial);
        p.mismatch.extend(asked);
    }
    *res = refit;
    Ok((fit2, pem2, chosen2))
}

/// The settings of a refit from `res`'s estimate: the model parameters and the surface's
/// model start there (clamped into the bounds: [`FitSettings::starting_at`]).
fn from_estimate(
    fit: &FitSettings,
    pem: &PemSettings,
    res: &FitResult,
) -> (FitSettings, PemSettings) {
    let fit = fit.starting_at(&res.estimate);
    let pem = surface::pem_at_estimate(pem, res);
    (fit, pem)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pem::fixtures::{f0_c0_fit, n2_pem, sample_run};

    /// The n⁻² stage of f0 and c0 on `runs` under `pem`, and whether one filter pass after
    /// it says the data ask for the steeper part.
    fn asked_after_n2(runs: &[FitRun], pem: &PemSettings) -> bool {
        let fit = f0_c0_fit(&runs[0]);
        let none = VehicleSplit::default();
        let stage = Stage {
            start_only: true,
            ..Stage::start(&none)
        };
        let first = maximize::fit_once(runs, &fit, pem, None, &stage).unwrap();
        let (fit, _) = from_estimate(&fit, pem, &first);
        let (asked, passes) = steeper_part_asked(runs, (&fit, pem), &first).unwrap();
        assert_eq!(passes, 1, "the question costs one filter pass");
        asked
    }

    /// The sample set's run is on an n⁻² course: after the n⁻² fit the data do not ask for
    /// the steeper part (its stage then starts at its bound). With the model's height held
    /// at a fifth of the course's they do: more height in the band lowers the likelihood's
    /// cost there.
    #[test]
    fn the_steeper_part_is_asked_for_where_the_model_lacks_height_in_the_band() {
        let runs = [sample_run()];
        let pem = n2_pem();
        assert!(!asked_after_n2(&runs, &pem));
        let mut low = pem.clone();
        low.surface.rms = 0.0008;
        low.surface.rms_free = false;
        assert!(asked_after_n2(&runs, &low));
    }
}
