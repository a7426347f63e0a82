//! The validation stage (SPEC §7): free runs of every measured run with the fitted model,
//! windowed fit percent of the held-out runs, spectra, the on/off reductions measured and
//! simulated, the reduction predicted with the new calibration, and a verdict per check
//! against the pipeline's `[validation]` thresholds.

use crate::config::{Control, PipelineFile, Role, RunEntry, ValidationConfig};
use crate::error::{Context, PipelineError, Result, identifying};
use crate::outputs::{
    PairReport, Reduction, RunValidation, SignalFigures, ValidationReport, finite,
};
use crate::progress::Obs;
use crate::stage::fit::FitStage;
use crate::verdict::{Check, Verdict};
use sandvib_calib::{Calibration, from_dcm, from_json};
use sandvib_ident::FitRun;
use sandvib_ident::output_error::{FitProblem, WindowSurface};
use sandvib_ident::pem::SurfaceTrack;
use sandvib_ident::replay::{
    ClosedLoop, FREE_RUN_CHANNELS, FreeRun, SpectralFigures, SpectralSettings, free_run,
    free_run_fit, measured_slip, reduction_db, sense,
};
use sandvib_ingest::Ingested;
use sandvib_model::{Gp, Params, Region, Surface, SurfaceSpec, Tolerances};
use std::collections::BTreeMap;

/// One measured run replayed with the fitted model.
#[derive(Debug)]
pub struct RunOutcome {
    pub name: String,
    pub index: usize,
    pub role: Role,
    pub control: Control,
    pub params: Params,
    pub free: FreeRun,
    pub spectral: SpectralSettings,
    pub body_measured: SpectralFigures,
    pub body_simulated: SpectralFigures,
    pub slip_measured: SpectralFigures,
    pub slip_simulated: SpectralFigures,
    /// The simulated signals through the virtual sensors ([`sense`]).
    pub body_sensed: SpectralFigures,
    pub slip_sensed: SpectralFigures,
    /// Where the run's calibration came from (on-runs).
    pub calibration_source: Option<String>,
}

/// An on-run and the off-run of the same scenario.
#[derive(Debug)]
pub struct PairOutcome {
    pub on: usize,
    pub off: usize,
    pub measured_db: (f64, f64),
    /// Simulated through the virtual sensors, as the measurement sees it.
    pub simulated_db: (f64, f64),
    /// Simulated, noise-free.
    pub simulated_noise_free_db: (f64, f64),
    /// Predicted with the new calibration, noise-free: the controller's physical effect.
    pub predicted_db: (f64, f64),
    /// The on-run's request through the new calibration.
    pub predicted: FreeRun,
}

/// What the validation stage hands on: the replayed runs and pairs for the report's
/// figures, and `validation.json`.
#[derive(Debug)]
pub struct Validation {
    pub runs: Vec<RunOutcome>,
    pub pairs: Vec<PairOutcome>,
    pub report: ValidationReport,
}

/// `f_p1` of a vehicle, Hz: the low pole pair of G_p in the non-linear region.
pub fn f_p1(p: &Params) -> Result<f64> {
    Ok(Gp::new(p, Region::NonLinear)?.factor()?.poles[0].freq_hz())
}

/// The calibration an on-run was recorded with: its MCAP attachment (a `.dcm` or `.json`
/// file), else the run's `calibration` entry.
fn recorded_calibration(
    file: &PipelineFile,
    entry: &RunEntry,
    ing: &Ingested,
) -> Result<(Calibration, String)> {
    for a in &ing.meta.attachments {
        let lower = a.name.to_ascii_lowercase();
        if !(lower.ends_with(".dcm") || lower.ends_with(".json")) {
            continue;
        }
        let origin = format!("{} (attachment `{}`)", entry.log, a.name);
        let text = std::str::from_utf8(&a.data)
            .map_err(|e| PipelineError::invalid(&origin, format!("not UTF-8 text: {e}")))?;
        let cal = if lower.ends_with(".json") {
            from_json(text, &origin)?
        } else {
            from_dcm(text, &origin)?
        };
        return Ok((cal, origin));
    }
    if let Some(c) = &entry.calibration {
        let path = file.resolve(c);
        return Ok((
            crate::inputs::load_calibration(&path)?,
            path.display().to_string(),
        ));
    }
    Err(PipelineError::invalid(
        file.origin(),
        format!(
            "run `{}` has control = \"on\" but its log carries no calibration attachment and its [[runs]] entry names no `calibration`",
            entry.name
        ),
    ))
}

