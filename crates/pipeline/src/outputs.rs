//! The reports a pipeline run writes: `fit.json` ([`FitReport`]), `validation.json`
//! ([`ValidationReport`]) and `summary.json` ([`Summary`]). Each file is exactly the
//! serialization of its type, and every reader (`check`, `history`, `synthesize --fit`)
//! reads it back as that type.
//!
//! Fields are declared in alphabetical order where the file had its keys sorted before the
//! types existed, so the files did not change but for what the types add. A number that
//! can be undefined (a fit percent of a flat signal, an interval of an undetermined
//! parameter, a reduction against a zero band) is an `Option`: JSON has no NaN, and
//! `serde_json` writes a non-finite `f64` as `null`, which would not read back.

use crate::PipelineError;
use crate::config::{Control, Role};
use crate::data_quality::{Explained, RunQuality};
use sandvib_ident::pem::PemReport;
use sandvib_ident::{FitResult, FitSettings, IntervalMethod, Method};
use sandvib_model::{ParamId, Params, SurfaceSpec, Warning};
use sandvib_report::Verdict;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `Some(x)` when `x` is finite.
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn finite_pair((a, b): (f64, f64)) -> Option<[f64; 2]> {
    (a.is_finite() && b.is_finite()).then_some([a, b])
}

/// A value at the start and at the end of a fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct InitialFinal {
    #[serde(rename = "final")]
    pub last: f64,
    pub initial: f64,
}

/// One parameter in `fit.json`: estimated (free) or held at the sand file's value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ParameterEstimate {
    /// The 95 % interval (for a parameter fitted in log space, computed there and
    /// transformed back); none for a fixed parameter or an undefined interval.
    pub ci95: Option<[f64; 2]>,
    /// How `ci95` was made: `sandwich` (the likelihood's robust covariance), `loads_line`
    /// (widened to hold the line through the loads' static sinkages), `static_split` (the
    /// split of the static sinkage over its line, or widened to hold the refits at its
    /// ends), `residuals` (the output-error fit's), `surface_mismatch` (the sandwich's,
    /// widened to hold it moved by the step towards a richer surface model the data ask
    /// for: `prediction_error.mismatch`); none for a fixed parameter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<String>")]
    pub interval: Option<IntervalMethod>,
    /// The standard error the interval stands for where it is not `std_error` (the
    /// loads' line's): `std_error` is the estimate's, from the likelihood, and the
    /// interval may be wider than ±1.96 of it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interval_std_error: Option<f64>,
    pub estimate: f64,
    pub free: bool,
    pub std_error: Option<f64>,
    pub unit: String,
}

/// The estimates' correlation matrix, rows and columns in the order of `names`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Correlation {
    pub matrix: Vec<Vec<Option<f64>>>,
    pub names: Vec<String>,
}

/// One start of a multi-start fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StartSummary {
    pub cost_final: f64,
    pub estimate: BTreeMap<String, f64>,
    pub initial: BTreeMap<String, f64>,
    pub iterations: u64,
}

/// The estimated surface of a prediction-error fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SurfaceEstimate {
    /// RMS of the model's height `h` (both parts), m, and the interval of the n⁻² part's
    /// contribution to it.
    pub rms: f64,
    pub rms_ci95: Option<[f64; 2]>,
    /// The band of the surface model, m.
    pub wavelength_max: f64,
    pub wavelength_min: f64,
    /// The steeper in-band part (`sandvib_ident::pem` module docs): its RMS before the
    /// low-pass, m (0: none), and its corner wavelength, m.
    pub steep_rms: f64,
    pub steep_wavelength: f64,
    /// The RMS's factor per 100 m along a run (1: a stationary course); `rms` is the
    /// height's RMS at a run's start.
    pub rms_growth: f64,
}

