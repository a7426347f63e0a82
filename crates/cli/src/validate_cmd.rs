//! The validation stage of `sandvib run` (SPEC §7): free runs of every measured run with the
//! fitted model, windowed fit percent of the held-out runs, spectra, the on/off reductions
//! measured and simulated, the reduction predicted with the new calibration, and a verdict
//! per check against the pipeline's `[validation]` thresholds.

use crate::calib_cmd::load_calibration;
use crate::files::relative_to;
use crate::run::{Control, Pipeline, Role};
use anyhow::{Context, Result, bail};
use sandvib_calib::{Calibration, from_dcm, from_json};
use sandvib_ident::fit::{FitProblem, FitRun, WindowSurface};
use sandvib_ident::pem::SurfaceTrack;
use sandvib_ident::validate::{
    ClosedLoop, FREE_RUN_CHANNELS, FreeRun, SensorModel, SpectralFigures, SpectralSettings,
    free_run, free_run_fit, measured_slip, reduction_db, sense,
};
use sandvib_ingest::Ingested;
use sandvib_model::{Gp, Params, Region, Surface, SurfaceSpec};
use sandvib_report::Verdict;
use serde::Deserialize;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;

/// The pipeline's `[validation]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationConfig {
    /// The course's surface statistics for the free runs that are not replayed on a tracked
    /// surface (see the module docs of `sandvib_ident::validate`); none: the course a
    /// prediction-error fit estimated, else a flat surface.
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
    /// Sensor noise models (SI units) for `accel_body`, `wheel_speed` and `vehicle_speed`:
    /// simulated signals pass through them before a reduction is compared with a measured one.
    #[serde(default)]
    pub sensors: BTreeMap<String, SensorModel>,
    /// Start-up left out of spectra and free-run fit percents, s.
    #[serde(default = "default_skip")]
    pub skip: f64,
    /// Welch segment, samples.
    #[serde(default = "default_segment")]
    pub welch_segment: usize,
    /// Speeds of held-out off-runs, fit percent over the windows, at least.
    #[serde(default = "default_min_fit")]
    pub min_fit_percent: f64,
    /// Speeds of on-runs, fit percent of the closed-loop free run, at least.
    #[serde(default = "default_min_on_fit")]
    pub min_on_fit_percent: f64,
    /// Body-acceleration peak in 1–6 Hz, simulated vs measured, at most this far apart.
    #[serde(default = "default_peak")]
    pub max_peak_error_hz: f64,
    /// Reductions predicted with the new calibration, at least.
    #[serde(default = "default_body_db")]
    pub min_body_reduction_db: f64,
    #[serde(default = "default_slip_db")]
    pub min_slip_reduction_db: f64,
    /// Measured and simulated reductions of a pair, at most this far apart.
    #[serde(default = "default_mismatch")]
    pub max_reduction_mismatch_db: f64,
}

fn default_skip() -> f64 {
    2.0
}
fn default_segment() -> usize {
    4096
}
fn default_min_fit() -> f64 {
    90.0
}
fn default_min_on_fit() -> f64 {
    80.0
}
fn default_peak() -> f64 {
    0.2
}
fn default_body_db() -> f64 {
    6.0
}
fn default_slip_db() -> f64 {
    12.0
}
fn default_mismatch() -> f64 {
    3.0
}

impl Default for ValidationConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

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

#[derive(Debug)]
pub struct Validation {
    pub runs: Vec<RunOutcome>,
    pub pairs: Vec<PairOutcome>,
    pub verdicts: Vec<Verdict>,
    pub doc: serde_json::Value,
}

/// `f_p1` of a vehicle, Hz: the low pole pair of G_p in the non-linear region.
pub fn f_p1(p: &Params) -> Result<f64> {
    Ok(Gp::new(p, Region::NonLinear)?.factor()?.poles[0].freq_hz())
}

