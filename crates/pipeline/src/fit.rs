//! The fit stage: the sand and traction parameters from the pipeline's fit runs
//! (`ident::fit` or `ident::pem`), with the report that `fit.json` serializes and the
//! fitted sand file.

use crate::config::{Control, FitConfig, PipelineFile, Role, ValidationConfig};
use crate::error::{PipelineError, Result, solver};
use crate::inputs::sha256_file;
use crate::progress::{Artifact, Obs};
use crate::reports::{FitContext, FitReport};
use sandvib_ident::fit::{
    Compared, FitProblem, FitResult, FitRun, FitSettings, Method, fit_with_progress,
};
use sandvib_ident::pem::{PemSettings, SurfaceModel};
use sandvib_ingest::Ingested;
use sandvib_model::{ParamId, Params};
use std::collections::BTreeMap;

/// Builds the solver settings from the `[fit]` table and the starting parameters.
pub fn settings(cfg: &FitConfig, start: &Params, origin: &str) -> Result<FitSettings> {
    let mut free = Vec::new();
    let (mut initial, mut lower, mut upper) = (Vec::new(), Vec::new(), Vec::new());
    for name in &cfg.free {
        let id = ParamId::from_name(name).ok_or_else(|| {
            PipelineError::invalid(origin, format!("[fit] free: unknown parameter `{name}`"))
        })?;
        let info = id.info();
        let x0 = cfg.initial.get(name).copied().unwrap_or(start.get(id));
        let [lo, hi] = cfg
            .bounds
            .get(name)
            .copied()
            .unwrap_or([(x0 / 20.0).max(info.min), (x0 * 20.0).min(info.max)]);
        if !(lo.is_finite() && hi.is_finite() && lo < hi && (lo..=hi).contains(&x0)) {
            return Err(PipelineError::invalid(
                origin,
                format!("[fit] `{name}`: start {x0} must lie in bounds [{lo}, {hi}]"),
            ));
        }
        if info.positive && lo <= 0.0 {
            return Err(PipelineError::invalid(
                origin,
                format!("[fit] `{name}`: bounds must be positive (it is fitted in log space)"),
            ));
        }
        free.push(id);
        initial.push(x0);
        lower.push(lo);
        upper.push(hi);
    }
    if !(cfg.burn_in >= 0.0 && cfg.window > cfg.burn_in) {
        return Err(PipelineError::invalid(
            origin,
            format!(
                "[fit] window ({} s) must be longer than burn_in ({} s)",
                cfg.window, cfg.burn_in
            ),
        ));
    }
    if !(cfg.loss_scale.is_finite() && cfg.loss_scale > 0.0) {
        return Err(PipelineError::invalid(
            origin,
            format!("[fit] loss_scale must be positive, not {}", cfg.loss_scale),
        ));
    }
    if !(1..=64).contains(&cfg.starts) {
        return Err(PipelineError::invalid(
            origin,
            format!("[fit] starts must be between 1 and 64, not {}", cfg.starts),
        ));
    }
    Ok(FitSettings {
        loss: cfg.loss,
        loss_scale: cfg.loss_scale,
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
pub fn pem_settings(
    cfg: &FitConfig,
    validation: Option<&ValidationConfig>,
    origin: &str,
) -> Result<PemSettings> {
    let mut noise: Vec<(String, f64)> = cfg.noise.iter().map(|(k, v)| (k.clone(), *v)).collect();
    if let Some(v) = validation {
        for (ch, m) in &v.sensors {
            if !cfg.noise.contains_key(ch) {
                noise.push((ch.clone(), m.sigma));
            }
        }
    }
    for (ch, v) in &noise {
        if !(v.is_finite() && *v > 0.0) {
            return Err(PipelineError::invalid(
                origin,
                format!("[fit.noise] `{ch}`: the noise must be positive, not {v}"),
            ));
        }
        if ch != "motor_torque" && !sandvib_ident::pem::CHANNELS.contains(&ch.as_str()) {
            return Err(PipelineError::invalid(
                origin,
                format!(
                    "[fit.noise] `{ch}`: not a measured output (one of {:?} or motor_torque)",
                    sandvib_ident::pem::CHANNELS
                ),
            ));
        }
    }
    for ch in &cfg.likelihood_channels {
        if !sandvib_ident::pem::CHANNELS.contains(&ch.as_str()) {
            return Err(PipelineError::invalid(
                origin,
                format!(
                    "[fit] likelihood_channels: `{ch}` is not one of {:?}",
                    sandvib_ident::pem::CHANNELS
                ),
            ));
        }
    }
    let sf = &cfg.surface;
    if !(sf.rms > 0.0 && sf.rms < 0.1) {
        return Err(PipelineError::invalid(
            origin,
            format!("[fit.surface] rms = {} m must be in (0, 0.1) m", sf.rms),
        ));
    }
    if !(sf.wavelength_min > 0.0 && sf.wavelength_max > 2.0 * sf.wavelength_min) {
        return Err(PipelineError::invalid(
            origin,
            format!(
                "[fit.surface] wavelength_min = {} m must be positive and below half of wavelength_max = {} m",
                sf.wavelength_min, sf.wavelength_max
            ),
        ));
    }
    if !(cfg.block.is_finite() && cfg.block > 0.0) {
        return Err(PipelineError::invalid(
            origin,
            format!("[fit] block = {} s must be positive", cfg.block),
        ));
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

/// What the fit stage hands on: the fitted values and everything `fit.json` says.
#[derive(Debug)]
pub struct FitStage {
    pub settings: FitSettings,
    /// The prediction-error settings, when that was the method.
    pub pem: Option<PemSettings>,
    pub result: FitResult,
    pub runs: Vec<FitRun>,
    pub report: FitReport,
    /// For an output-error fit: the measured and simulated samples of every window at the
    /// estimate, for the report's residual figure (a prediction-error fit has its
    /// innovations in `result`).
    pub residuals: Option<Compared>,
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

    /// `fit.json` and `sand-fitted.toml`.
    pub fn artifacts(&self) -> Vec<Artifact> {
        let header = vec![format!(
            "fitted by {} from {}",
            crate::tool(),
            self.report.pipeline
        )];
        vec![
            Artifact::json("fit.json", &self.report),
            Artifact::new(
                "sand-fitted.toml",
                self.apply(&self.runs[0].params)
                    .sand
                    .to_toml("fitted sand", &header),
            ),
        ]
    }
}

/// Fits the pipeline's fit runs (role = "fit", control = "off"); `ingested` holds every
/// run of the pipeline, in its order, and `vehicles` every vehicle's parameters with the
/// pipeline's sand file ([`crate::run::vehicles`]).
pub fn fit(
    file: &PipelineFile,
    ingested: &[(String, Ingested)],
    vehicles: &BTreeMap<String, Params>,
    obs: &Obs,
) -> Result<FitStage> {
    let p = &file.pipeline;
    let origin = file.origin();
    let mut runs = Vec::new();
    let mut logs = BTreeMap::new();
    for (entry, (_, ing)) in p.runs.iter().zip(ingested) {
        if entry.role != Role::Fit || entry.control != Control::Off {
            continue;
        }
        logs.insert(entry.name.clone(), sha256_file(&file.resolve(&entry.log))?);
        runs.push(FitRun {
            data: ing.run.clone(),
            params: vehicles[&entry.vehicle],
        });
    }
    if runs.is_empty() {
        return Err(PipelineError::invalid(
            &origin,
            "no run has role = \"fit\" and control = \"off\"",
        ));
    }
    let cfg = p.fit.clone().unwrap_or_default();
    let settings = settings(&cfg, &runs[0].params, &origin)?;
    obs.note(&format!(
        "fitting {} parameter(s) on {} run(s)",
        settings.free.len(),
        runs.len()
    ));
    let t = std::time::Instant::now();
    let o = obs.clone();
    let progress: sandvib_ident::fit::ProgressFn = std::sync::Arc::new(move |p| o.iteration(p));
    let pem = match cfg.method {
        Method::OutputError => None,
        Method::PredictionError => Some(pem_settings(&cfg, p.validation.as_ref(), &origin)?),
    };
    let res = match &pem {
        None => fit_with_progress(&runs, &settings, Some(progress)),
        Some(pem) => sandvib_ident::pem::fit(&runs, &settings, pem, Some(progress)),
    }
    .map_err(solver("the fit failed"))?;
    let wall = t.elapsed().as_secs_f64();
    let residuals = match res.method {
        Method::PredictionError => None,
        Method::OutputError => {
            let problem = FitProblem::new(&runs, &settings).map_err(solver("the fit's windows"))?;
            let mut rec = Vec::new();
            problem
                .evaluate(&res.estimate, Some(&mut rec))
                .map_err(solver("the residuals at the estimate"))?;
            Some(rec)
        }
    };
    let report = FitReport::new(
        &FitContext {
            pipeline: origin.clone(),
            settings: &settings,
            start: &runs[0].params,
            runs: runs.iter().map(|r| r.data.name.clone()).collect(),
            logs,
            wall_time_s: wall,
        },
        &res,
    );
    for w in &res.warnings {
        obs.warning(w);
    }
    Ok(FitStage {
        settings,
        pem,
        result: res,
        runs,
        report,
        residuals,
    })
}