/// How white one channel's innovations are in one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct InnovationSummary {
    pub channel: String,
    /// Lag-1 autocorrelation of the normalized innovations.
    pub lag1: Option<f64>,
    pub lags: usize,
    /// Ljung–Box statistic over `lags` lags.
    pub ljung_box: Option<f64>,
    /// Mean and standard deviation of the normalized innovations (0 and 1 when the model
    /// explains the data).
    pub mean: Option<f64>,
    /// Measurement noise used, 1σ, SI.
    pub noise: f64,
    /// Whether the noise was estimated from the samples (else taken from the pipeline).
    pub noise_estimated: bool,
    pub p_value: Option<f64>,
    pub run: String,
    pub samples: usize,
    pub std: Option<f64>,
    /// White at 1 % (Ljung–Box p ≥ 0.01).
    pub white: bool,
}

/// Whether a richer surface model would move the estimate (`sandvib_ident::pem::mismatch`):
/// a `surface_mismatch` warning where `score` ≥ 1.645 (and the alternative not
/// `estimated`), naming the parameters whose
/// `change_std` is 1 or more.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MismatchSummary {
    /// `steeper_slope` (the surface model's steeper part), `longer_waves` (a longer
    /// corner λ_max), `shorter_steep_corner` (the steeper part's corner shorter: a knee
    /// in the band's slope) or `rising_rms` (the surface's RMS rising along the runs).
    pub alternative: String,
    /// The robust score statistic: standard normal where the fitted model is the data's,
    /// positive where the data ask for the alternative.
    pub score: Option<f64>,
    /// How much lower the step towards it (Gauss–Newton, line-searched on the likelihood)
    /// puts the negative log-likelihood, and the step in the alternative's coordinate (the
    /// steeper part's variance over the n⁻² part's; the log of the corner); 0 and 0 where
    /// the data do not ask for it.
    pub nll_decrease: Option<f64>,
    pub step: Option<f64>,
    /// Per free model parameter, the change that step makes, in the parameter's unit and
    /// in its standard errors.
    pub change: BTreeMap<String, Option<f64>>,
    pub change_std: BTreeMap<String, Option<f64>>,
    /// The fit then estimated what this check asked for (`[fit.surface] estimate_asked`):
    /// the estimates are the richer model's (`surface`), and the check is that of the fit
    /// before it.
    #[serde(default)]
    pub estimated: bool,
}

/// What a prediction-error fit adds to `fit.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PredictionErrorReport {
    pub innovations: Vec<InnovationSummary>,
    /// Per richer surface model the fitted one does not have, whether the data ask for it.
    #[serde(default)]
    pub mismatch: Vec<MismatchSummary>,
    /// Without the constant.
    pub negative_log_likelihood: InitialFinal,
    /// The Hessian-only standard errors, beside the robust ones of `parameters`.
    pub std_error_fisher: Vec<Option<f64>>,
    pub surface: SurfaceEstimate,
    /// Input (torque) noise, Nm.
    pub torque_noise: f64,
    /// Only when every fit run has one static load, or the loads differ too little to split
    /// the sinkage (a0 and a1 correlated beyond 0.95): the static sinkage `a0 F_z + a1`
    /// that the data determine instead of a0 and a1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_sinkage: Option<StaticSinkageReport>,
    /// Only at two or more distinct static loads (and a0, a1 free): the static sinkage at
    /// each, and the intervals of a0 and a1 that those alone give, which the intervals in
    /// `parameters` hold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_sinkages: Option<LoadSinkagesReport>,
}

