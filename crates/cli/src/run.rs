//! `sandvib run`: a pipeline file through every stage into one directory: ingest → fit →
//! linear plant → synthesis → validation (and the `[[simulate]]` scenarios) → report.
//! Every stage prints its progress and its wall time; `summary.json` keeps the times.

use crate::files::{load_params, load_scenario, read_text, relative_to, write_atomic};
use crate::{linearize, simulate};
use anyhow::{Context, Result, bail};
use sandvib_ingest::{ChannelMap, IngestOptions};
use sandvib_model::Region;
use sandvib_model::signal::welch;
use serde::{Deserialize, Serialize};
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
    /// Controller synthesis settings.
    #[serde(default)]
    pub calibration: Option<crate::calib_cmd::CalibrationConfig>,
    /// Validation settings and thresholds.
    #[serde(default)]
    pub validation: Option<crate::validate_cmd::ValidationConfig>,
}

/// What a run is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Fit,
    Validate,
}

/// Whether the vibration controller ran during the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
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
    /// For a control-on run: the off-run of the same scenario, for the on/off comparison.
    #[serde(default)]
    pub off_run: Option<String>,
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
    let p = parse(&read_text(path)?, path)?;
    // Every log is looked for before any work starts, so that a typo does not surface
    // after the first runs have been ingested.
    for r in &p.runs {
        let log = relative_to(path, &r.log);
        if !log.is_file() {
            bail!(
                "{}: run `{}`: log `{}` not found (looked for {})",
                path.display(),
                r.name,
                r.log,
                log.display()
            );
        }
    }
    Ok(p)
}

/// Parses and checks a pipeline file's text; `path` names it in messages.
pub fn parse(text: &str, path: &Path) -> Result<Pipeline> {
    let p: Pipeline = toml::from_str(text)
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

/// `summary.json`: what ran, when the logs were recorded, and how long each stage took.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    pub simulations: Vec<serde_json::Value>,
    /// Wall time per stage, s.
    pub stages_s: BTreeMap<String, f64>,
    pub total_s: f64,
}

/// One ingested run in `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    pub warnings: Vec<String>,
}