/// The report figure that shows a run's time series: its off/on pair's, else its own.
pub fn run_figure(p: &crate::config::Pipeline, name: &str) -> String {
    p.runs
        .iter()
        .find_map(|r| {
            let off = r.off_run.as_ref()?;
            (r.name == name || off == name).then(|| format!("timeseries-{off}-{}", r.name))
        })
        .unwrap_or_else(|| format!("timeseries-{name}"))
}

/// The report figure with every run's spectrum and each pair's reductions.
pub const SPECTRA_FIGURE: &str = "spectra";

/// Checks the `[validation.sensors]` models.
fn check_sensors(file: &PipelineFile, cfg: &ValidationConfig) -> Result<()> {
    for (k, m) in &cfg.sensors {
        if !(m.sigma.is_finite() && m.sigma >= 0.0 && m.rate.is_finite() && m.rate > 0.0) {
            return Err(PipelineError::invalid(
                file.origin(),
                format!(
                    "[validation.sensors] `{k}`: sigma must be ≥ 0 and rate > 0, not sigma = {}, rate = {}",
                    m.sigma, m.rate
                ),
            ));
        }
        if !["accel_body", "wheel_speed", "vehicle_speed"].contains(&k.as_str()) {
            return Err(PipelineError::invalid(
                file.origin(),
                format!(
                    "[validation.sensors] `{k}`: only accel_body, wheel_speed and vehicle_speed have sensor models"
                ),
            ));
        }
    }
    Ok(())
}

/// The surfaces the runs are simulated on.
struct Surfaces {
    /// The course's statistics, for a run that is not replayed.
    spec: Option<SurfaceSpec>,
    course: Surface,
    /// Per run, the surface a prediction-error fit's filter estimated under it.
    replayed: Vec<Option<(Surface, SurfaceTrack)>>,
}

impl Surfaces {
    fn of(&self, i: usize) -> &Surface {
        self.replayed[i].as_ref().map_or(&self.course, |(s, _)| s)
    }

    fn label(&self, i: usize) -> &'static str {
        if self.replayed[i].is_some() {
            "estimated under the run"
        } else if self.spec.is_some() {
            "the course's statistics"
        } else {
            "flat"
        }
    }
}

/// The free runs' surface where a run is not replayed: the pipeline's
/// `[validation.surface]`, else the course a prediction-error fit estimated (its RMS and
/// band, ISO 8608 waviness), else flat. Measured on the open set's held-out run before the
/// replay: body-acceleration peak 3.09 Hz on a flat surface against 3.43 Hz measured,
/// 3.26 Hz on the fitted course.
///
/// After a prediction-error fit every run is replayed on the surface the filter estimated
/// under it (its own, not another realization of the course): with an in-band course the
/// measured body-acceleration peak and band RMS depend on the realization, so only the
/// replayed surface makes a run's simulated figures comparable with its measured ones. A
/// run the filter cannot track falls back to the course.
fn surfaces(
    file: &PipelineFile,
    cfg: &ValidationConfig,
    ingested: &[(String, Ingested)],
    params: &BTreeMap<String, Params>,
    fit: &FitStage,
    obs: &Obs,
) -> Result<Surfaces> {
    let p = &file.pipeline;
    let spec = cfg.surface.or_else(|| {
        fit.result.pem.as_ref().map(|pem| {
            SurfaceSpec::band(
                pem.surface_rms,
                pem.model.wavelength_min,
                pem.model.wavelength_max,
                1,
            )
        })
    });
    let course = match &spec {
        Some(spec) => Surface::new(spec)
            .context_of(|| format!("{}: the validation surface", file.origin()))?,
        None => Surface::flat(),
    };
    let replayed = match (&fit.pem, &fit.result.pem) {
        (Some(pem), Some(report)) => p
            .runs
            .iter()
            .zip(ingested)
            .map(|(entry, (_, ing))| {
                // At the fitted vehicle values: nothing is estimated here.
                let run = FitRun {
                    data: ing.run.clone(),
                    params: params[&entry.vehicle],
                    tolerances: Tolerances::exact(),
                };
                let track = sandvib_ident::pem::surface_track(
                    &run,
                    &fit.settings,
                    pem,
                    &fit.result.estimate,
                    &report.model,
                )
                .map_err(identifying("tracking the surface"))
                .and_then(|t| Ok((Surface::from_profile(&t.x, &t.h, 0.01)?, t)));
                match track {
                    Ok(s) => Some(s),
                    Err(e) => {
                        obs.warning(&format!(
                            "{}: not replayed on a tracked surface ({e}); the free run takes the course's statistics",
                            entry.name
                        ));
                        None
                    }
                }
            })
            .collect(),
        _ => (0..p.runs.len()).map(|_| None).collect(),
    };
    Ok(Surfaces {
        spec,
        course,
        replayed,
    })
}