/// The static sinkage `a0 F_z + a1` per distinct static load (`sandvib_ident::pem::fit`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LoadSinkagesReport {
    /// `(m_1 + m_2) g` of each distinct load, N, ascending.
    pub loads: Vec<f64>,
    /// `a0 F_z + a1` at each load, m, and its standard error (the fit's, its part from the
    /// data times `scale`).
    pub sum: Vec<f64>,
    pub sum_std: Vec<f64>,
    /// Each fit run's own static level (the shift of a1 its likelihood alone prefers at
    /// the estimate); empty where a run's likelihood is not convex in it.
    #[serde(default)]
    pub run_levels: Vec<RunLevelReport>,
    /// The χ² of the runs' levels about the weighted line through them, and its degrees of
    /// freedom (runs − 2); absent with fewer than three levels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level_chi2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level_dof: Option<usize>,
    /// The factor on the data's part of the fit's standard errors of the sinkages (the
    /// vehicle values' tolerances, common to the runs, are not scaled), in `sum_std` and
    /// the intervals below: `sqrt(χ²/dof)` where the runs' levels scatter beyond their
    /// errors (the χ² beyond its 95 % point), 1 otherwise.
    #[serde(default = "one")]
    pub scale: f64,
    /// 95 % intervals of a0 (the slope of the line through the sinkages, m/N) and a1 (its
    /// intercept, m).
    pub a0_ci95: [f64; 2],
    pub a1_ci95: [f64; 2],
}

fn one() -> f64 {
    1.0
}

/// One fit run's static level `a0 F_z + a1 + d` (`sandvib_ident::pem::RunLevel`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunLevelReport {
    pub run: String,
    /// Its static load, N.
    pub load: f64,
    /// m, and its standard error.
    pub level: f64,
    pub level_std: f64,
}

/// `a0 F_z + a1` at the fit runs' static load (`sandvib_ident::pem::fit`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StaticSinkageReport {
    /// `(m_1 + m_2) g`, the mean over the fit runs, N.
    pub load: f64,
    /// m.
    pub sum: f64,
    pub sum_ci95: [f64; 2],
    /// The splits `[a0, a1]` at which the other parameters were refitted; their intervals
    /// hold those fits too.
    pub refits: Vec<[f64; 2]>,
}

impl PredictionErrorReport {
    /// `names` the fit's free model parameters, in the estimate's order.
    pub fn of(r: &PemReport, names: &[&str]) -> Self {
        let by_name = |v: &[f64]| -> BTreeMap<String, Option<f64>> {
            names
                .iter()
                .zip(v)
                .map(|(n, x)| (n.to_string(), finite(*x)))
                .collect()
        };
        PredictionErrorReport {
            mismatch: r
                .mismatch
                .iter()
                .map(|c| MismatchSummary {
                    alternative: c.alternative.to_string(),
                    score: finite(c.score),
                    nll_decrease: finite(c.nll_decrease),
                    step: finite(c.step),
                    change: by_name(&c.change),
                    change_std: by_name(&c.change_std),
                    estimated: c.estimated,
                })
                .collect(),
            innovations: r
                .innovations
                .iter()
                .map(|s| InnovationSummary {
                    channel: s.channel.clone(),
                    lag1: finite(s.lag1),
                    lags: s.lags,
                    ljung_box: finite(s.ljung_box),
                    mean: finite(s.mean),
                    noise: s.noise,
                    noise_estimated: s.noise_estimated,
                    p_value: finite(s.p_value),
                    run: s.run.clone(),
                    samples: s.normalized.len(),
                    std: finite(s.std),
                    white: s.p_value >= 0.01,
                })
                .collect(),
            negative_log_likelihood: InitialFinal {
                last: r.nll_final,
                initial: r.nll_initial,
            },
            std_error_fisher: r.std_error_fisher.iter().copied().map(finite).collect(),
            surface: SurfaceEstimate {
                rms: r.surface_rms,
                rms_ci95: r.surface_rms_ci95.and_then(finite_pair),
                wavelength_max: r.model.wavelength_max,
                wavelength_min: r.model.wavelength_min,
                steep_rms: r.model.steep_rms,
                steep_wavelength: r.model.steep_wavelength,
                rms_growth: r.model.rms_growth,
            },
            torque_noise: r.torque_noise,
            static_sinkage: r.static_sinkage.as_ref().map(|s| StaticSinkageReport {
                load: s.load,
                sum: s.sum,
                sum_ci95: [s.sum_ci95.0, s.sum_ci95.1],
                refits: s.refits.iter().map(|(a, b)| [*a, *b]).collect(),
            }),
            load_sinkages: r.load_sinkages.as_ref().map(|s| LoadSinkagesReport {
                loads: s.loads.clone(),
                sum: s.sum.clone(),
                sum_std: s.sum_std.clone(),
                run_levels: (s.run_levels.iter())
                    .map(|l| RunLevelReport {
                        run: l.run.clone(),
                        load: l.load,
                        level: l.level,
                        level_std: l.level_std,
                    })
                    .collect(),
                level_chi2: s.level_scatter.map(|(c, _)| c),
                level_dof: s.level_scatter.map(|(_, d)| d),
                scale: s.scale,
                a0_ci95: [s.a0_ci95.0, s.a0_ci95.1],
                a1_ci95: [s.a1_ci95.0, s.a1_ci95.1],
            }),
        }
    }
}

