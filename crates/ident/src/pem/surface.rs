//! The surface the filter tracks: the track under a run at the estimate (what a replay and
//! the windowed fit percent drive on), the start of the low-pass corner by the likelihood,
//! and the height's RMS for a surface model.

use super::filter::{BUTTERWORTH, SurfaceTrack, filter_run};
use super::prepare::{PemSettings, prepare};
use super::problem::{PemProblem, SurfaceParam};
use crate::error::{IdentError, named_values};
use crate::estimates::SurfaceModel;
use crate::output_error::WindowSurface;
use crate::settings::{FitRun, FitSettings};

/// Every run's surface as the filter estimated it at `estimate`, for the windowed fit
/// percent ([`crate::output_error::FitProblem::with_surfaces`]); `None` for a run the filter cannot
/// track (its windows stay on a flat surface).
pub fn window_surfaces(
    runs: &[FitRun],
    fit: &FitSettings,
    pem: &PemSettings,
    estimate: &[f64],
    surface: &SurfaceModel,
) -> Vec<Option<WindowSurface>> {
    runs.iter()
        .map(|run| {
            let track = surface_track(run, fit, pem, estimate, surface).ok()?;
            let profile = sandvib_model::Surface::from_profile(&track.x, &track.h, 0.01).ok()?;
            let distance = run.data.t.iter().map(|&t| track.distance_at(t)).collect();
            Some(WindowSurface {
                surface: profile,
                distance,
            })
        })
        .collect()
}

/// The surface under `run` as the filter estimates it with the fitted `values` (the free
/// parameters of `fit`, then the free surface parameters, as [`crate::FitResult::estimate`] and
/// [`crate::estimates::PemReport`] give them). Validation replays a run on it, so that a free run sees the
/// excitation the measured run saw instead of another realization of the course.
pub fn surface_track(
    run: &FitRun,
    fit: &FitSettings,
    pem: &PemSettings,
    estimate: &[f64],
    surface: &SurfaceModel,
) -> Result<SurfaceTrack, IdentError> {
    let prepared = prepare(run, pem)?;
    let mut p = run.params;
    for (id, v) in fit.free.iter().zip(estimate) {
        p.set(*id, *v);
    }
    let mut track = SurfaceTrack::default();
    filter_run(&prepared, &p, surface, Some(&mut track)).map_err(|source| {
        let names: Vec<&str> = fit.free.iter().map(|id| id.name()).collect();
        IdentError::Filter {
            run: run.data.name.clone(),
            parameters: named_values(&names, &estimate[..names.len().min(estimate.len())]),
            source,
        }
    })?;
    Ok(track)
}

/// Factors on the configured start of the low-pass corner that [`corner_start`] tries.
const CORNER_GRID: [f64; 7] = [0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0];

/// The start of the surface's low-pass corner λ_c when it is estimated: of the configured
/// start times 2^k, k = −3 … 3 (within its bounds), the one with the lowest negative
/// log-likelihood at the start of the other parameters, one filter pass each, in parallel.
/// Its residuals stay in the problem's cache, so the solver's first evaluation is this one.
///
/// Why: λ_c decides how much short-wavelength surface the filter expects, and so the
/// knuckle accelerometer's innovation variance; far from the course's value the likelihood
/// is dominated by it. From the recovery start with λ_c at the default 2 m the sample fit's
/// negative log-likelihood starts at 6.0e6 and takes 19 iterations to its optimum 6.49e4;
/// from the grid's choice, 0.5 m (the fits estimate 0.6 m there and on the open set), it
/// starts at 6.6e4 and takes 7, the open set 17 → 8, run 01 alone 31 → 29, to the same
/// optima.
pub(super) fn corner_start(problem: &PemProblem, x0: &mut [f64]) -> Result<(), IdentError> {
    use rayon::prelude::*;
    let Some(pos) = problem
        .extra
        .iter()
        .position(|p| *p == SurfaceParam::WavelengthMin)
    else {
        return Ok(());
    };
    let i = problem.fit.free.len() + pos;
    let (lo, hi) = (problem.lower[i], problem.upper[i]);
    let mut candidates: Vec<f64> = CORNER_GRID
        .iter()
        .map(|f| (x0[i] * f).clamp(lo, hi))
        .collect();
    candidates.dedup();
    let tried: Vec<Option<(f64, Vec<f64>)>> = candidates
        .par_iter()
        .map(|&c| {
            let mut v = x0.to_vec();
            v[i] = c;
            let r = problem.residuals(&v).ok()?;
            let nll = crate::lm::cost_of(&r);
            nll.is_finite().then_some((nll, r))
        })
        .collect();
    // The first of equal likelihoods, so that the choice does not depend on the threads.
    let best = tried
        .into_iter()
        .zip(&candidates)
        .filter_map(|(t, c)| t.map(|(nll, r)| (nll, r, *c)))
        .reduce(|a, b| if b.0 < a.0 { b } else { a });
    // Where the filter fails at every candidate the configured start stays, and the
    // solver's first evaluation reports why.
    if let Some((_, r, c)) = best {
        x0[i] = c;
        let z0 = problem.to_opt(x0);
        problem
            .last
            .residuals(&z0, |_| Ok(r.clone()))
            .map_err(IdentError::from_solver)?;
    }
    Ok(())
}