/// Fit percent of a whole-run simulation, per channel.
type FreeRunFits = Vec<(&'static str, Option<f64>)>;

/// One run of the pipeline as the validation takes it.
#[derive(Debug, Clone, Copy)]
struct RunInput<'a> {
    /// Its position in the pipeline (which fixes its noise seeds).
    index: usize,
    entry: &'a RunEntry,
    ing: &'a Ingested,
    /// The fitted parameters of its vehicle.
    params: Params,
}

fn replay_run(
    file: &PipelineFile,
    cfg: &ValidationConfig,
    run: RunInput<'_>,
    surface: &Surface,
) -> Result<(RunOutcome, FreeRunFits)> {
    let RunInput {
        index: i,
        entry,
        ing,
        params: par,
    } = run;
    let d = &ing.run;
    let spectral = SpectralSettings {
        skip: cfg.skip,
        segment: cfg.welch_segment,
        peak_range: (1.0, 6.0),
        f_p1: f_p1(&par).context_of(|| format!("vehicle `{}`", entry.vehicle))?,
    };
    let (controller, source) = match entry.control {
        Control::Off => (None, None),
        Control::On => {
            let (cal, src) = recorded_calibration(file, entry, ing)?;
            let cl = ClosedLoop {
                coefficients: cal.coefficients,
                ts: cal.ts,
            };
            (Some(cl), Some(src))
        }
    };
    let free = free_run(&par, d, surface, controller.as_ref())
        .context_of(|| format!("free run of `{}`", entry.name))?;
    let fits = free_run_fit(d, &par, &free, cfg.skip)?;
    let body_meas = d.signal("accel_body").ok_or_else(|| {
        PipelineError::invalid(
            file.origin(),
            format!("run `{}` has no accel_body", entry.name),
        )
    })?;
    let slip_meas = measured_slip(d, &par)?;
    let sim = |ch: &str| free.channel(ch).expect("a free-run channel");
    // Each run and channel has its own noise seed, fixed by their positions.
    let sensed = |ch: &str, k: u64| match cfg.sensors.get(ch) {
        Some(s) => sense(sim(ch), d.rate, s, 1000 * i as u64 + k),
        None => sim(ch).to_vec(),
    };
    let body_sensed = sensed("accel_body", 1);
    let r = par.vehicle.tire_radius;
    let slip_sensed: Vec<f64> = sensed("wheel_speed", 2)
        .iter()
        .zip(sensed("vehicle_speed", 3))
        .map(|(w, v)| r * w - v)
        .collect();
    let outcome = RunOutcome {
        name: entry.name.clone(),
        index: i,
        role: entry.role,
        control: entry.control,
        params: par,
        body_measured: spectral.figures(body_meas, d.rate),
        body_simulated: spectral.figures(sim("accel_body"), d.rate),
        slip_measured: spectral.figures(&slip_meas, d.rate),
        slip_simulated: spectral.figures(sim("slip_speed"), d.rate),
        body_sensed: spectral.figures(&body_sensed, d.rate),
        slip_sensed: spectral.figures(&slip_sensed, d.rate),
        free,
        spectral,
        calibration_source: source,
    };
    Ok((outcome, fits))
}

/// The windowed fit percent of a held-out off-run, as the fit measures it (on the tracked
/// surface when there is one), per fit channel.
fn held_out_windows(
    fit: &FitStage,
    entry: &RunEntry,
    ing: &Ingested,
    par: Params,
    replayed: Option<&(Surface, SurfaceTrack)>,
) -> Result<BTreeMap<String, Option<f64>>> {
    let d = &ing.run;
    let settings = &fit.settings;
    let one = [FitRun {
        data: d.clone(),
        params: par,
        tolerances: Tolerances::exact(),
    }];
    let tracked = replayed.map(|(s, t)| WindowSurface {
        surface: s.clone(),
        distance: d.t.iter().map(|&ti| t.distance_at(ti)).collect(),
    });
    let what = || format!("windows of `{}`", entry.name);
    let problem = FitProblem::new(&one, settings)
        .map_err(identifying(what()))?
        .with_surfaces(vec![tracked]);
    let values: Vec<f64> = settings.free.iter().map(|id| par.get(*id)).collect();
    let fits = problem
        .window_fit_percent(&values)
        .map_err(identifying(what()))?;
    Ok(settings
        .channels
        .iter()
        .zip(fits)
        .map(|((ch, _), fp)| (ch.clone(), fp))
        .collect())
}

