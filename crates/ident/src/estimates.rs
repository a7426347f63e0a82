//! What a fit gives: the estimate with its intervals and how each was made, the starts, the
//! typed warnings, and what the prediction-error fit adds (the surface model at the
//! estimate, the innovations' statistics, the static sinkage). Plain data that both
//! estimators fill and the pipeline reports.

use sandvib_model::Warning;

/// The surface model's parameters: RMS of `h₁` and the band's wavelengths, each either
/// fixed or estimated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceModel {
    /// m.
    pub rms: f64,
    pub rms_free: bool,
    /// Shortest wavelength, m (the low-pass corner).
    pub wavelength_min: f64,
    pub wavelength_min_free: bool,
    /// Longest wavelength, m (the OU corner).
    pub wavelength_max: f64,
    pub wavelength_max_free: bool,
    /// The steeper in-band part, added to `h₁` ([`crate::pem`] module docs): a second-order
    /// process `σ_g² 4α_g³/(α_g² + k²)²` (n⁻⁴ above its corner). `steep_rms` (m, 0: none) is
    /// the RMS it would have with its corner at the band's (`λ_max`): its level in the band,
    /// whatever its corner, so that the two are estimated apart.
    pub steep_rms: f64,
    pub steep_rms_free: bool,
    /// The steeper part's corner wavelength, m.
    pub steep_wavelength: f64,
    pub steep_wavelength_free: bool,
    /// The RMS's factor per 100 m along a run (1: a stationary course): the surface's
    /// intensity at distance `x` from the run's start is that at its start times
    /// `rms_growth^(2x / 100 m)`, both parts alike ([`crate::pem`] module docs).
    pub rms_growth: f64,
    pub rms_growth_free: bool,
}

impl SurfaceModel {
    /// The n⁻² model of 4 mm RMS (free) from `wavelength_min` (fixed) to 6 m, without the
    /// steeper part: the unit tests' surface.
    #[cfg(test)]
    pub(crate) fn n2_for_tests(wavelength_min: f64) -> Self {
        SurfaceModel {
            rms: 0.004,
            rms_free: true,
            wavelength_min,
            wavelength_min_free: false,
            wavelength_max: 6.0,
            wavelength_max_free: false,
            steep_rms: 0.0,
            steep_rms_free: false,
            steep_wavelength: 6.0,
            steep_wavelength_free: false,
            rms_growth: 1.0,
            rms_growth_free: false,
        }
    }

    /// The steeper part's variance `σ_g²`: its level `steep_rms` at the band's corner moved
    /// to its own, `(λ_g/λ_max)³`, the same n⁻⁴ intensity in the band.
    pub fn steep_variance(&self) -> f64 {
        self.steep_rms * self.steep_rms * (self.steep_wavelength / self.wavelength_max).powi(3)
    }
}

/// Per run, per channel: the noise used, and how white the innovations are.
#[derive(Debug, Clone, PartialEq)]
pub struct InnovationStats {
    pub run: String,
    pub channel: String,
    /// Measurement noise used, 1σ, SI.
    pub noise: f64,
    /// Whether the noise was estimated from the samples (else from the settings).
    pub noise_estimated: bool,
    /// Mean and standard deviation of the normalized innovations `e/√S` (0 and 1 when the
    /// model explains the data).
    pub mean: f64,
    pub std: f64,
    /// Lag-1 autocorrelation of the normalized innovations.
    pub lag1: f64,
    /// Ljung–Box statistic over `lags` lags and its p-value; white at 1 % when p ≥ 0.01.
    pub ljung_box: f64,
    pub lags: usize,
    pub p_value: f64,
    /// The normalized innovations themselves, one per sample of the channel in the
    /// likelihood, and their instants (s on the run's clock), for the report's figure.
    pub t: Vec<f64>,
    pub normalized: Vec<f64>,
}