/// What a calibration takes from a fit: every fitted log's SHA-256 by run, and the fit
/// percent of every run and channel by `run/channel`.
pub type Provenance = (BTreeMap<String, String>, BTreeMap<String, f64>);

/// `fit.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FitReport {
    pub correlation: Correlation,
    /// The cost the solver minimized (for the prediction-error method the negative
    /// log-likelihood without its constant).
    pub cost: InitialFinal,
    /// Per fit run, per channel: fit percent over the windows (SPEC §7).
    pub fit_percent: BTreeMap<String, BTreeMap<String, Option<f64>>>,
    pub iterations: u64,
    /// SHA-256 of every fitted log, by run.
    pub logs: BTreeMap<String, String>,
    pub loss: String,
    #[schemars(with = "String")]
    pub method: Method,
    /// Every sand parameter: the free ones estimated, the others as the sand file has them.
    pub parameters: BTreeMap<String, ParameterEstimate>,
    pub pipeline: String,
    pub prediction_error: Option<PredictionErrorReport>,
    pub simulations: usize,
    pub starts: Vec<Option<StartSummary>>,
    pub tool: String,
    pub wall_time_s: f64,
    /// Every warning, with a stable `code` to key on: the fit's, then the fit runs' data
    /// quality.
    pub warnings: Vec<Warning>,
    /// Per fit run: what ingest found (masks, gaps, sorted and duplicate samples, files).
    #[serde(default)]
    pub data_quality: Vec<RunQuality>,
    /// Prediction error: per fit run, the channel whose innovations stand out most from the
    /// same channel's in the other fit runs; a `score` above 1 means the model does not
    /// explain that run, and no calibration is written from this fit.
    #[serde(default)]
    pub explained: Vec<Explained>,
    /// Prediction error: every vehicle value with a tolerance, estimated where the data
    /// determine it, else held at its file's value with its tolerance in the intervals.
    #[serde(default)]
    pub vehicle: Vec<VehicleValueReport>,
    /// Prediction error: per free parameter, where its standard error comes from.
    #[serde(default)]
    pub uncertainty: BTreeMap<String, UncertaintySources>,
    /// Per fit run: the effective rolling radius its logs give (vehicle over wheel speed at
    /// low torque) against the vehicle file's tire radius.
    #[serde(default)]
    pub rolling_radius: Vec<RollingRadiusReport>,
}

/// One fit run's rolling radius from its logs (`sandvib_ingest::quality::rolling_radius`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RollingRadiusReport {
    pub run: String,
    /// From the logs, m, and the grid points it is the median of.
    pub from_logs: f64,
    pub points: usize,
    /// The vehicle file's tire radius and its tolerance (1σ), m.
    pub file: f64,
    pub tolerance: f64,
    /// Whether they differ by more than the tolerance.
    pub differs: bool,
}