/// The calibration an on-run was recorded with: its MCAP attachment (a `.dcm` or `.json`
/// file), else the run's `calibration` entry.
fn recorded_calibration(
    pipeline_path: &Path,
    entry: &crate::run::RunEntry,
    ing: &Ingested,
) -> Result<(Calibration, String)> {
    for a in &ing.meta.attachments {
        let lower = a.name.to_ascii_lowercase();
        if !(lower.ends_with(".dcm") || lower.ends_with(".json")) {
            continue;
        }
        let origin = format!("{} (attachment `{}`)", entry.log, a.name);
        let text =
            std::str::from_utf8(&a.data).with_context(|| format!("{origin}: not UTF-8 text"))?;
        let cal = if lower.ends_with(".json") {
            from_json(text, &origin)?
        } else {
            from_dcm(text, &origin)?
        };
        return Ok((cal, origin));
    }
    if let Some(c) = &entry.calibration {
        let path = relative_to(pipeline_path, c);
        return Ok((load_calibration(&path)?, path.display().to_string()));
    }
    bail!(
        "run `{}` has control = \"on\" but its log carries no calibration attachment and its [[runs]] entry names no `calibration`",
        entry.name
    )
}

/// A verdict; `figure` is the report figure that shows what it measured.
fn pass(
    check: String,
    passed: bool,
    value: String,
    threshold: String,
    reason: String,
    figure: String,
) -> Verdict {
    Verdict {
        check,
        passed,
        value,
        threshold,
        reason,
        figure: Some(figure),
    }
}

