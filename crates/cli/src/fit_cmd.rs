//! `sandvib fit`: the sand and traction parameters from a pipeline's fit runs.

use crate::files::{load_params, relative_to, write_atomic};
use crate::run::{Pipeline, Role, ingest_runs, load, prepare_out_dir};
use anyhow::{Context, Result, bail};
use sandvib_ident::fit::{
    FitResult, FitRun, FitSettings, Loss, Method, Progress, fit_with_progress,
};
use sandvib_ident::pem::{PemSettings, SurfaceModel};
use sandvib_ingest::Ingested;
use sandvib_model::{ParamId, Params};
use serde::Deserialize;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;

/// The pipeline's `[fit]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitConfig {
    /// Free parameters (SPEC §2 names); default: the seven sand and traction parameters.
    #[serde(default = "default_free")]
    pub free: Vec<String>,
    /// Starting values by name; default: the pipeline's sand file and the vehicle files.
    #[serde(default)]
    pub initial: BTreeMap<String, f64>,
    /// Bounds by name, `[low, high]`; default: a factor of 20 either side of the start,
    /// within the parameter's plausible range.
    #[serde(default)]
    pub bounds: BTreeMap<String, [f64; 2]>,
    /// Window length and burn-in, s.
    #[serde(default = "default_window")]
    pub window: f64,
    #[serde(default = "default_burn_in")]
    pub burn_in: f64,
    /// Rate at which residuals are taken, Hz.
    #[serde(default = "default_residual_rate")]
    pub residual_rate: f64,
    /// Compared channels and their weights.
    #[serde(default = "default_channels")]
    pub channels: BTreeMap<String, f64>,
    #[serde(default = "default_iters")]
    pub max_iterations: u64,
    /// `"linear"` (least squares), `"huber"` or `"soft_l1"`.
    #[serde(default)]
    pub loss: LossKind,
    /// Scaled residual at which a robust loss turns linear, in units of the channel's scale
    /// (its standard deviation over the fit runs): the default 0.1 treats a sample more than
    /// a tenth of the channel's spread off the model as an outlier; the sample fit's typical
    /// residual is about 0.01.
    #[serde(default = "default_loss_scale")]
    pub loss_scale: f64,
    /// Starting points of the multi-start fit; the first is `initial`.
    #[serde(default = "default_starts")]
    pub starts: usize,
    /// `"prediction_error"` (default: maximum likelihood with an extended Kalman filter
    /// that tracks the unmeasured surface) or `"output_error"` (the windowed fit).
    #[serde(default)]
    pub method: Method,
    /// The surface model of the prediction-error fit.
    #[serde(default)]
    pub surface: SurfaceConfig,
    /// Measurement noise (1σ, SI units) per channel for the prediction-error fit; a channel
    /// not listed here takes `[validation.sensors]`'s sigma, else is estimated from its
    /// samples. `motor_torque` is the input's noise.
    #[serde(default)]
    pub noise: BTreeMap<String, f64>,
    /// Channels in the likelihood (default: every one of motor, wheel and vehicle speed,
    /// body and tire acceleration that a run has).
    #[serde(default = "default_likelihood_channels")]
    pub likelihood_channels: Vec<String>,
    /// Block length of the robust covariance, s.
    #[serde(default = "default_block")]
    pub block: f64,
}

/// `[fit.surface]`: the surface model of the prediction-error fit (module docs of
/// `sandvib_ident::pem`).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceConfig {
    /// Starting RMS of the surface height, m.
    #[serde(default = "default_surface_rms")]
    pub rms: f64,
    #[serde(default = "default_true")]
    pub rms_free: bool,
    /// Starting corner wavelength of the model's low-pass (at shorter wavelengths the
    /// model's surface has little height), m; estimated unless `wavelength_min_free = false`.
    #[serde(default = "default_wl_min")]
    pub wavelength_min: f64,
    #[serde(default = "default_true")]
    pub wavelength_min_free: bool,
    /// The longest wavelength (the corner of the process and of the high-pass), m;
    /// estimated when `wavelength_max_free = true`.
    #[serde(default = "default_wl_max")]
    pub wavelength_max: f64,
    #[serde(default)]
    pub wavelength_max_free: bool,
}