/// One vehicle value in `fit.json` (`sandvib_ident::estimates::VehicleEstimate`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VehicleValueReport {
    /// The parameter (SPEC §2) and its unit.
    pub name: String,
    pub unit: String,
    /// The fit runs whose vehicle files have this value.
    pub runs: Vec<String>,
    /// The vehicle file's value and its tolerance (1σ, in `unit`), and whether the file
    /// gave the tolerance (else the documented default).
    pub prior: f64,
    pub tolerance: f64,
    pub tolerance_from_file: bool,
    /// The value the fit used (the estimate, or the file's), its standard error and 95 %
    /// interval.
    pub estimate: f64,
    pub std_error: f64,
    pub ci95: [f64; 2],
    /// `determined by the data` (estimated, its tolerance a prior) or `held by its
    /// tolerance` (kept at the file's value, its tolerance carried into the intervals).
    pub status: String,
    /// The data's information about it over its tolerance's, with the model's parameters
    /// and the surface profiled out: estimated where at least
    /// `sandvib_ident::pem::vehicle::DETERMINED_RATIO` (100) and `information_ratio_given`
    /// at least `JOINTLY_DETERMINED_RATIO` (30).
    pub information_ratio: Option<f64>,
    /// The same with the estimated vehicle values of larger ratios profiled out too: what
    /// the data know of it beyond what those explain (the spring rate's is small where the
    /// sprung mass and the damper rate are estimated: the body knows `k₁/m₂` and `c₁/m₂`).
    pub information_ratio_given: Option<f64>,
}

/// Where one parameter's standard error comes from: the measurement noise and the surface,
/// and each vehicle value's tolerance (by name), each a standard error in the parameter's
/// unit; their squares add up to the square of the likelihood's standard error (before
/// an interval is widened for the static sinkage).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct UncertaintySources {
    pub from_data: f64,
    pub from_vehicle: BTreeMap<String, f64>,
}

/// The vehicle values and the uncertainty's sources of a fit, as `fit.json` has them.
fn vehicle_reports(
    res: &FitResult,
) -> (
    Vec<VehicleValueReport>,
    BTreeMap<String, UncertaintySources>,
) {
    let values = res
        .vehicle
        .iter()
        .map(|v| VehicleValueReport {
            name: v.name.to_string(),
            unit: ParamId::from_name(v.name)
                .map_or("", |id| id.info().unit)
                .to_string(),
            runs: v.runs.clone(),
            prior: v.prior,
            tolerance: v.tolerance,
            tolerance_from_file: v.tolerance_from_file,
            estimate: v.estimate,
            std_error: v.std_error,
            ci95: [v.ci95.0, v.ci95.1],
            status: match v.determined {
                true => "determined by the data",
                false => "held by its tolerance",
            }
            .to_string(),
            information_ratio: finite(v.information_ratio),
            information_ratio_given: finite(v.information_ratio_given),
        })
        .collect();
    let mut sources = BTreeMap::new();
    if let Some(parts) = &res.uncertainty_parts {
        for (i, name) in res.names.iter().enumerate() {
            sources.insert(
                name.to_string(),
                UncertaintySources {
                    from_data: parts.from_data[i],
                    from_vehicle: parts
                        .labels
                        .iter()
                        .zip(&parts.from_vehicle)
                        .map(|(l, row)| (l.clone(), row[i].abs()))
                        .collect(),
                },
            );
        }
    }
    (values, sources)
}

/// What [`FitReport::new`] needs besides the result.
#[derive(Debug)]
pub struct FitContext<'a> {
    /// The pipeline file, as the report names it.
    pub pipeline: String,
    pub settings: &'a FitSettings,
    /// The parameters the fit started from (the fixed ones are reported at these values).
    pub start: &'a Params,
    /// The fit runs' names, in the order of the result's fit percents.
    pub runs: Vec<String>,
    pub logs: BTreeMap<String, String>,
    pub wall_time_s: f64,
    pub data_quality: Vec<RunQuality>,
}