/// Wall time per stage, for the summary and BENCHMARKS.md.
struct Stages {
    start: std::time::Instant,
    done: Vec<(&'static str, f64)>,
}

impl Stages {
    fn new() -> Stages {
        Stages {
            start: std::time::Instant::now(),
            done: Vec::new(),
        }
    }
    fn begin(&mut self, k: usize, name: &'static str, what: String) {
        eprintln!("[{k}/6] {name}: {what}");
        self.start = std::time::Instant::now();
    }
    fn end(&mut self, name: &'static str) {
        let s = self.start.elapsed().as_secs_f64();
        eprintln!("      {name} took {s:.2} s");
        self.done.push((name, s));
    }
}

pub fn run(pipeline_path: &Path, out: &Path, force: bool) -> Result<()> {
    let total = std::time::Instant::now();
    let pipeline = load(pipeline_path)?;
    prepare_out_dir(out, force)?;
    let sand_path = relative_to(pipeline_path, &pipeline.sand);
    let mut params = BTreeMap::new();
    for (name, file) in &pipeline.vehicles {
        let p = load_params(&relative_to(pipeline_path, file), &sand_path)
            .with_context(|| format!("{}: vehicle `{name}`", pipeline_path.display()))?;
        params.insert(name.clone(), p);
    }
    let mut st = Stages::new();

    st.begin(1, "ingest", format!("{} run(s)", pipeline.runs.len()));
    let runs = ingest_runs(pipeline_path, &pipeline)?;
    st.end("ingest");
    let run_summaries: Vec<RunSummary> = runs
        .iter()
        .zip(&pipeline.runs)
        .map(|((name, ing), entry)| RunSummary {
            run: name.clone(),
            log: entry.log.clone(),
            vehicle: entry.vehicle.clone(),
            role: entry.role,
            control: entry.control,
            calibration: entry.calibration.clone(),
            start_utc: ing.start_ns.map(sandvib_ingest::utc::format),
            duration_s: ing.run.duration(),
            samples: ing.run.t.len(),
            signals: ing.run.signals.keys().cloned().collect(),
            warnings: ing.warnings.clone(),
        })
        .collect();
    let logs_start_ns = runs.iter().filter_map(|(_, ing)| ing.start_ns).min();

    st.begin(2, "fit", "sand and traction parameters".into());
    let fit = crate::fit_cmd::fit_stage(pipeline_path, &pipeline, &runs, out)?;
    // Every vehicle gets the fitted values (the sand is shared by all runs).
    for p in params.values_mut() {
        *p = fit.apply(p);
    }
    st.end("fit");

    st.begin(
        3,
        "linearize",
        format!("G_p(s) of {} vehicle(s)", params.len()),
    );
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
    st.end("linearize");

    let cal_cfg = pipeline.calibration.clone().unwrap_or_default();
    let cal_vehicle = match &cal_cfg.vehicle {
        Some(v) => v.clone(),
        None => pipeline
            .runs
            .iter()
            .find(|r| r.control == Control::On)
            .map(|r| r.vehicle.clone())
            .or_else(|| pipeline.vehicles.keys().next().cloned())
            .context("the pipeline has no vehicles")?,
    };
    let cal_params = *params.get(&cal_vehicle).with_context(|| {
        format!(
            "{}: [calibration] vehicle `{cal_vehicle}` is not in [vehicles]",
            pipeline_path.display()
        )
    })?;
    st.begin(4, "synthesize", format!("controller for `{cal_vehicle}`"));
    let origin = format!("{} (fit stage)", out.join("fit.json").display());
    let (logs, fit_quality) =
        crate::calib_cmd::fit_provenance_of(&fit.doc, &origin, Some(cal_cfg.min_fit_percent))
            .context(
                "the fit is not good enough for a calibration ([calibration] min_fit_percent)",
            )?;
    let region = linearize::region_of(&cal_cfg.region, cal_cfg.slip)?;
    let provenance = sandvib_calib::Provenance {
        tool: format!("sandvib {}", env!("CARGO_PKG_VERSION")),
        source: format!(
            "{} (vehicle `{cal_vehicle}`, fitted sand, {} region)",
            pipeline_path.display(),
            region.label()
        ),
        logs,
        fit_quality,
        labels: cal_cfg.labels.clone(),
    };
    crate::calib_cmd::check_labels(&cal_cfg.labels, &pipeline_path.display().to_string())?;
    let (cal, checks) =
        crate::calib_cmd::synthesize(&cal_params, region, cal_cfg.k, cal_cfg.ts, provenance)?;
    let a2l = cal_cfg.a2l.as_ref().map(|f| relative_to(pipeline_path, f));
    crate::calib_cmd::write_calibration(out, &cal, a2l.as_deref())?;
    eprintln!(
        "      f_p1 = {:.4} Hz, |1 - H(e^(j omega_p1 T_s))| = {:.2e}; wrote calibration.dcm, .cdfx and .json",
        cal.omega_p1 / std::f64::consts::TAU,
        checks.zeroing
    );
    st.end("synthesize");

    st.begin(
        5,
        "validate",
        format!(
            "{} run(s), {} scenario(s)",
            pipeline.runs.len(),
            pipeline.simulate.len()
        ),
    );
    let mut validation =
        crate::validate_cmd::validate(pipeline_path, &pipeline, &runs, &params, &fit, &cal)?;
    validation.verdicts.insert(
        0,
        sandvib_report::Verdict {
            check: format!("calibration checks ({cal_vehicle})"),
            passed: true,
            value: format!(
                "|1 - H| = {:.1e}, largest pole radius {:.6}",
                checks.zeroing,
                checks.pole_radius.iter().copied().fold(0.0, f64::max)
            ),
            threshold: "stable, response within 1 %, |1 - H| < 1e-3".into(),
            reason: "every discrete filter passed the synthesis checks".into(),
            figure: Some("bode-controller".into()),
        },
    );
    validation.doc["verdicts"] = crate::validate_cmd::verdicts_json(&validation.verdicts);
    validation.doc["passed"] = validation.verdicts.iter().all(|v| v.passed).into();
    let scenarios = simulate_scenarios(pipeline_path, &pipeline, &params, out)?;
    write_atomic(
        &out.join("validation.json"),
        (serde_json::to_string_pretty(&validation.doc)? + "\n").as_bytes(),
    )?;
    st.end("validate");

    st.begin(6, "report", "plots and report.html".into());
    crate::report_cmd::write_report(
        out,
        pipeline_path,
        &pipeline,
        &runs,
        &params,
        &fit,
        &cal_vehicle,
        &cal,
        &validation,
        &scenarios,
    )?;
    st.end("report");

    let summary = Summary {
        tool: format!("sandvib {}", env!("CARGO_PKG_VERSION")),
        pipeline: pipeline_path.display().to_string(),
        logs_start_ns,
        logs_start_utc: logs_start_ns.map(sandvib_ingest::utc::format),
        runs: run_summaries,
        simulations: scenarios.iter().map(|s| s.json.clone()).collect(),
        stages_s: st
            .done
            .iter()
            .map(|(n, s)| ((*n).to_string(), *s))
            .collect(),
        total_s: total.elapsed().as_secs_f64(),
    };
    write_atomic(
        &out.join("summary.json"),
        (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
    )?;
    let failed: Vec<_> = validation.verdicts.iter().filter(|v| !v.passed).collect();
    println!(
        "{} of {} checks pass",
        validation.verdicts.len() - failed.len(),
        validation.verdicts.len()
    );
    for v in &failed {
        println!(
            "FAIL {}: {} (threshold {}): {}",
            v.check, v.value, v.threshold, v.reason
        );
    }
    eprintln!(
        "outputs in {} ({:.1} s); open {}",
        out.display(),
        total.elapsed().as_secs_f64(),
        out.join("report.html").display()
    );
    if !failed.is_empty() {
        bail!(
            "{} of {} validation checks fail; see {}",
            failed.len(),
            validation.verdicts.len(),
            out.join("report.html").display()
        );
    }
    Ok(())
}

/// One `[[simulate]]` scenario's result.
#[derive(Debug)]
pub struct ScenarioRun {
    pub name: String,
    pub t: Vec<f64>,
    pub slip: Vec<f64>,
    pub accel_body: Vec<f64>,
    pub json: serde_json::Value,
}

/// Simulates every `[[simulate]]` scenario with the fitted parameters (paper Fig. 10).
fn simulate_scenarios(
    pipeline_path: &Path,
    pipeline: &Pipeline,
    params: &BTreeMap<String, sandvib_model::Params>,
    out: &Path,
) -> Result<Vec<ScenarioRun>> {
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
            "  scenario ({}/{}) {}: final speed {:.2} m/s, body-acceleration peak {} Hz",
            i + 1,
            pipeline.simulate.len(),
            entry.name,
            v_end,
            peak.map_or("-".into(), |f| format!("{f:.2}")),
        );
        sims.push(ScenarioRun {
            name: entry.name.clone(),
            t: tr.t.clone(),
            slip: tr.aux.iter().map(|a| a.slip).collect(),
            accel_body: tr.aux.iter().map(|a| a.a_body).collect(),
            json: json!({
                "name": entry.name, "vehicle": entry.vehicle, "scenario": entry.scenario, "file": file,
                "samples": tr.t.len(), "final_speed_m_s": v_end,
                "body_accel_peak_hz": peak, "body_accel_band_rms_m_s2": band,
            }),
        });
    }
    Ok(sims)
}