impl Default for SurfaceConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

fn default_surface_rms() -> f64 {
    0.004
}
fn default_true() -> bool {
    true
}
// On the open set the estimated corner was 2.3–2.7 m; a start near it saves iterations.
fn default_wl_min() -> f64 {
    2.0
}
/// 6 m, measured: on the open set (independent data, runs 01–04) the likelihood prefers it
/// to 10 m by 132 (NLL 5.6554e4 against 5.6686e4) and a1 moves from −2.7 % to −0.9 %; on
/// generated test days (`examples/coverage`, 20 days) a1's median error falls from 13.5 %
/// to 4.3 % and its interval holds the truth on 17 of 20 days instead of 2.
fn default_wl_max() -> f64 {
    6.0
}
fn default_block() -> f64 {
    1.0
}
fn default_likelihood_channels() -> Vec<String> {
    sandvib_ident::pem::CHANNELS
        .iter()
        .map(|c| c.to_string())
        .collect()
}

#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case")]
pub enum LossKind {
    #[default]
    Linear,
    Huber,
    SoftL1,
}

fn default_loss_scale() -> f64 {
    0.1
}
fn default_starts() -> usize {
    1
}

fn default_free() -> Vec<String> {
    ParamId::SAND.iter().map(|p| p.name().to_string()).collect()
}
// On the sample runs 4 s windows with a 1.5 s burn-in put every truth inside its 95 %
// interval; 2–3 s windows biased e0, k_slip and tau_kt by 2–8 % beyond their intervals.
fn default_window() -> f64 {
    4.0
}
fn default_burn_in() -> f64 {
    1.5
}
fn default_residual_rate() -> f64 {
    100.0
}
fn default_channels() -> BTreeMap<String, f64> {
    BTreeMap::from([
        ("motor_speed".into(), 1.0),
        ("wheel_speed".into(), 1.0),
        ("vehicle_speed".into(), 1.0),
        // The body acceleration is mostly the response to the unmeasured surface: a low
        // weight keeps it from dominating (SPEC §6).
        ("accel_body".into(), 0.2),
    ])
}
// From the recovery test's starting point (factors 0.5–1.8 off the truth) the sample fit
// converges in about 45 iterations.
fn default_iters() -> u64 {
    60
}

impl Default for FitConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

/// Builds the solver settings from the `[fit]` table and the starting parameters.
pub fn settings(cfg: &FitConfig, start: &Params, origin: &str) -> Result<FitSettings> {
    let mut free = Vec::new();
    let (mut initial, mut lower, mut upper) = (Vec::new(), Vec::new(), Vec::new());
    for name in &cfg.free {
        let id = ParamId::from_name(name)
            .with_context(|| format!("{origin}: [fit] free: unknown parameter `{name}`"))?;
        let info = id.info();
        let x0 = cfg.initial.get(name).copied().unwrap_or(start.get(id));
        let [lo, hi] = cfg
            .bounds
            .get(name)
            .copied()
            .unwrap_or([(x0 / 20.0).max(info.min), (x0 * 20.0).min(info.max)]);
        if !(lo.is_finite() && hi.is_finite() && lo < hi && (lo..=hi).contains(&x0)) {
            bail!("{origin}: [fit] `{name}`: start {x0} must lie in bounds [{lo}, {hi}]");
        }
        if info.positive && lo <= 0.0 {
            bail!("{origin}: [fit] `{name}`: bounds must be positive (it is fitted in log space)");
        }
        free.push(id);
        initial.push(x0);
        lower.push(lo);
        upper.push(hi);
    }
    if !(cfg.burn_in >= 0.0 && cfg.window > cfg.burn_in) {
        bail!(
            "{origin}: [fit] window ({} s) must be longer than burn_in ({} s)",
            cfg.window,
            cfg.burn_in
        );
    }
    if !(cfg.loss_scale.is_finite() && cfg.loss_scale > 0.0) {
        bail!(
            "{origin}: [fit] loss_scale must be positive, not {}",
            cfg.loss_scale
        );
    }
    if !(1..=64).contains(&cfg.starts) {
        bail!(
            "{origin}: [fit] starts must be between 1 and 64, not {}",
            cfg.starts
        );
    }
    let loss = match cfg.loss {
        LossKind::Linear => Loss::Linear,
        LossKind::Huber => Loss::Huber(cfg.loss_scale),
        LossKind::SoftL1 => Loss::SoftL1(cfg.loss_scale),
    };
    Ok(FitSettings {
        loss,
        starts: cfg.starts,
        free,
        initial,
        lower,
        upper,
        window: cfg.window,
        burn_in: cfg.burn_in,
        residual_rate: cfg.residual_rate,
        channels: cfg.channels.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        max_iters: cfg.max_iterations,
    })
}

