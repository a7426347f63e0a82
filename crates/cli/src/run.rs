//! `sandvib run`: a pipeline file through every stage this version has, into one directory.
//!
//! Stages now: ingest of every measured run, the linear plant of every vehicle in both
//! traction regions, and the simulation of every scenario the pipeline lists. Ingest, fit, synthesis and validation
//! join as their crates land (see ARCHITECTURE.md).

use crate::files::{load_params, load_scenario, read_text, relative_to, write_atomic};
use crate::{linearize, simulate};
use anyhow::{Context, Result, bail};
use sandvib_ingest::{ChannelMap, IngestOptions};
use sandvib_model::Region;
use sandvib_model::signal::welch;
use serde::Deserialize;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;

/// The pipeline file. Paths are relative to the pipeline file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    /// Vehicle parameter files by the name the rest of the pipeline uses.
    pub vehicles: BTreeMap<String, String>,
    /// The sand parameter file (the starting point, or the truth for simulations).
    pub sand: String,
    /// Alignment and data-quality settings.
    #[serde(default)]
    pub ingest: IngestOptions,
    /// Channel maps by logger name.
    #[serde(default)]
    pub channels: BTreeMap<String, ChannelMap>,
    /// Measured runs.
    #[serde(default)]
    pub runs: Vec<RunEntry>,
    /// Scenarios to simulate.
    #[serde(default)]
    pub simulate: Vec<SimulateEntry>,
    /// Identification settings.
    #[serde(default)]
    pub fit: Option<crate::fit_cmd::FitConfig>,
}

/// What a run is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Fit,
    Validate,
}

/// Whether the vibration controller ran during the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Control {
    Off,
    On,
}

/// One measured run: `[[runs]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunEntry {
    pub name: String,
    /// The log, `.mcap` or `.csv`.
    pub log: String,
    /// A key of `[vehicles]`.
    pub vehicle: String,
    pub role: Role,
    pub control: Control,
    /// A key of `[channels]`.
    pub channels: String,
    /// The calibration a control-on CSV run was driven with (MCAP runs carry it attached).
    #[serde(default)]
    pub calibration: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulateEntry {
    /// Output name (the CSV is `<name>.csv`).
    pub name: String,
    /// A key of `[vehicles]`.
    pub vehicle: String,
    /// The scenario file.
    pub scenario: String,
}

pub fn load(path: &Path) -> Result<Pipeline> {
    let p: Pipeline = toml::from_str(&read_text(path)?)
        .with_context(|| format!("{}: invalid pipeline file", path.display()))?;
    let mut names = std::collections::BTreeSet::new();
    for r in &p.runs {
        if !names.insert(&r.name) {
            bail!("{}: run name `{}` is used twice", path.display(), r.name);
        }
        if !p.vehicles.contains_key(&r.vehicle) {
            bail!(
                "{}: run `{}` names vehicle `{}`, which is not in [vehicles]",
                path.display(),
                r.name,
                r.vehicle
            );
        }
        if !p.channels.contains_key(&r.channels) {
            bail!(
                "{}: run `{}` names channel map `{}`, which is not in [channels] (maps: {})",
                path.display(),
                r.name,
                r.channels,
                p.channels.keys().cloned().collect::<Vec<_>>().join(", ")
            );
        }
    }
    Ok(p)
}

/// Ingests every run of a pipeline, one after another with a progress line each, and
/// prints their warnings.
pub fn ingest_runs(
    pipeline_path: &Path,
    p: &Pipeline,
) -> Result<Vec<(String, sandvib_ingest::Ingested)>> {
    let mut out = Vec::with_capacity(p.runs.len());
    for (i, r) in p.runs.iter().enumerate() {
        let log = relative_to(pipeline_path, &r.log);
        let ing = sandvib_ingest::ingest(
            &r.name,
            &log,
            &r.channels,
            &p.channels[&r.channels],
            &p.ingest,
        )
        .with_context(|| format!("ingesting run `{}`", r.name))?;
        for w in &ing.warnings {
            eprintln!("  warning: {w}");
        }
        eprintln!(
            "  ({}/{}) {}: {:.2} s at {} Hz, {} signals",
            i + 1,
            p.runs.len(),
            r.name,
            ing.run.duration(),
            p.ingest.rate,
            ing.run.signals.len()
        );
        out.push((r.name.clone(), ing));
    }
    Ok(out)
}

/// Creates the output directory; an existing non-empty one is refused without `force` so that
/// one run's outputs are never mixed with another's.
pub fn prepare_out_dir(out: &Path, force: bool) -> Result<()> {
    if out.exists() {
        let non_empty = std::fs::read_dir(out)
            .with_context(|| format!("cannot read {}", out.display()))?
            .next()
            .is_some();
        if non_empty && !force {
            bail!(
                "output directory {} exists and is not empty; choose another or pass --force",
                out.display()
            );
        }
        if non_empty {
            std::fs::remove_dir_all(out)
                .with_context(|| format!("cannot clear {}", out.display()))?;
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))
}