/// Every sand parameter: the free ones as estimated, the fixed ones at their start.
fn parameters(ctx: &FitContext<'_>, res: &FitResult) -> BTreeMap<String, ParameterEstimate> {
    let settings = ctx.settings;
    let mut parameters = BTreeMap::new();
    for (i, id) in settings.free.iter().enumerate() {
        let info = id.info();
        parameters.insert(
            info.name.to_string(),
            ParameterEstimate {
                ci95: finite_pair(res.ci95[i]),
                interval: res.interval.get(i).copied(),
                interval_std_error: res
                    .interval_std_error
                    .get(i)
                    .copied()
                    .flatten()
                    .and_then(finite),
                estimate: res.estimate[i],
                free: true,
                std_error: finite(res.std_error[i]),
                unit: info.unit.to_string(),
            },
        );
    }
    for id in ParamId::SAND {
        if !settings.free.contains(&id) {
            parameters.insert(
                id.name().to_string(),
                ParameterEstimate {
                    ci95: None,
                    interval: None,
                    interval_std_error: None,
                    estimate: ctx.start.get(id),
                    free: false,
                    std_error: None,
                    unit: id.info().unit.to_string(),
                },
            );
        }
    }
    parameters
}

impl FitReport {
    /// The report of a fit.
    pub fn new(ctx: &FitContext<'_>, res: &FitResult) -> FitReport {
        let settings = ctx.settings;
        let explained = res
            .pem
            .as_ref()
            .map_or_else(Vec::new, |p| crate::data_quality::explained(&p.innovations));
        let parameters = parameters(ctx, res);
        let (vehicle, uncertainty) = vehicle_reports(res);
        let names_to = |values: &[f64]| -> BTreeMap<String, f64> {
            settings
                .free
                .iter()
                .zip(values)
                .map(|(id, v)| (id.name().to_string(), *v))
                .collect()
        };
        let fit_percent = ctx
            .runs
            .iter()
            .zip(&res.fit_percent)
            .map(|(run, per)| {
                (
                    run.clone(),
                    settings
                        .channels
                        .iter()
                        .zip(per)
                        .map(|((c, _), v)| (c.clone(), v.and_then(finite)))
                        .collect(),
                )
            })
            .collect();
        FitReport {
            correlation: Correlation {
                matrix: res
                    .correlation
                    .iter()
                    .map(|row| row.iter().copied().map(finite).collect())
                    .collect(),
                names: res.names.iter().map(|n| n.to_string()).collect(),
            },
            cost: InitialFinal {
                last: res.cost_final,
                initial: res.cost_initial,
            },
            fit_percent,
            iterations: res.iterations,
            logs: ctx.logs.clone(),
            loss: format!("{:?}", settings.loss),
            method: res.method,
            parameters,
            pipeline: ctx.pipeline.clone(),
            prediction_error: res
                .pem
                .as_ref()
                .map(|r| PredictionErrorReport::of(r, &res.names)),
            simulations: res.simulations,
            starts: res
                .starts
                .iter()
                .map(|st| {
                    st.as_ref().map(|st| StartSummary {
                        cost_final: st.cost_final,
                        estimate: names_to(&st.estimate),
                        initial: names_to(&st.initial),
                        iterations: st.iterations,
                    })
                })
                .collect(),
            tool: crate::tool(),
            wall_time_s: ctx.wall_time_s,
            warnings: res
                .warnings
                .iter()
                .cloned()
                .chain(crate::data_quality::warnings(&ctx.data_quality, &explained))
                .collect(),
            data_quality: ctx.data_quality.clone(),
            explained,
            vehicle,
            uncertainty,
            rolling_radius: Vec::new(),
        }
    }

    /// `base` (a vehicle file's values) with the vehicle values this fit estimated where the
    /// file has the value the fit started from (the same car), and a sentence naming them
    /// for a calibration's provenance (empty when none applies): `synthesize --fit`
    /// designs on the estimated plant as `run` does.
    pub fn estimated_vehicle(&self, base: &Params) -> (Params, String) {
        let mut p = *base;
        let mut named = Vec::new();
        for v in self
            .vehicle
            .iter()
            .filter(|v| v.status == "determined by the data")
        {
            let Some(id) = ParamId::from_name(&v.name) else {
                continue;
            };
            if base.get(id) == v.prior && p.get(id) == v.prior && v.estimate != v.prior {
                p.set(id, v.estimate);
                named.push(format!(
                    "{} = {:.5e} (file {:.5e})",
                    v.name, v.estimate, v.prior
                ));
            }
        }
        let text = match named.is_empty() {
            true => String::new(),
            false => format!(
                "; vehicle values estimated from the logs: {}",
                named.join(", ")
            ),
        };
        (p, text)
    }