/// The prediction-error settings from the `[fit]` table, with noise from
/// `[validation.sensors]` where `[fit.noise]` does not give it.
pub fn pem_settings(cfg: &FitConfig, p: &Pipeline, origin: &str) -> Result<PemSettings> {
    let mut noise: Vec<(String, f64)> = cfg.noise.iter().map(|(k, v)| (k.clone(), *v)).collect();
    if let Some(v) = &p.validation {
        for (ch, m) in &v.sensors {
            if !cfg.noise.contains_key(ch) {
                noise.push((ch.clone(), m.sigma));
            }
        }
    }
    for (ch, v) in &noise {
        if !(v.is_finite() && *v > 0.0) {
            bail!("{origin}: [fit.noise] `{ch}`: the noise must be positive, not {v}");
        }
        if ch != "motor_torque" && !sandvib_ident::pem::CHANNELS.contains(&ch.as_str()) {
            bail!(
                "{origin}: [fit.noise] `{ch}`: not a measured output (one of {:?} or motor_torque)",
                sandvib_ident::pem::CHANNELS
            );
        }
    }
    for ch in &cfg.likelihood_channels {
        if !sandvib_ident::pem::CHANNELS.contains(&ch.as_str()) {
            bail!(
                "{origin}: [fit] likelihood_channels: `{ch}` is not one of {:?}",
                sandvib_ident::pem::CHANNELS
            );
        }
    }
    let sf = &cfg.surface;
    if !(sf.rms > 0.0 && sf.rms < 0.1) {
        bail!(
            "{origin}: [fit.surface] rms = {} m must be in (0, 0.1) m",
            sf.rms
        );
    }
    if !(sf.wavelength_min > 0.0 && sf.wavelength_max > 2.0 * sf.wavelength_min) {
        bail!(
            "{origin}: [fit.surface] wavelength_min = {} m must be positive and below half of wavelength_max = {} m",
            sf.wavelength_min,
            sf.wavelength_max
        );
    }
    if !(cfg.block.is_finite() && cfg.block > 0.0) {
        bail!("{origin}: [fit] block = {} s must be positive", cfg.block);
    }
    Ok(PemSettings {
        surface: SurfaceModel {
            rms: sf.rms,
            rms_free: sf.rms_free,
            wavelength_min: sf.wavelength_min,
            wavelength_min_free: sf.wavelength_min_free,
            wavelength_max: sf.wavelength_max,
            wavelength_max_free: sf.wavelength_max_free,
        },
        channels: cfg.likelihood_channels.clone(),
        noise,
        block: cfg.block,
        burn_in: 0.2,
    })
}

/// Values of the free parameters as an object keyed by name.
fn names_to(settings: &FitSettings, values: &[f64]) -> serde_json::Value {
    settings
        .free
        .iter()
        .zip(values)
        .map(|(id, v)| (id.name().to_string(), json!(v)))
        .collect::<serde_json::Map<_, _>>()
        .into()
}