/// The verdicts of one run: held-out off-runs on their windowed speeds and their
/// body-acceleration peak, on-runs on their closed-loop speeds.
fn run_verdicts(
    file: &PipelineFile,
    cfg: &ValidationConfig,
    outcome: &RunOutcome,
    windows: &BTreeMap<String, Option<f64>>,
    fits: &[(&'static str, Option<f64>)],
) -> Vec<Verdict> {
    let name = &outcome.name;
    let figure = run_figure(&file.pipeline, name);
    let mut verdicts = Vec::new();
    for (ch, fp) in windows.iter().filter(|(ch, _)| ch.ends_with("_speed")) {
        let check = Check {
            figure: &figure,
            reasons: [
                "the fitted model follows the held-out run",
                "the fitted model does not follow a run it was not fitted to",
            ],
        };
        verdicts.push(check.at_least(
            format!("{name}: {ch} fit over windows"),
            fp.unwrap_or(f64::NEG_INFINITY),
            cfg.min_fit_percent,
            "%",
            2,
        ));
    }
    if !windows.is_empty() {
        let (fs, fm) = (
            outcome.body_simulated.peak_hz,
            outcome.body_measured.peak_hz,
        );
        let show = |f: Option<f64>| f.map_or("-".into(), |f| format!("{f:.2}"));
        let check = Check {
            figure: SPECTRA_FIGURE,
            reasons: [
                "the model vibrates at the measured frequency",
                "the simulated vibration frequency is off the measured one",
            ],
        };
        verdicts.push(check.within(
            format!("{name}: body-acceleration peak"),
            fs.zip(fm).map(|(a, b)| a - b),
            cfg.max_peak_error_hz,
            format!("simulated {} Hz, measured {} Hz", show(fs), show(fm)),
            "Hz",
        ));
    }
    if outcome.control == Control::On {
        for (ch, fp) in fits {
            if *ch == "motor_speed" || *ch == "wheel_speed" {
                let check = Check {
                    figure: &figure,
                    reasons: [
                        "the closed loop with the recorded calibration follows the run",
                        "the closed loop does not reproduce the run",
                    ],
                };
                verdicts.push(check.at_least(
                    format!("{name}: {ch} closed-loop fit"),
                    fp.unwrap_or(f64::NEG_INFINITY),
                    cfg.min_on_fit_percent,
                    "%",
                    2,
                ));
            }
        }
    }
    verdicts
}

/// One run in `validation.json`.
fn run_report(
    entry: &RunEntry,
    outcome: &RunOutcome,
    fits: &[(&'static str, Option<f64>)],
    windows: BTreeMap<String, Option<f64>>,
    surface: &str,
) -> RunValidation {
    let figures =
        |m: &SpectralFigures, s: &SpectralFigures, n: &SpectralFigures, unit: &str| SignalFigures {
            measured: m.into(),
            simulated: s.into(),
            simulated_sensed: n.into(),
            unit: unit.into(),
        };
    let band = outcome.spectral.band();
    RunValidation {
        accel_body: figures(
            &outcome.body_measured,
            &outcome.body_simulated,
            &outcome.body_sensed,
            "m/s^2",
        ),
        band_hz: [band.0, band.1],
        calibration: outcome.calibration_source.clone(),
        control: entry.control,
        fit_percent_free_run: fits
            .iter()
            .map(|(c, v)| ((*c).to_string(), v.and_then(finite)))
            .collect(),
        fit_percent_windows: (!windows.is_empty()).then_some(windows),
        role: entry.role,
        slip_speed: figures(
            &outcome.slip_measured,
            &outcome.slip_simulated,
            &outcome.slip_sensed,
            "m/s",
        ),
        surface: surface.into(),
        vehicle: entry.vehicle.clone(),
    }
}

/// The on/off pair of on-run `on_i`: measured, simulated and predicted reductions, and
/// their verdicts.
fn validate_pair(
    cfg: &ValidationConfig,
    (on_i, off_i): (usize, usize),
    runs: &[RunOutcome],
    ingested: &[(String, Ingested)],
    surface: &Surface,
    new_cal: &Calibration,
) -> Result<(PairOutcome, PairReport, Vec<Verdict>)> {
    let (on, off) = (&runs[on_i], &runs[off_i]);
    let measured_db = (
        reduction_db(off.body_measured.band_rms, on.body_measured.band_rms),
        reduction_db(off.slip_measured.band_rms, on.slip_measured.band_rms),
    );
    let simulated_db = (
        reduction_db(off.body_sensed.band_rms, on.body_sensed.band_rms),
        reduction_db(off.slip_sensed.band_rms, on.slip_sensed.band_rms),
    );
    let simulated_noise_free_db = (
        reduction_db(off.body_simulated.band_rms, on.body_simulated.band_rms),
        reduction_db(off.slip_simulated.band_rms, on.slip_simulated.band_rms),
    );
    let d = &ingested[on_i].1.run;
    let new_loop = ClosedLoop {
        coefficients: new_cal.coefficients,
        ts: new_cal.ts,
    };
    let predicted = free_run(&on.params, d, surface, Some(&new_loop))
        .context_of(|| format!("`{}` with the new calibration", on.name))?;
    let channel = |ch: &str| predicted.channel(ch).expect("a free-run channel");
    let pb = on.spectral.figures(channel("accel_body"), d.rate);
    let ps = on.spectral.figures(channel("slip_speed"), d.rate);
    let predicted_db = (
        reduction_db(off.body_simulated.band_rms, pb.band_rms),
        reduction_db(off.slip_simulated.band_rms, ps.band_rms),
    );
    let label = format!("{} vs {}", on.name, off.name);
    let mut verdicts = Vec::new();
    for (what, m, s) in [
        ("body acceleration", measured_db.0, simulated_db.0),
        ("slip speed", measured_db.1, simulated_db.1),
    ] {
        let check = Check {
            figure: SPECTRA_FIGURE,
            reasons: [
                "the model predicts the controller's effect as measured",
                "the model mispredicts what the recorded calibration did",
            ],
        };
        verdicts.push(check.within(
            format!("{label}: {what} reduction, measured vs simulated"),
            Some(m - s),
            cfg.max_reduction_mismatch_db,
            format!("measured {m:.1} dB, simulated {s:.1} dB"),
            "dB",
        ));
    }
    let check = Check {
        figure: SPECTRA_FIGURE,
        reasons: [
            "the new calibration suppresses the vibration",
            "the new calibration does not suppress the vibration enough",
        ],
    };
    for (what, v, min) in [
        (
            "body acceleration",
            predicted_db.0,
            cfg.min_body_reduction_db,
        ),
        ("slip speed", predicted_db.1, cfg.min_slip_reduction_db),
    ] {
        verdicts.push(check.at_least(
            format!("{label}: {what} reduction with the new calibration"),
            v,
            min,
            "dB",
            1,
        ));
    }
    let report = PairReport {
        measured_db: Reduction::of(measured_db),
        off: off.name.clone(),
        on: on.name.clone(),
        predicted_db_new_calibration: Reduction::of(predicted_db),
        simulated_db: Reduction::of(simulated_db),
        simulated_db_noise_free: Reduction::of(simulated_noise_free_db),
    };
    let outcome = PairOutcome {
        on: on_i,
        off: off_i,
        measured_db,
        simulated_db,
        simulated_noise_free_db,
        predicted_db,
        predicted,
    };
    Ok((outcome, report, verdicts))
}

/// One verdict per fit run of a prediction-error fit: the model explains the run (the fit
/// report's `explained`, [`crate::data_quality::explained`]); a run that fails names the
/// channel and both ratios.
fn explained_verdicts(fit: &FitStage) -> Vec<Verdict> {
    use crate::data_quality::{STD_RATIO_MAX, WHITENESS_RATIO_MAX};
    let check = Check {
        figure: "innovations",
        reasons: [
            "no channel's innovations stand out from the other fit runs'",
            "the model does not explain this run's channel as it explains the others': a fault the data checks did not find (or a run unlike the others); no calibration from this fit",
        ],
    };
    fit.report
        .explained
        .iter()
        .map(|e| {
            check.within(
                format!("the model explains fit run {}", e.run),
                Some(e.score()),
                1.0,
                format!(
                    "{}: innovations std {:.2} ({:.2}× the fit runs' median), Ljung–Box {:.0} ({:.1}×)",
                    e.channel, e.std, e.std_ratio, e.ljung_box, e.ljung_box_ratio
                ),
                &format!("(std ≤ {STD_RATIO_MAX}×, Ljung–Box ≤ {WHITENESS_RATIO_MAX}× the median)"),
            )
        })
        .collect()
}

/// The off-run of every on-run that names one, as `(on, off)` indices.
fn pairs_of(file: &PipelineFile) -> Result<Vec<(usize, usize)>> {
    let runs = &file.pipeline.runs;
    let mut pairs = Vec::new();
    for (on_i, entry) in runs.iter().enumerate() {
        let Some(off_name) = &entry.off_run else {
            continue;
        };
        let off_i = runs
            .iter()
            .position(|r| &r.name == off_name)
            .ok_or_else(|| {
                PipelineError::invalid(
                    file.origin(),
                    format!(
                        "run `{}` names off_run `{off_name}`, which is not a run",
                        entry.name
                    ),
                )
            })?;
        if entry.control != Control::On || runs[off_i].control != Control::Off {
            return Err(PipelineError::invalid(
                file.origin(),
                format!(
                    "run `{}` (control = on) must name an off-run as off_run, not `{off_name}`",
                    entry.name
                ),
            ));
        }
        pairs.push((on_i, off_i));
    }
    Ok(pairs)
}

/// Runs the validation stage: every run of the pipeline (`ingested`, in its order) with
/// the fitted `params` of its vehicle, and every on/off pair with `new_cal` too.
pub fn validate(
    file: &PipelineFile,
    ingested: &[(String, Ingested)],
    params: &BTreeMap<String, Params>,
    fit: &FitStage,
    new_cal: &Calibration,
    obs: &Obs,
) -> Result<Validation> {
    let p = &file.pipeline;
    let cfg = p.validation.clone().unwrap_or_default();
    check_sensors(file, &cfg)?;
    let pair_indices = pairs_of(file)?;
    let surfaces = surfaces(file, &cfg, ingested, params, fit, obs)?;
    let mut runs = Vec::new();
    let mut verdicts = explained_verdicts(fit);
    let mut runs_json = BTreeMap::new();
    let n = p.runs.len();
    let show = |f: Option<f64>| f.map_or("-".into(), |f| format!("{f:.2}"));
    for (i, (entry, (_, ing))) in p.runs.iter().zip(ingested).enumerate() {
        let par = params[&entry.vehicle];
        let input = RunInput {
            index: i,
            entry,
            ing,
            params: par,
        };
        let (outcome, fits) = replay_run(file, &cfg, input, surfaces.of(i))?;
        let windows = if entry.role == Role::Validate && entry.control == Control::Off {
            held_out_windows(fit, entry, ing, par, surfaces.replayed[i].as_ref())?
        } else {
            BTreeMap::new()
        };
        verdicts.extend(run_verdicts(file, &cfg, &outcome, &windows, &fits));
        runs_json.insert(
            entry.name.clone(),
            run_report(entry, &outcome, &fits, windows, surfaces.label(i)),
        );
        obs.note(&format!(
            "({}/{n}) {}: free run{}, body peak {} Hz measured, {} Hz simulated",
            i + 1,
            entry.name,
            if entry.control == Control::On {
                " in closed loop"
            } else {
                ""
            },
            show(outcome.body_measured.peak_hz),
            show(outcome.body_simulated.peak_hz),
        ));
        runs.push(outcome);
    }
    // On/off pairs: the same scenario driven with and without the controller.
    let mut pairs = Vec::new();
    let mut pairs_json = Vec::new();
    for (on_i, off_i) in pair_indices {
        let (outcome, report, checks) = validate_pair(
            &cfg,
            (on_i, off_i),
            &runs,
            ingested,
            surfaces.of(on_i),
            new_cal,
        )?;
        obs.note(&format!(
            "{} vs {}: body {:.1} dB measured, {:.1} dB simulated, {:.1} dB predicted with the new calibration",
            report.on, report.off, outcome.measured_db.0, outcome.simulated_db.0, outcome.predicted_db.0
        ));
        verdicts.extend(checks);
        pairs.push(outcome);
        pairs_json.push(report);
    }
    let report = ValidationReport {
        channels: FREE_RUN_CHANNELS.iter().map(|c| c.to_string()).collect(),
        pairs: pairs_json,
        passed: verdicts.iter().all(|v| v.passed),
        pipeline: file.origin(),
        runs: runs_json,
        surface: surfaces.spec,
        tool: crate::tool(),
        verdicts,
    };
    Ok(Validation {
        runs,
        pairs,
        report,
    })
}