    /// Reads `fit.json`; `origin` names it in the error.
    pub fn from_json(text: &str, origin: &str) -> Result<FitReport, PipelineError> {
        serde_json::from_str(text).map_err(|source| PipelineError::Parse {
            origin: origin.to_string(),
            what: "fit.json",
            source,
        })
    }

    /// The provenance a calibration takes from this fit: every fitted log's hash and the
    /// fit percent of every run and channel (`run/channel`).
    ///
    /// With `min_fit_percent`, the calibration gate: a speed channel of a fit run below it
    /// is an error, because a controller designed from a model that does not follow the
    /// speeds would be tuned to the wrong mode. Body acceleration is not gated: most of it
    /// is the response to the unmeasured surface.
    pub fn provenance(
        &self,
        origin: &str,
        min_fit_percent: Option<f64>,
    ) -> Result<Provenance, PipelineError> {
        if let Some(e) = self.explained.iter().find(|e| e.score() > 1.0) {
            return Err(PipelineError::Unexplained {
                origin: origin.to_string(),
                run: e.run.clone(),
                channel: e.channel.clone(),
                std_ratio: e.std_ratio,
                ljung_box_ratio: e.ljung_box_ratio,
            });
        }
        let mut quality = BTreeMap::new();
        for (run, chans) in &self.fit_percent {
            for (ch, fp) in chans {
                let Some(fp) = *fp else { continue };
                if let Some(min) = min_fit_percent
                    && ch.ends_with("_speed")
                    && fp < min
                {
                    return Err(PipelineError::FitBelowGate {
                        origin: origin.to_string(),
                        run: run.clone(),
                        channel: ch.clone(),
                        fit_percent: fp,
                        min,
                    });
                }
                quality.insert(format!("{run}/{ch}"), fp);
            }
        }
        Ok((self.logs.clone(), quality))
    }
}

/// Spectral figures of one signal (SPEC §7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Spectral {
    /// RMS in the band `[f_p1/√2, f_p1·√2]`.
    pub band_rms: f64,
    /// Frequency of the largest PSD value in the peak range, Hz.
    pub peak_hz: Option<f64>,
}

impl From<&sandvib_ident::replay::SpectralFigures> for Spectral {
    fn from(f: &sandvib_ident::replay::SpectralFigures) -> Self {
        Spectral {
            band_rms: f.band_rms,
            peak_hz: f.peak_hz,
        }
    }
}

/// A signal's spectral figures: measured, simulated, and simulated through the sensor model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SignalFigures {
    pub measured: Spectral,
    pub simulated: Spectral,
    pub simulated_sensed: Spectral,
    pub unit: String,
}

/// One run in `validation.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunValidation {
    pub accel_body: SignalFigures,
    /// The band of the spectral figures, Hz.
    pub band_hz: [f64; 2],
    /// Where the calibration of a control-on run came from.
    pub calibration: Option<String>,
    pub control: Control,
    /// Fit percent of the whole-run simulation, per channel.
    pub fit_percent_free_run: BTreeMap<String, Option<f64>>,
    /// Fit percent over the windows, per channel (held-out runs only).
    pub fit_percent_windows: Option<BTreeMap<String, Option<f64>>>,
    pub role: Role,
    pub slip_speed: SignalFigures,
    /// Which surface the run was simulated on.
    pub surface: String,
    pub vehicle: String,
}

/// Body-acceleration and slip-speed figures of an on/off pair, dB.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Reduction {
    pub accel_body: Option<f64>,
    pub slip_speed: Option<f64>,
}

impl Reduction {
    pub fn of((body, slip): (f64, f64)) -> Self {
        Reduction {
            accel_body: finite(body),
            slip_speed: finite(slip),
        }
    }
}