/// `fit.json`'s `prediction_error` object: the surface, the noise used and the innovation
/// statistics.
fn pem_json(r: &sandvib_ident::pem::PemReport) -> serde_json::Value {
    json!({
        "surface": {
            "rms": r.surface_rms,
            "rms_ci95": r.surface_rms_ci95.map(|(a, b)| [a, b]),
            "wavelength_min": r.model.wavelength_min,
            "wavelength_max": r.model.wavelength_max,
        },
        "torque_noise": r.torque_noise,
        "negative_log_likelihood": {"initial": r.nll_initial, "final": r.nll_final},
        "std_error_fisher": r.std_error_fisher,
        "innovations": r.innovations.iter().map(|s| json!({
            "run": s.run,
            "channel": s.channel,
            "noise": s.noise,
            "noise_estimated": s.noise_estimated,
            "samples": s.normalized.len(),
            "mean": s.mean,
            "std": s.std,
            "lag1": s.lag1,
            "ljung_box": s.ljung_box,
            "lags": s.lags,
            "p_value": s.p_value,
            "white": s.p_value >= 0.01,
        })).collect::<Vec<_>>(),
    })
}

/// One line per solver iteration on stderr, so a long fit shows that it moves.
fn print_progress(p: &Progress) {
    let start = if p.starts > 1 {
        format!("start {}/{} ", p.start + 1, p.starts)
    } else {
        String::new()
    };
    eprintln!(
        "  {start}iteration {:>3}  cost {:.6e}  step {:.3e}",
        p.iteration, p.cost, p.step
    );
}

/// What the fit stage hands on: the fitted values and everything `fit.json` says.
#[derive(Debug)]
pub struct FitStage {
    pub settings: FitSettings,
    /// The prediction-error settings, when that was the method.
    pub pem: Option<PemSettings>,
    pub result: FitResult,
    pub runs: Vec<FitRun>,
    pub doc: serde_json::Value,
}

impl FitStage {
    /// `base` with the fitted values put in.
    pub fn apply(&self, base: &Params) -> Params {
        let mut p = *base;
        for (id, v) in self.settings.free.iter().zip(&self.result.estimate) {
            p.set(*id, *v);
        }
        p
    }
}

pub fn run(pipeline_path: &Path, out: &Path, force: bool) -> Result<()> {
    let p = load(pipeline_path)?;
    prepare_out_dir(out, force)?;
    eprintln!("[1/2] ingesting {} run(s)", p.runs.len());
    let ingested = ingest_runs(pipeline_path, &p)?;
    eprint!("[2/2] ");
    fit_stage(pipeline_path, &p, &ingested, out)?;
    Ok(())
}

