//! The fit stage: the sand and traction parameters from the pipeline's fit runs
//! (`ident::fit` or `ident::pem`), with the report that `fit.json` serializes and the
//! fitted sand file.

use crate::config::{Control, FitConfig, PipelineFile, Role, ValidationConfig};
use crate::data_quality::RunQuality;
use crate::error::{PipelineError, Result, identifying};
use crate::inputs::sha256_file;
use crate::outputs::{FitContext, FitReport};
use crate::progress::{Artifact, Obs};
use sandvib_ident::clock::{self, ClockSettings, SourceOffset};
use sandvib_ident::output_error::{Compared, FitProblem, fit_with_progress};
use sandvib_ident::pem::{PemSettings, SurfaceModel};
use sandvib_ident::{FitResult, FitRun, FitSettings, Method};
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
            steep_rms: sf.steep_rms,
            steep_rms_free: sf.steep_rms_free,
            steep_wavelength: sf.steep_wavelength,
            steep_wavelength_free: sf.steep_wavelength_free,
            rms_growth: sf.rms_growth,
            rms_growth_free: sf.rms_growth_free,
        },
        channels: cfg.likelihood_channels.clone(),
        noise,
        block: cfg.block,
        burn_in: 0.2,
        estimate_asked: sf.estimate_asked,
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
    /// Every non-powertrain source's clock offset in every fit run (prediction-error fit).
    pub offsets: Vec<SourceOffset>,
    /// Every vehicle's parameters as its file has them, with the pipeline's sand file.
    pub vehicles: BTreeMap<String, Params>,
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

    /// The vehicle `name`'s parameters with the fitted values put in and the vehicle values
    /// the fit estimated where its file has the value the fit started from
    /// ([`FitReport::estimated_vehicle`]), and the sentence naming those for a
    /// calibration's provenance.
    pub fn apply_vehicle(&self, name: &str) -> (Params, String) {
        self.report
            .estimated_vehicle(&self.apply(&self.vehicles[name]))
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

/// The fit runs (role = "fit", control = "off") with their vehicles, their logs' SHA-256
/// by run, and what ingest found in each.
type FitRuns = (Vec<FitRun>, BTreeMap<String, String>, Vec<RunQuality>);

fn fit_runs(
    file: &PipelineFile,
    ingested: &[(String, Ingested)],
    vehicles: &BTreeMap<String, Params>,
) -> Result<FitRuns> {
    let p = &file.pipeline;
    let cfg = p.fit.clone().unwrap_or_default();
    let tolerances = tolerances(file, cfg.vehicle_tolerances)?;
    let mut runs = Vec::new();
    let mut logs = BTreeMap::new();
    let mut quality = Vec::new();
    for (entry, (_, ing)) in p.runs.iter().zip(ingested.iter()) {
        if entry.role != Role::Fit || entry.control != Control::Off {
            continue;
        }
        let hashes = entry
            .log
            .0
            .iter()
            .map(|f| sha256_file(&file.resolve(f)))
            .collect::<Result<Vec<_>>>()?;
        logs.insert(entry.name.clone(), hashes.join("+"));
        quality.push(RunQuality::of(&entry.name, entry.log.0.len(), ing));
        runs.push(FitRun {
            data: ing.run.clone(),
            params: vehicles[&entry.vehicle],
            tolerances: tolerances[&entry.vehicle],
        });
    }
    if runs.is_empty() {
        return Err(PipelineError::invalid(
            file.origin(),
            "no run has role = \"fit\" and control = \"off\"",
        ));
    }
    Ok((runs, logs, quality))
}

/// Every vehicle's tolerances (`sandvib_model::tolerance`): from its file, else the
/// defaults; all exact where `use_them` is false (`[fit] vehicle_tolerances = false`).
fn tolerances(
    file: &PipelineFile,
    use_them: bool,
) -> Result<std::collections::BTreeMap<String, sandvib_model::Tolerances>> {
    let mut out = std::collections::BTreeMap::new();
    for (name, v) in &file.pipeline.vehicles {
        let path = file.resolve(v);
        let t = match use_them {
            true => {
                sandvib_model::Vehicle::with_tolerances(
                    &crate::inputs::read_text(&path)?,
                    &path.display().to_string(),
                )?
                .1
            }
            false => sandvib_model::Tolerances::exact(),
        };
        out.insert(name.clone(), t);
    }
    Ok(out)
}

/// The output-error fit's compared samples at the estimate, per run and channel.
fn compared(runs: &[FitRun], settings: &FitSettings, estimate: &[f64]) -> Result<Compared> {
    let problem = FitProblem::new(runs, settings).map_err(identifying("the fit's windows"))?;
    let mut rec = Vec::new();
    problem
        .evaluate(estimate, Some(&mut rec))
        .map_err(identifying("the residuals at the estimate"))?;
    Ok(rec)
}

/// Fits the pipeline's fit runs (role = "fit", control = "off"); `ingested` holds every
/// run of the pipeline, in its order, and `vehicles` every vehicle's parameters with the
/// pipeline's sand file ([`crate::run::vehicles`]).
pub fn fit(
    file: &PipelineFile,
    ingested: &mut [(String, Ingested)],
    vehicles: &BTreeMap<String, Params>,
    obs: &Obs,
) -> Result<FitStage> {
    let p = &file.pipeline;
    let origin = file.origin();
    let (mut runs, logs, quality) = fit_runs(file, ingested, vehicles)?;
    let cfg = p.fit.clone().unwrap_or_default();
    let settings = settings(&cfg, &runs[0].params, &origin)?;
    obs.note(&format!(
        "fitting {} parameter(s) on {} run(s)",
        settings.free.len(),
        runs.len()
    ));
    let t = std::time::Instant::now();
    let o = obs.clone();
    let progress: sandvib_ident::ProgressFn = std::sync::Arc::new(move |p| o.iteration(p));
    let pem = match cfg.method {
        Method::OutputError => None,
        Method::PredictionError => Some(pem_settings(&cfg, p.validation.as_ref(), &origin)?),
    };
    let mut res = match &pem {
        None => fit_with_progress(&runs, &settings, Some(progress.clone())),
        Some(pem) => sandvib_ident::pem::fit(&runs, &settings, pem, Some(progress.clone())),
    }
    .map_err(identifying("the fit failed"))?;
    let mut offsets = Vec::new();
    if let Some(pem) = pem.as_ref().filter(|_| cfg.clock_check) {
        let clock = ClockStep {
            file,
            cfg: &cfg,
            settings: &settings,
            pem,
            progress,
            obs,
        };
        if let Some((o, refit)) = clock.run(&mut runs, ingested, &res)? {
            offsets = o;
            res = refit;
        }
    }
    let wall = t.elapsed().as_secs_f64();
    let residuals = match res.method {
        Method::PredictionError => None,
        Method::OutputError => Some(compared(&runs, &settings, &res.estimate)?),
    };
    let radii = rolling_radii(&runs);
    res.warnings.extend(radii.iter().filter(|r| r.differs).map(|r| {
        sandvib_model::Warning::new(
            sandvib_model::WarningCode::VehicleValue,
            format!(
                "run `{}`: its logs give a rolling radius of {:.4} m (vehicle over wheel speed at low torque, {} points), {:+.1} % from the vehicle file's tire_radius {:.4} m, beyond its tolerance {:.4} m: check the vehicle file",
                r.run,
                r.from_logs,
                r.points,
                (r.from_logs / r.file - 1.0) * 100.0,
                r.file,
                r.tolerance
            ),
        )
        .run(r.run.clone())
        .parameters(["tire_radius"])
    }));
    let mut report = FitReport::new(
        &FitContext {
            pipeline: origin.clone(),
            settings: &settings,
            start: &runs[0].params,
            runs: runs.iter().map(|r| r.data.name.clone()).collect(),
            logs,
            wall_time_s: wall,
            data_quality: quality
                .into_iter()
                .map(|q| q.with_offsets(&offsets))
                .collect(),
        },
        &res,
    );
    report.rolling_radius = radii;
    for w in &res.warnings {
        obs.warning(&w.message);
    }
    Ok(FitStage {
        settings,
        pem,
        result: res,
        runs,
        report,
        residuals,
        offsets,
        vehicles: vehicles.clone(),
    })
}

/// Per fit run, the rolling radius its logs give against its vehicle file's tire radius
/// (the file's, not the fit's estimate: this is a check of the file).
fn rolling_radii(runs: &[FitRun]) -> Vec<crate::outputs::RollingRadiusReport> {
    runs.iter()
        .filter_map(|r| {
            let found = sandvib_ingest::quality::rolling_radius(&r.data)?;
            let file = r.params.vehicle.tire_radius;
            let tolerance = r.tolerances.sigma(ParamId::TireRadius);
            Some(crate::outputs::RollingRadiusReport {
                run: r.data.name.clone(),
                from_logs: found.radius,
                points: found.points,
                file,
                tolerance,
                differs: tolerance > 0.0 && (found.radius - file).abs() > tolerance,
            })
        })
        .collect()
}

/// The clocks' check after a prediction-error fit (`sandvib_ident::clock`): every
/// non-powertrain source's offset in every fit run, profiled by the likelihood at the
/// estimate; offsets beyond the tolerance, or asked for by `delay = "estimate"`, are
/// compensated in the fit runs and in `ingested` (so that validation replays aligned data
/// too) one source at a time, the fit redone from the estimate after each, and the clocks
/// checked again. An offset at the end of the search is refused, naming the run and the
/// channels.
struct ClockStep<'a> {
    file: &'a PipelineFile,
    cfg: &'a FitConfig,
    settings: &'a FitSettings,
    pem: &'a PemSettings,
    progress: sandvib_ident::ProgressFn,
    obs: &'a Obs,
}