/// One on/off pair in `validation.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PairReport {
    pub measured_db: Reduction,
    pub off: String,
    pub on: String,
    /// Simulated with the calibration just synthesized instead of the recorded one.
    pub predicted_db_new_calibration: Reduction,
    /// Simulated through the sensor model, as the measured figures are taken.
    pub simulated_db: Reduction,
    pub simulated_db_noise_free: Reduction,
}

/// `validation.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ValidationReport {
    /// The channels of the free runs' fit percents.
    pub channels: Vec<String>,
    pub pairs: Vec<PairReport>,
    /// Whether every verdict passed.
    pub passed: bool,
    pub pipeline: String,
    pub runs: BTreeMap<String, RunValidation>,
    /// The course's surface statistics the runs without a tracked surface were simulated on.
    #[schemars(with = "Option<serde_json::Value>")]
    pub surface: Option<SurfaceSpec>,
    pub tool: String,
    pub verdicts: Vec<Verdict>,
}

impl ValidationReport {
    /// Reads `validation.json`; `origin` names it in the error.
    pub fn from_json(text: &str, origin: &str) -> Result<ValidationReport, PipelineError> {
        serde_json::from_str(text).map_err(|source| PipelineError::Parse {
            origin: origin.to_string(),
            what: "validation.json",
            source,
        })
    }

    /// Puts `first` before the stage's own verdicts (the calibration's checks, which ran
    /// before validation) and sets `passed` from all of them.
    pub fn prepend_verdicts(&mut self, first: Vec<Verdict>) {
        let rest = std::mem::take(&mut self.verdicts);
        self.verdicts = first.into_iter().chain(rest).collect();
        self.passed = self.verdicts.iter().all(|v| v.passed);
    }
}

/// `summary.json`: what ran, when the logs were recorded, and how long each stage took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Summary {
    pub tool: String,
    pub pipeline: String,
    /// The earliest wall-clock start of any log (MCAP log time), ns since the Unix epoch;
    /// absent when every log is a CSV export counting from zero. `history` orders test days
    /// by it.
    pub logs_start_ns: Option<i64>,
    /// The same as ISO 8601 UTC.
    pub logs_start_utc: Option<String>,
    pub runs: Vec<RunSummary>,
    /// The `[[simulate]]` scenarios' results.
    pub simulations: Vec<ScenarioSummary>,
    /// Wall time per stage, s.
    pub stages_s: BTreeMap<String, f64>,
    pub total_s: f64,
}

impl Summary {
    /// Reads `summary.json`; `origin` names it in the error.
    pub fn from_json(text: &str, origin: &str) -> Result<Summary, PipelineError> {
        serde_json::from_str(text).map_err(|source| PipelineError::Parse {
            origin: origin.to_string(),
            what: "summary.json",
            source,
        })
    }
}

/// One ingested run in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunSummary {
    pub run: String,
    pub log: String,
    pub vehicle: String,
    pub role: Role,
    pub control: Control,
    pub calibration: Option<String>,
    /// The log's wall-clock start, ISO 8601 UTC (MCAP logs only).
    pub start_utc: Option<String>,
    pub duration_s: f64,
    pub samples: usize,
    pub signals: Vec<String>,
    pub warnings: Vec<Warning>,
    /// What ingest found in the run (masks, gaps, sorted and duplicate samples, files).
    #[serde(default)]
    pub data_quality: Option<RunQuality>,
}

/// One `[[simulate]]` scenario in `summary.json` (paper Fig. 10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ScenarioSummary {
    /// RMS of the body acceleration in the band around its peak, after a 2 s start-up.
    pub body_accel_band_rms_m_s2: Option<f64>,
    pub body_accel_peak_hz: Option<f64>,
    /// The trajectory CSV, beside summary.json.
    pub file: String,
    pub final_speed_m_s: Option<f64>,
    pub name: String,
    pub samples: usize,
    pub scenario: String,
    pub vehicle: String,
}