/// Fits the pipeline's fit runs and writes `fit.json` and `sand-fitted.toml` into `out`.
pub fn fit_stage(
    pipeline_path: &Path,
    p: &Pipeline,
    ingested: &[(String, Ingested)],
    out: &Path,
) -> Result<FitStage> {
    let origin = pipeline_path.display().to_string();
    let sand = relative_to(pipeline_path, &p.sand);
    let mut runs = Vec::new();
    let mut logs = BTreeMap::new();
    for (entry, (_, ing)) in p.runs.iter().zip(ingested) {
        if entry.role != Role::Fit || entry.control != crate::run::Control::Off {
            continue;
        }
        logs.insert(
            entry.name.clone(),
            crate::files::sha256_file(&relative_to(pipeline_path, &entry.log))?,
        );
        let params = load_params(
            &relative_to(pipeline_path, &p.vehicles[&entry.vehicle]),
            &sand,
        )?;
        runs.push(FitRun {
            data: ing.run.clone(),
            params,
        });
    }
    if runs.is_empty() {
        bail!("{origin}: no run has role = \"fit\" and control = \"off\"");
    }
    let cfg = p.fit.clone().unwrap_or_default();
    let settings = settings(&cfg, &runs[0].params, &origin)?;
    eprintln!(
        "fitting {} parameter(s) on {} run(s)",
        settings.free.len(),
        runs.len()
    );
    let t = std::time::Instant::now();
    let progress: sandvib_ident::fit::ProgressFn = std::sync::Arc::new(print_progress);
    let pem = match cfg.method {
        Method::OutputError => None,
        Method::PredictionError => Some(pem_settings(&cfg, p, &origin)?),
    };
    let res = match &pem {
        None => fit_with_progress(&runs, &settings, Some(progress)),
        Some(pem) => sandvib_ident::pem::fit(&runs, &settings, pem, Some(progress)),
    }
    .map_err(|e| anyhow::anyhow!("{e:#}"))
    .context("the fit failed")?;
    let wall = t.elapsed().as_secs_f64();

    let mut params = serde_json::Map::new();
    println!(
        "{:<10} {:>14} {:>12} {:>28}  unit",
        "parameter", "estimate", "std error", "95 % interval"
    );
    for (i, id) in settings.free.iter().enumerate() {
        let info = id.info();
        println!(
            "{:<10} {:>14.6e} {:>12.4e} [{:>12.5e}, {:>12.5e}]  {}",
            info.name, res.estimate[i], res.std_error[i], res.ci95[i].0, res.ci95[i].1, info.unit
        );
        params.insert(
            info.name.into(),
            json!({"estimate": res.estimate[i], "std_error": res.std_error[i], "ci95": [res.ci95[i].0, res.ci95[i].1], "free": true, "unit": info.unit}),
        );
    }
    let fitted_sand = {
        let mut s = runs[0].params;
        for (id, v) in settings.free.iter().zip(&res.estimate) {
            s.set(*id, *v);
        }
        s.sand
    };
    for id in ParamId::SAND {
        if !settings.free.contains(&id) {
            params.insert(id.name().into(), json!({"estimate": runs[0].params.get(id), "std_error": null, "ci95": null, "free": false, "unit": id.info().unit}));
        }
    }
    let channels: Vec<&String> = settings.channels.iter().map(|(c, _)| c).collect();
    let fit_percent: serde_json::Map<String, serde_json::Value> = runs
        .iter()
        .zip(&res.fit_percent)
        .map(|(r, per)| {
            (
                r.data.name.clone(),
                json!(
                    channels
                        .iter()
                        .zip(per)
                        .map(|(c, v)| ((*c).clone(), json!(v)))
                        .collect::<serde_json::Map<_, _>>()
                ),
            )
        })
        .collect();
    let doc = json!({
        "tool": format!("sandvib {}", env!("CARGO_PKG_VERSION")),
        "pipeline": origin,
        "logs": &logs,
        "parameters": params,
        "correlation": {"names": res.names, "matrix": res.correlation},
        "cost": {"initial": res.cost_initial, "final": res.cost_final},
        "iterations": res.iterations,
        "simulations": res.simulations,
        "wall_time_s": wall,
        "fit_percent": fit_percent,
        "warnings": res.warnings,
        "method": res.method,
        "loss": format!("{:?}", settings.loss),
        "prediction_error": res.pem.as_ref().map(pem_json),
        "starts": res.starts.iter().map(|st| st.as_ref().map(|st| json!({
            "initial": names_to(&settings, &st.initial),
            "estimate": names_to(&settings, &st.estimate),
            "cost_final": st.cost_final,
            "iterations": st.iterations,
        }))).collect::<Vec<_>>(),
    });
    println!(
        "cost {:.6e} -> {:.6e} in {} iterations, {} simulations, {:.2} s",
        res.cost_initial, res.cost_final, res.iterations, res.simulations, wall
    );
    for w in &res.warnings {
        println!("warning: {w}");
    }
    write_atomic(
        &out.join("fit.json"),
        (serde_json::to_string_pretty(&doc)? + "\n").as_bytes(),
    )?;
    let header = vec![format!(
        "fitted by sandvib {} from {origin}",
        env!("CARGO_PKG_VERSION")
    )];
    write_atomic(
        &out.join("sand-fitted.toml"),
        fitted_sand.to_toml("fitted sand", &header).as_bytes(),
    )?;
    eprintln!("wrote {0}/fit.json and {0}/sand-fitted.toml", out.display());
    Ok(FitStage {
        settings,
        pem,
        result: res,
        runs,
        doc,
    })
}