/// Whether a richer surface model would move the estimate ([`crate::pem::mismatch`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MismatchCheck {
    /// Which (`steeper_slope`, `longer_waves`, `shorter_steep_corner`, `rising_rms`).
    pub alternative: &'static str,
    /// The robust score statistic, standard normal where the fitted model is the data's;
    /// positive where the data ask for the alternative.
    pub score: f64,
    /// How much lower the step towards it (the Gauss–Newton step, lengthened or shortened
    /// by a line search on the likelihood) puts the negative log-likelihood, and how far
    /// that step goes in the alternative's own coordinate (the steeper part's variance over
    /// the n⁻² part's; the log of the corner); 0 and 0 where the data do not ask for it.
    pub nll_decrease: f64,
    pub step: f64,
    /// Per model parameter, the change that step makes (the parameter's unit) and that
    /// change in its standard errors.
    pub change: Vec<f64>,
    pub change_std: Vec<f64>,
    /// The fit then estimated the alternative's parameter: the result is the richer
    /// model's, and this check is what asked for it.
    pub estimated: bool,
}

/// What the prediction-error fit adds to a [`FitResult`].
#[derive(Debug, Clone, PartialEq)]
pub struct PemReport {
    /// The surface model at the estimate, as the filter uses it ([`crate::pem::surface_track`]).
    pub model: SurfaceModel,
    /// RMS of the model's height `h` at the estimate (not of `h₁`, which `model.rms` is).
    pub surface_rms: f64,
    pub surface_rms_ci95: Option<(f64, f64)>,
    /// Input (torque) noise used for the first fit run, Nm.
    pub torque_noise: f64,
    /// Negative log-likelihood at the start and the estimate (without the constant).
    pub nll_initial: f64,
    pub nll_final: f64,
    pub innovations: Vec<InnovationStats>,
    /// Per richer surface model the fitted one does not have, whether the data ask for it.
    pub mismatch: Vec<MismatchCheck>,
    /// The Hessian-only (Fisher) standard errors, for comparison with the robust ones.
    pub std_error_fisher: Vec<f64>,
    /// At one static load (or loads too close to split the sinkage): what the data
    /// determine instead of a0 and a1 ([`crate::pem::fit`]).
    pub static_sinkage: Option<StaticSinkage>,
    /// At two or more distinct static loads: the sinkage at each and the split of it that
    /// they alone determine, which the intervals of a0 and a1 hold ([`crate::pem::fit`]).
    pub load_sinkages: Option<LoadSinkages>,
}

/// The static sinkage `a0 F_z + a1` at each distinct static load of the fit runs, and the
/// intervals of a0 (slope) and a1 (intercept) of the line through them, the sinkages taken
/// as independent, their errors scaled up where the runs' own levels scatter beyond theirs.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadSinkages {
    /// N, ascending.
    pub loads: Vec<f64>,
    /// `a0 F_z + a1` at each load at the estimate, and its standard error (the fit's, its
    /// part from the data times `scale`), m.
    pub sum: Vec<f64>,
    pub sum_std: Vec<f64>,
    /// Each fit run's own reading of its static level (`pem::split::run_levels`), in the
    /// order of the fit runs; empty where a run's likelihood is not convex in it.
    pub run_levels: Vec<RunLevel>,
    /// The χ² of the runs' levels about the weighted line through them and its degrees of
    /// freedom (runs − 2); `None` with fewer than three levels.
    pub level_scatter: Option<(f64, usize)>,
    /// The factor on the data's part of the fit's standard errors of the sinkages, in
    /// `sum_std` and the intervals below: `sqrt(χ²/dof)` where the χ² is beyond its 95 %
    /// point, 1 otherwise. The vehicle values' tolerances are common to the runs and do not
    /// scatter their levels, so their part is not scaled.
    pub scale: f64,
    /// 95 % intervals of the line's slope and intercept, within the bounds.
    pub a0_ci95: (f64, f64),
    pub a1_ci95: (f64, f64),
}