/// RMS of the band part's contribution to `h` over RMS of `h₁` for the surface model
/// ([`height_variance`] of a unit `h₁` without the steeper part).
pub(super) fn height_rms_ratio(s: &SurfaceModel) -> f64 {
    height_variance(&SurfaceModel {
        rms: 1.0,
        steep_rms: 0.0,
        ..*s
    })
    .sqrt()
}

/// RMS of the model's height `h` (both parts), m.
pub(super) fn height_rms(s: &SurfaceModel) -> f64 {
    height_variance(s).sqrt()
}

/// Variance of `h` for the surface model: the OU spectrum `σ_h² 2α/(α² + k²)` and the
/// steeper part's `σ_g² 4α_g³/(α_g² + k²)²` through the Butterworth sections
/// `Π β⁴/((β² − k²)² + (2ζβk)²)` and the high-pass `k²/(α² + k²)`, integrated numerically
/// (a log-spaced trapezoid over six decades either side of the corners).
fn height_variance(s: &SurfaceModel) -> f64 {
    let alpha = std::f64::consts::TAU / s.wavelength_max;
    let beta = std::f64::consts::TAU / s.wavelength_min;
    let alpha_g = std::f64::consts::TAU / s.steep_wavelength;
    let low = alpha.min(beta).min(alpha_g);
    let (lo, hi) = ((low * 1e-6).ln(), (alpha.max(beta) * 1e6).ln());
    let n = 4000;
    let (sh2, sg2) = (s.rms * s.rms, s.steep_variance());
    let f = |k: f64| {
        let lp2: f64 = BUTTERWORTH
            .iter()
            .map(|z| beta.powi(4) / ((beta * beta - k * k).powi(2) + (2.0 * z * beta * k).powi(2)))
            .product();
        let hp = k * k / (alpha * alpha + k * k);
        let band = sh2 * 2.0 * alpha / (alpha * alpha + k * k);
        let steep = sg2 * 4.0 * alpha_g.powi(3) / (alpha_g * alpha_g + k * k).powi(2);
        (band + steep) * lp2 * hp * k
    };
    let h = (hi - lo) / n as f64;
    let integral: f64 = (0..=n)
        .map(|i| {
            let w = if i == 0 || i == n { 0.5 } else { 1.0 };
            w * f((lo + i as f64 * h).exp())
        })
        .sum::<f64>()
        * h;
    // ∫₀^∞ 2α/(α² + k²) dk / π = 1: the OU variance is σ_h² (and the steeper part's σ_g²).
    integral / std::f64::consts::PI
}

/// `pem` with the surface model at `res`'s estimate (what is free stays free): where a
/// refit starts.
pub(super) fn pem_at_estimate(pem: &PemSettings, res: &crate::FitResult) -> PemSettings {
    let mut out = pem.clone();
    if let Some(p) = &res.pem {
        out.surface = SurfaceModel {
            rms_free: pem.surface.rms_free,
            wavelength_min_free: pem.surface.wavelength_min_free,
            wavelength_max_free: pem.surface.wavelength_max_free,
            steep_rms_free: pem.surface.steep_rms_free,
            steep_wavelength_free: pem.surface.steep_wavelength_free,
            rms_growth_free: pem.surface.rms_growth_free,
            ..p.model
        };
        // An estimate at a bound comes back through the log a rounding below it (a fixed
        // value, the steeper part's 0 when it is off, stays as configured).
        let free: Vec<SurfaceParam> = SurfaceParam::ALL
            .into_iter()
            .filter(|p| p.is_free(&out.surface))
            .collect();
        for param in free {
            let (lo, hi) = param.bounds();
            let v = param.get(&out.surface).clamp(lo, hi);
            param.set(&mut out.surface, v);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without the low-passes (corner far below any wavelength) the OU process through the
    /// high-pass at its own corner keeps half its variance: ∫ 2α k²/(α² + k²)² dk / π = ½.
    #[test]
    fn height_rms_ratio_matches_the_closed_form() {
        let s = SurfaceModel {
            rms: 0.004,
            rms_free: true,
            wavelength_min: 1e-4,
            wavelength_min_free: false,
            wavelength_max: 10.0,
            wavelength_max_free: false,
            steep_rms: 0.0,
            steep_rms_free: false,
            steep_wavelength: 6.0,
            steep_wavelength_free: false,
            rms_growth: 1.0,
            rms_growth_free: false,
        };
        let r = height_rms_ratio(&s);
        assert!((r - 0.5f64.sqrt()).abs() < 1e-4, "{r}");
        // The steeper part alone at the same corner through that high-pass:
        // ∫ 4α³ k²/((α² + k²)³) dk / π = ¼ of its variance.
        let steep = SurfaceModel {
            rms: 0.0,
            steep_rms: 0.002,
            steep_wavelength: 10.0,
            ..s
        };
        let h = height_rms(&steep);
        assert!((h - 0.001).abs() < 1e-6, "{h}");
    }
}