/// The report figure that shows a run's time series: its off/on pair's, else its own.
pub fn run_figure(p: &Pipeline, name: &str) -> String {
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

/// The verdicts as `validation.json` lists them.
pub fn verdicts_json(verdicts: &[Verdict]) -> serde_json::Value {
    verdicts
        .iter()
        .map(|v| json!({"check": v.check, "passed": v.passed, "value": v.value, "threshold": v.threshold, "reason": v.reason, "figure": v.figure}))
        .collect::<Vec<_>>()
        .into()
}

/// Runs the validation stage.
pub fn validate(
    pipeline_path: &Path,
    p: &Pipeline,
    ingested: &[(String, Ingested)],
    params: &BTreeMap<String, Params>,
    fit: &crate::fit_cmd::FitStage,
    new_cal: &Calibration,
) -> Result<Validation> {
    let cfg = p.validation.clone().unwrap_or_default();
    for (k, m) in &cfg.sensors {
        if !(m.sigma.is_finite() && m.sigma >= 0.0 && m.rate.is_finite() && m.rate > 0.0) {
            bail!(
                "{}: [validation.sensors] `{k}`: sigma must be ≥ 0 and rate > 0, not sigma = {}, rate = {}",
                pipeline_path.display(),
                m.sigma,
                m.rate
            );
        }
        if !["accel_body", "wheel_speed", "vehicle_speed"].contains(&k.as_str()) {
            bail!(
                "{}: [validation.sensors] `{k}`: only accel_body, wheel_speed and vehicle_speed have sensor models",
                pipeline_path.display()
            );
        }
    }
    // The free runs' surface where a run is not replayed (below): the pipeline's
    // `[validation.surface]`, else the course a prediction-error fit estimated (its RMS and
    // band, ISO 8608 waviness), else flat. Measured on the open set's held-out run before the
    // replay: body-acceleration peak 3.09 Hz on a flat surface against 3.43 Hz measured,
    // 3.26 Hz on the fitted course.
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
    let surface = match &spec {
        Some(spec) => Surface::new(spec)
            .with_context(|| format!("{}: the validation surface", pipeline_path.display()))?,
        None => Surface::flat(),
    };
    let fit_settings = &fit.settings;
    // After a prediction-error fit every run is replayed on the surface the filter estimated
    // under it (its own, not another realization of the course): with an in-band course the
    // measured body-acceleration peak and band RMS depend on the realization, so only the
    // replayed surface makes a run's simulated figures comparable with its measured ones.
    // A run the filter cannot track falls back to `surface`.
    let replayed: Vec<Option<(Surface, SurfaceTrack)>> = match (&fit.pem, &fit.result.pem) {
        (Some(pem), Some(report)) => p
            .runs
            .iter()
            .zip(ingested)
            .map(|(entry, (_, ing))| {
                let run = FitRun {
                    data: ing.run.clone(),
                    params: params[&entry.vehicle],
                };
                let track = sandvib_ident::pem::surface_track(
                    &run,
                    fit_settings,
                    pem,
                    &fit.result.estimate,
                    &report.model,
                )
                .map_err(|e| anyhow::anyhow!("{e:#}"))
                .and_then(|t| Ok((Surface::from_profile(&t.x, &t.h, 0.01)?, t)));
                match track {
                    Ok(s) => Some(s),
                    Err(e) => {
                        eprintln!(
                            "  {}: not replayed on a tracked surface ({e:#}); the free run takes the course's statistics",
                            entry.name
                        );
                        None
                    }
                }
            })
            .collect(),
        _ => vec![None; p.runs.len()],
    };
    let surface_of = |i: usize| replayed[i].as_ref().map_or(&surface, |(s, _)| s);
    let mut runs = Vec::new();
    let mut verdicts = Vec::new();
    let mut runs_json = serde_json::Map::new();
    let n = p.runs.len();
    for (i, (entry, (_, ing))) in p.runs.iter().zip(ingested).enumerate() {
        let d = &ing.run;
        let par = params[&entry.vehicle];
        let spectral = SpectralSettings {
            skip: cfg.skip,
            segment: cfg.welch_segment,
            peak_range: (1.0, 6.0),
            f_p1: f_p1(&par).with_context(|| format!("vehicle `{}`", entry.vehicle))?,
        };
        let (controller, source) = match entry.control {
            Control::Off => (None, None),
            Control::On => {
                let (cal, src) = recorded_calibration(pipeline_path, entry, ing)?;
                (
                    Some(ClosedLoop {
                        coefficients: cal.coefficients,
                        ts: cal.ts,
                    }),
                    Some(src),
                )
            }
        };
        let free = free_run(&par, d, surface_of(i), controller.as_ref())
            .with_context(|| format!("free run of `{}`", entry.name))?;
        let fits = free_run_fit(d, &par, &free, cfg.skip)?;
        let body_meas = d
            .signal("accel_body")
            .with_context(|| format!("run `{}` has no accel_body", entry.name))?;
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
        // Windowed fit percent, as the fit measures it, for held-out off-runs.
        let mut windows = serde_json::Map::new();
        if entry.role == Role::Validate && entry.control == Control::Off {
            let one = [FitRun {
                data: d.clone(),
                params: par,
            }];
            // On the tracked surface, as the fit's own fit percent is measured.
            let tracked = replayed[i].as_ref().map(|(s, t)| WindowSurface {
                surface: s.clone(),
                distance: d.t.iter().map(|&ti| t.distance_at(ti)).collect(),
            });
            let problem = FitProblem::new(&one, fit_settings)
                .map_err(|e| anyhow::anyhow!("{e:#}"))
                .with_context(|| format!("windows of `{}`", entry.name))?
                .with_surfaces(vec![tracked]);
            let mut rec = Vec::new();
            let values: Vec<f64> = fit_settings.free.iter().map(|id| par.get(*id)).collect();
            problem
                .evaluate(&values, Some(&mut rec))
                .map_err(|e| anyhow::anyhow!("{e:#}"))
                .with_context(|| format!("windows of `{}`", entry.name))?;
            for (c, (ch, _)) in fit_settings.channels.iter().enumerate() {
                let fp = rec
                    .first()
                    .and_then(|r| r.get(c))
                    .and_then(|(m, s)| sandvib_model::signal::fit_percent(m, s));
                windows.insert(ch.clone(), json!(fp));
                if ch.ends_with("_speed") {
                    let v = fp.unwrap_or(f64::NEG_INFINITY);
                    verdicts.push(pass(
                        format!("{}: {ch} fit over windows", entry.name),
                        v >= cfg.min_fit_percent,
                        format!("{v:.2} %"),
                        format!("≥ {} %", cfg.min_fit_percent),
                        if v >= cfg.min_fit_percent {
                            "the fitted model follows the held-out run".into()
                        } else {
                            "the fitted model does not follow a run it was not fitted to".into()
                        },
                        run_figure(p, &entry.name),
                    ));
                }
            }
            let (fs, fm) = (
                outcome.body_simulated.peak_hz,
                outcome.body_measured.peak_hz,
            );
            let err = match (fs, fm) {
                (Some(a), Some(b)) => (a - b).abs(),
                _ => f64::INFINITY,
            };
            verdicts.push(pass(
                format!("{}: body-acceleration peak", entry.name),
                err <= cfg.max_peak_error_hz,
                format!(
                    "simulated {} Hz, measured {} Hz",
                    fs.map_or("-".into(), |f| format!("{f:.2}")),
                    fm.map_or("-".into(), |f| format!("{f:.2}"))
                ),
                format!("within {} Hz", cfg.max_peak_error_hz),
                if err <= cfg.max_peak_error_hz {
                    "the model vibrates at the measured frequency".into()
                } else {
                    "the simulated vibration frequency is off the measured one".into()
                },
                SPECTRA_FIGURE.into(),
            ));
        }
        if entry.control == Control::On {
            for (ch, fp) in &fits {
                if *ch == "motor_speed" || *ch == "wheel_speed" {
                    let v = fp.unwrap_or(f64::NEG_INFINITY);
                    verdicts.push(pass(
                        format!("{}: {ch} closed-loop fit", entry.name),
                        v >= cfg.min_on_fit_percent,
                        format!("{v:.2} %"),
                        format!("≥ {} %", cfg.min_on_fit_percent),
                        if v >= cfg.min_on_fit_percent {
                            "the closed loop with the recorded calibration follows the run".into()
                        } else {
                            "the closed loop does not reproduce the run".into()
                        },
                        run_figure(p, &entry.name),
                    ));
                }
            }
        }
        let figures = |f: &SpectralFigures| json!({"peak_hz": f.peak_hz, "band_rms": f.band_rms});
        runs_json.insert(
            entry.name.clone(),
            json!({
                "role": entry.role, "control": entry.control, "vehicle": entry.vehicle,
                "calibration": outcome.calibration_source,
                "surface": if replayed[i].is_some() { "estimated under the run" } else if spec.is_some() { "the course's statistics" } else { "flat" },
                "fit_percent_free_run": fits.iter().map(|(c, v)| ((*c).to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "fit_percent_windows": if windows.is_empty() { serde_json::Value::Null } else { windows.into() },
                "band_hz": [outcome.spectral.band().0, outcome.spectral.band().1],
                "accel_body": {"measured": figures(&outcome.body_measured), "simulated": figures(&outcome.body_simulated), "simulated_sensed": figures(&outcome.body_sensed), "unit": "m/s^2"},
                "slip_speed": {"measured": figures(&outcome.slip_measured), "simulated": figures(&outcome.slip_simulated), "simulated_sensed": figures(&outcome.slip_sensed), "unit": "m/s"},
            }),
        );
        eprintln!(
            "  ({}/{n}) {}: free run{}, body peak {} Hz measured, {} Hz simulated",
            i + 1,
            entry.name,
            if entry.control == Control::On {
                " in closed loop"
            } else {
                ""
            },
            outcome
                .body_measured
                .peak_hz
                .map_or("-".into(), |f| format!("{f:.2}")),
            outcome
                .body_simulated
                .peak_hz
                .map_or("-".into(), |f| format!("{f:.2}")),
        );
        runs.push(outcome);
    }

    // On/off pairs: the same scenario driven with and without the controller.
    let mut pairs = Vec::new();
    let mut pairs_json = Vec::new();
    for (on_i, entry) in p.runs.iter().enumerate() {
        let Some(off_name) = &entry.off_run else {
            continue;
        };
        let off_i = p
            .runs
            .iter()
            .position(|r| &r.name == off_name)
            .with_context(|| {
                format!(
                    "{}: run `{}` names off_run `{off_name}`, which is not a run",
                    pipeline_path.display(),
                    entry.name
                )
            })?;
        if entry.control != Control::On || p.runs[off_i].control != Control::Off {
            bail!(
                "{}: run `{}` (control = on) must name an off-run as off_run, not `{off_name}`",
                pipeline_path.display(),
                entry.name
            );
        }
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
        let predicted = free_run(
            &on.params,
            d,
            surface_of(on_i),
            Some(&ClosedLoop {
                coefficients: new_cal.coefficients,
                ts: new_cal.ts,
            }),
        )
        .with_context(|| format!("`{}` with the new calibration", entry.name))?;
        let pb = on
            .spectral
            .figures(predicted.channel("accel_body").expect("channel"), d.rate);
        let ps = on
            .spectral
            .figures(predicted.channel("slip_speed").expect("channel"), d.rate);
        let predicted_db = (
            reduction_db(off.body_simulated.band_rms, pb.band_rms),
            reduction_db(off.slip_simulated.band_rms, ps.band_rms),
        );
        let label = format!("{} vs {}", entry.name, off_name);
        for (what, m, s) in [
            ("body acceleration", measured_db.0, simulated_db.0),
            ("slip speed", measured_db.1, simulated_db.1),
        ] {
            let gap = (m - s).abs();
            let ok = gap <= cfg.max_reduction_mismatch_db;
            verdicts.push(pass(
                format!("{label}: {what} reduction, measured vs simulated"),
                ok,
                format!("measured {m:.1} dB, simulated {s:.1} dB"),
                format!("within {} dB", cfg.max_reduction_mismatch_db),
                if ok {
                    "the model predicts the controller's effect as measured".into()
                } else {
                    "the model mispredicts what the recorded calibration did".into()
                },
                SPECTRA_FIGURE.into(),
            ));
        }
        for (what, v, min) in [
            (
                "body acceleration",
                predicted_db.0,
                cfg.min_body_reduction_db,
            ),
            ("slip speed", predicted_db.1, cfg.min_slip_reduction_db),
        ] {
            let ok = v >= min;
            verdicts.push(pass(
                format!("{label}: {what} reduction with the new calibration"),
                ok,
                format!("{v:.1} dB"),
                format!("≥ {min} dB"),
                if ok {
                    "the new calibration suppresses the vibration".into()
                } else {
                    "the new calibration does not suppress the vibration enough".into()
                },
                SPECTRA_FIGURE.into(),
            ));
        }
        pairs_json.push(json!({
            "on": entry.name, "off": off_name,
            "measured_db": {"accel_body": measured_db.0, "slip_speed": measured_db.1},
            "simulated_db": {"accel_body": simulated_db.0, "slip_speed": simulated_db.1},
            "simulated_db_noise_free": {"accel_body": simulated_noise_free_db.0, "slip_speed": simulated_noise_free_db.1},
            "predicted_db_new_calibration": {"accel_body": predicted_db.0, "slip_speed": predicted_db.1},
        }));
        eprintln!(
            "  {label}: body {:.1} dB measured, {:.1} dB simulated, {:.1} dB predicted with the new calibration",
            measured_db.0, simulated_db.0, predicted_db.0
        );
        pairs.push(PairOutcome {
            on: on_i,
            off: off_i,
            measured_db,
            simulated_db,
            simulated_noise_free_db,
            predicted_db,
            predicted,
        });
    }
    let passed = verdicts.iter().all(|v| v.passed);
    let doc = json!({
        "tool": format!("sandvib {}", env!("CARGO_PKG_VERSION")),
        "pipeline": pipeline_path.display().to_string(),
        "surface": spec,
        "channels": FREE_RUN_CHANNELS,
        "runs": runs_json,
        "pairs": pairs_json,
        "verdicts": verdicts_json(&verdicts),
        "passed": passed,
    });
    Ok(Validation {
        runs,
        pairs,
        verdicts,
        doc,
    })
}