impl LoadSinkages {
    /// Where the runs' levels scattered beyond their errors and widened the line's
    /// intervals, what they are and by how much, for the user; `None` otherwise.
    pub fn scatter_note(&self) -> Option<String> {
        let (chi2, dof) = self.level_scatter.filter(|_| self.scale > 1.0)?;
        let levels: Vec<String> = (self.run_levels.iter())
            .map(|r| format!("{}: {:.4e} ± {:.1e} m", r.run, r.level, r.level_std))
            .collect();
        let freedom = if dof == 1 { "degree" } else { "degrees" };
        Some(format!(
            "({}) scatter about their line beyond their errors (χ² {chi2:.1} on {dof} {freedom} of freedom; waves longer than the runs give each run a level of its own): the intervals of a0 and a1 are those of the loads' line with its errors {:.2} times wider",
            levels.join(", "),
            self.scale
        ))
    }
}

/// One fit run's static level `a0 F_z + a1 + d`: the shift `d` of a1 its own likelihood
/// prefers at the estimate, every other value held.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLevel {
    pub run: String,
    /// Its static load `(m_1 + m_2) g`, N.
    pub load: f64,
    /// The level and its standard error (the likelihood's curvature in it), m.
    pub level: f64,
    pub level_std: f64,
}

/// The static sinkage `a0 F_z + a1` at the fit runs' static load (one load, or loads too
/// close to split it), which the data determine where they cannot split it between a0 and
/// a1.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticSinkage {
    /// The load `(m_1 + m_2) g`, the mean over the fit runs, N.
    pub load: f64,
    /// `a0 F_z + a1` at the estimate and its 95 % interval (within what the bounds of a0 and
    /// a1 allow), m.
    pub sum: f64,
    pub sum_ci95: (f64, f64),
    /// The splits `(a0, a1)` at which the other parameters were refitted.
    pub refits: Vec<(f64, f64)>,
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
    pub warnings: Vec<Warning>,
    /// Per parameter: how its 95 % interval was made.
    pub interval: Vec<IntervalMethod>,
    /// Per parameter: the standard error the interval stands for, where it is not
    /// `std_error` (an interval widened to hold the loads' line or the static split).
    pub interval_std_error: Vec<Option<f64>>,
    /// Every start of a multi-start fit, in order (`None`: that start failed).
    pub starts: Vec<Option<StartResult>>,
    /// The method that produced it.
    pub method: crate::settings::Method,
    /// What the prediction-error method adds (surface, noise, innovations).
    pub pem: Option<PemReport>,
    /// Every vehicle value with a tolerance: estimated where the data determine it, else
    /// held at its file's value (the prediction-error fit; empty for the output-error one).
    pub vehicle: Vec<VehicleEstimate>,
    /// Where each model parameter's uncertainty comes from (with `vehicle`).
    pub uncertainty_parts: Option<UncertaintyParts>,
    /// The data's joint information about the held vehicle values, for the choice of which
    /// of them a fit estimates (`None` without held values).
    pub held_information: Option<HeldInformation>,
}

/// The data's joint information about the held vehicle values with the free parameters
/// (the model's and the surface's) profiled out, in units of their tolerances: `matrix[(a,
/// b)]` for `names[a]` and `names[b]`, its diagonal their `information_ratio`
/// ([`crate::pem::vehicle`]).
#[derive(Debug, Clone, PartialEq)]
pub struct HeldInformation {
    pub names: Vec<&'static str>,
    pub matrix: faer::Mat<f64>,
}