pub fn run(pipeline_path: &Path, out: &Path, force: bool) -> Result<()> {
    let pipeline = load(pipeline_path)?;
    prepare_out_dir(out, force)?;
    let sand_path = relative_to(pipeline_path, &pipeline.sand);
    let mut params = BTreeMap::new();
    for (name, file) in &pipeline.vehicles {
        let p = load_params(&relative_to(pipeline_path, file), &sand_path)
            .with_context(|| format!("{}: vehicle `{name}`", pipeline_path.display()))?;
        params.insert(name.clone(), p);
    }

    eprintln!("[1/3] ingesting {} run(s)", pipeline.runs.len());
    let runs = ingest_runs(pipeline_path, &pipeline)?;
    let runs_json: Vec<_> = runs
        .iter()
        .zip(&pipeline.runs)
        .map(|((name, ing), entry)| {
            json!({
                "run": name, "log": entry.log, "vehicle": entry.vehicle, "role": entry.role, "control": entry.control, "calibration": entry.calibration,
                "duration_s": ing.run.duration(), "samples": ing.run.t.len(),
                "signals": ing.run.signals.keys().collect::<Vec<_>>(), "warnings": ing.warnings,
            })
        })
        .collect();

    eprintln!("[2/3] linear plant G_p(s) of {} vehicle(s)", params.len());
    let mut modes = serde_json::Map::new();
    for (name, p) in &params {
        let mut per_region = serde_json::Map::new();
        for (key, region) in [("linear", Region::Linear), ("nonlinear", Region::NonLinear)] {
            let (gp, f, value) = linearize::analyse(p, region)?;
            println!("{name}: {}", linearize::table(&gp, &f, region));
            per_region.insert(key.into(), value);
        }
        modes.insert(name.clone(), per_region.into());
    }
    write_atomic(
        &out.join("modes.json"),
        serde_json::to_string_pretty(&modes)?.as_bytes(),
    )?;

    eprintln!("[3/3] simulating {} scenario(s)", pipeline.simulate.len());
    let mut sims = Vec::new();
    for (i, entry) in pipeline.simulate.iter().enumerate() {
        let p = params.get(&entry.vehicle).with_context(|| {
            format!(
                "{}: simulate `{}` names vehicle `{}`, which is not in [vehicles]",
                pipeline_path.display(),
                entry.name,
                entry.vehicle
            )
        })?;
        let sc_path = relative_to(pipeline_path, &entry.scenario);
        let sc = load_scenario(&sc_path)?;
        let (tr, req) = simulate::simulate_with(p, &sc, &sc_path, None)?;
        let file = format!("{}.csv", entry.name);
        write_atomic(&out.join(&file), simulate::to_csv(&tr, &req).as_bytes())?;
        // Body-acceleration spectrum after a 2 s start-up, as SPEC §7 measures it.
        let skip = (2.0 * sc.output_rate) as usize;
        let body: Vec<f64> = tr.aux.iter().skip(skip).map(|a| a.a_body).collect();
        let spec = welch(&body, sc.output_rate, 4096);
        let peak = spec.peak(1.0, 6.0);
        let band = peak.map(|f| spec.band_rms(f / 2f64.sqrt(), f * 2f64.sqrt()));
        let v_end =
            tr.x.last()
                .map(|x| x[sandvib_model::sim::idx::V])
                .unwrap_or(f64::NAN);
        eprintln!(
            "  ({}/{}) {}: {} samples, final speed {:.2} m/s, body-acceleration peak {} Hz, band RMS {} m/s^2",
            i + 1,
            pipeline.simulate.len(),
            entry.name,
            tr.t.len(),
            v_end,
            peak.map_or("-".into(), |f| format!("{f:.2}")),
            band.map_or("-".into(), |b| format!("{b:.3}"))
        );
        sims.push(json!({
            "name": entry.name, "vehicle": entry.vehicle, "scenario": entry.scenario, "file": file,
            "samples": tr.t.len(), "final_speed_m_s": v_end,
            "body_accel_peak_hz": peak, "body_accel_band_rms_m_s2": band,
        }));
    }
    let summary = json!({
        "tool": format!("sandvib {}", env!("CARGO_PKG_VERSION")),
        "pipeline": pipeline_path.display().to_string(),
        "runs": runs_json,
        "simulations": sims,
    });
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    eprintln!("outputs in {}", out.display());
    Ok(())
}