/// Each source's offset is what was applied to it plus what remains; a source with
/// something applied is reported as compensated.
fn with_applied(offsets: &mut [SourceOffset], applied: &BTreeMap<(String, String), f64>) {
    for o in offsets {
        if let Some(a) = applied.get(&(o.run.clone(), o.source.clone())) {
            o.offset += a;
            o.ci95 = (o.ci95.0 + a, o.ci95.1 + a);
            o.compensate = true;
        } else {
            o.compensate = false;
        }
    }
}

impl ClockStep<'_> {
    fn run(
        &self,
        runs: &mut [FitRun],
        ingested: &mut [(String, Ingested)],
        res: &sandvib_ident::FitResult,
    ) -> Result<Option<(Vec<SourceOffset>, sandvib_ident::FitResult)>> {
        if res.pem.is_none() {
            return Ok(None);
        }
        let mut cs = ClockSettings {
            tolerance: self.cfg.offset_tolerance,
            max_offset: self.cfg.max_offset,
            estimate: self.asked(),
        };
        let mut current = res.clone();
        let mut applied: BTreeMap<(String, String), f64> = BTreeMap::new();
        let mut round = 0;
        loop {
            self.obs
                .note("checking each source's clock against the powertrain's");
            // The surface model at the current estimate, held fixed for the profile.
            let mut at = self.pem.clone();
            if let Some(r) = &current.pem {
                at.surface = r.model;
                at.surface.rms_free = false;
                at.surface.wavelength_min_free = false;
                at.surface.wavelength_max_free = false;
            }
            // At the vehicle values the fit used.
            let fitted = sandvib_ident::pem::vehicle::apply(runs, &current.vehicle);
            let mut offsets = clock::offsets(&fitted, self.settings, &at, &current.estimate, &cs)
                .map_err(identifying("the clock check"))?;
            if let Some(o) = offsets.iter().find(|o| o.at_limit) {
                return Err(PipelineError::DataFault {
                    run: o.run.clone(),
                    log: o.source.clone(),
                    channel: o.channels.join(", "),
                    message: format!(
                        "its clock is offset against the powertrain's by more than {} s (the likelihood still falls at the end of the search); set its `delay`",
                        cs.max_offset
                    ),
                });
            }
            // One source at a time, the one the likelihood gains most from: a fit on one
            // offset source biases the others' profiles (with the knuckle of open-set run 02
            // 25 ms off, the untouched body IMU of the same run read −12 ms at the biased
            // estimate, and +15 ms with the knuckle 25 ms early).
            let best = offsets
                .iter()
                .filter(|o| o.compensate)
                .max_by(|a, b| a.nll_gain.total_cmp(&b.nll_gain))
                .cloned();
            let Some(o) = best.filter(|_| round < MAX_CLOCK_ROUNDS) else {
                with_applied(&mut offsets, &applied);
                return Ok(Some((offsets, current)));
            };
            self.obs.warning(&format!(
                "run `{}`: source `{}` ({}) lags the powertrain clock by {:.1} ms [{:.1}, {:.1}]: compensated, fitting again on the aligned data",
                o.run,
                o.source,
                o.channels.join(", "),
                o.offset * 1e3,
                o.ci95.0 * 1e3,
                o.ci95.1 * 1e3
            ));
            *applied
                .entry((o.run.clone(), o.source.clone()))
                .or_default() += o.offset;
            // A compensated source is refined in the next round whatever its residual's
            // size: the likelihood is sharp at the sub-millisecond scale (on the open fault
            // set's knuckle, compensating 25.8 ms of a true 25.0 left the same run's body
            // IMU, sampled at the same instants, with innovations 1.5 times too large).
            for c in &o.channels {
                cs.estimate.push((o.run.clone(), c.clone()));
            }
            self.realign(&o, &applied, runs, ingested)?;
            let again = self.settings.starting_at(&current.estimate);
            current = sandvib_ident::pem::fit(runs, &again, self.pem, Some(self.progress.clone()))
                .map_err(identifying("the fit on clock-aligned data failed"))?;
            round += 1;
        }
    }

    /// The (run, channel) pairs whose channel map asks for the delay to be estimated
    /// (`delay = "estimate"`), over the fit runs.
    fn asked(&self) -> Vec<(String, String)> {
        let p = &self.file.pipeline;
        p.runs
            .iter()
            .filter(|e| e.role == Role::Fit && e.control == Control::Off)
            .flat_map(|e| {
                p.channels[&e.channels]
                    .signals
                    .iter()
                    .filter(|(_, spec)| spec.estimate_delay())
                    .map(|(c, _)| (e.name.clone(), c.name().to_string()))
            })
            .collect()
    }

    /// Ingests run `o.run` again with the delays of every source compensated so far added
    /// to its channel map's, so that the aligned run is exactly what a map with those delays
    /// gives (the grid starts where every aligned channel has samples).
    fn realign(
        &self,
        o: &SourceOffset,
        applied: &BTreeMap<(String, String), f64>,
        runs: &mut [FitRun],
        ingested: &mut [(String, Ingested)],
    ) -> Result<()> {
        let p = &self.file.pipeline;
        let Some((i, entry)) = p.runs.iter().enumerate().find(|(_, e)| e.name == o.run) else {
            return Ok(());
        };
        let mut map = p.channels[&entry.channels].clone();
        let sources = &ingested[i].1.run.sources;
        for (c, spec) in map.signals.iter_mut() {
            let Some(source) = sources.get(c.name()) else {
                continue;
            };
            if let Some(extra) = applied.get(&(o.run.clone(), source.clone())) {
                let d = spec.delay.seconds() + extra;
                spec.delay = sandvib_ingest::DelaySetting::Seconds(d);
            }
        }
        let ing = crate::logs::ingest_run(self.file, entry, &map)?;
        for r in runs.iter_mut().filter(|r| r.data.name == o.run) {
            r.data = ing.run.clone();
        }
        ingested[i].1 = ing;
        Ok(())
    }
}

/// How many sources the clock check compensates, one refit each, before it reports.
const MAX_CLOCK_ROUNDS: usize = 4;