/// A vehicle value with a tolerance, as the fit used it ([`crate::pem::vehicle`]).
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleEstimate {
    /// The parameter's name (SPEC §2).
    pub name: &'static str,
    /// The fit runs whose vehicle files have this value (one entry per distinct file value;
    /// every entry of a parameter is the same factor on its file value).
    pub runs: Vec<String>,
    /// The file's value and its tolerance (1σ, absolute), and where the tolerance came from.
    pub prior: f64,
    pub tolerance: f64,
    pub tolerance_from_file: bool,
    /// The value the fit used: the estimate (maximum a posteriori) where determined, else
    /// the file's; its standard error and 95 % interval.
    pub estimate: f64,
    pub std_error: f64,
    pub ci95: (f64, f64),
    /// Whether the data determine it (estimated) or its tolerance holds it (kept at the
    /// file's value, its tolerance carried into the model parameters' intervals).
    pub determined: bool,
    /// The data's information about it (the seven and the surface profiled out) over its
    /// tolerance's, at the fit with every vehicle value held: 1 means the data know it as
    /// well as its tolerance does.
    pub information_ratio: f64,
    /// The same with the values of larger ratios that the fit estimates profiled out too:
    /// what the data know of it beyond what those values explain.
    pub information_ratio_given: f64,
}

/// Per model parameter (in [`FitResult::names`] order), its standard error split into
/// the part from the measurement noise and the surface, and the part from each vehicle
/// value's tolerance (named in `labels`), in the parameter's unit. The variances add up to
/// the sandwich's (before any widening for the static sinkage). A vehicle value's part is
/// signed (the parameters' errors move together with it): the covariance's part from value
/// k is the outer product of `from_vehicle[k]` with itself.
#[derive(Debug, Clone, PartialEq)]
pub struct UncertaintyParts {
    pub from_data: Vec<f64>,
    /// The vehicle values, by name.
    pub labels: Vec<String>,
    /// `[vehicle value][model parameter]`.
    pub from_vehicle: Vec<Vec<f64>>,
}

/// How one start of a multi-start fit ended.
#[derive(Debug, Clone)]
pub struct StartResult {
    pub initial: Vec<f64>,
    pub estimate: Vec<f64>,
    pub cost_final: f64,
    pub iterations: u64,
}

/// How a parameter's 95 % interval was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntervalMethod {
    /// The likelihood's sandwich covariance `I⁻¹ B I⁻¹` (never narrower than `I⁻¹`).
    Sandwich,
    /// Widened to hold the line through the static sinkages at the fit runs' loads
    /// ([`crate::pem::split::LoadLine`]).
    LoadsLine,
    /// The static sinkage's split over its line, or widened to hold the refits at the ends
    /// of that line ([`crate::pem::split::StaticSplit`]).
    StaticSplit,
    /// The output-error fit's `σ² (JᵀJ)⁻¹`, inflated for the residuals' autocorrelation.
    Residuals,
    /// The sandwich's, widened to hold the same interval moved by the step towards a
    /// richer surface model the data ask for (`pem::mismatch::widen`).
    SurfaceMismatch,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The note is there only where the runs' levels widened the line, and says by how much
    /// and on how many degrees of freedom.
    #[test]
    fn the_scatter_note_says_where_the_levels_widened_the_line() {
        let level = |run: &str, level| RunLevel {
            run: run.into(),
            load: 9316.3,
            level,
            level_std: 5e-5,
        };
        let mut line = LoadSinkages {
            loads: vec![9316.3, 14220.5],
            sum: vec![0.0345, 0.0439],
            sum_std: vec![5e-5, 6e-5],
            run_levels: vec![level("r1", 0.0345), level("r2", 0.0340)],
            level_scatter: Some((2.1, 1)),
            scale: 1.0,
            a0_ci95: (1e-7, 4e-6),
            a1_ci95: (5e-4, 0.037),
        };
        assert_eq!(line.scatter_note(), None);
        line.level_scatter = Some((45.2, 1));
        line.scale = 45.2f64.sqrt();
        let note = line.scatter_note().unwrap();
        for part in [
            "r1: 3.4500e-2",
            "χ² 45.2 on 1 degree of freedom",
            "6.72 times wider",
        ] {
            assert!(note.contains(part), "{part:?} not in {note:?}");
        }
        line.level_scatter = None;
        assert_eq!(line.scatter_note(), None);
    }
}
