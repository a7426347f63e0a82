//! The whole pipeline: ingest → fit → linear plant → calibration → validation (and the
//! `[[simulate]]` scenarios) → report, each stage's result handed to the next, every output
//! returned as an [`Artifact`] for the binary to write.

use crate::config::PipelineFile;
use crate::error::{Context, Result};
use crate::inputs::load_params;
use crate::outputs::{RunSummary, Summary};
use crate::progress::{Artifact, Obs};
use crate::stage::calibrate::{CalibrationStage, calibrate, calibration_artifacts, modes};
use crate::stage::fit::{FitStage, fit};
use crate::stage::validate::{Validation, validate};
use sandvib_ingest::Ingested;
use sandvib_model::Params;
use std::collections::BTreeMap;
use std::time::Instant;

/// Ingests every run of a pipeline, one after another, each with a note and its warnings.
pub fn ingest(file: &PipelineFile, obs: &Obs) -> Result<Vec<(String, Ingested)>> {
    let p = &file.pipeline;
    let vehicles = vehicles(file)?;
    let mut out = Vec::with_capacity(p.runs.len());
    for (i, r) in p.runs.iter().enumerate() {
        let ing = crate::logs::ingest_run(file, r, &p.channels[&r.channels])?;
        if let Some(params) = vehicles.get(&r.vehicle) {
            check_redundancy(&r.name, &r.log.to_string(), &ing, params)?;
        }
        for w in &ing.warnings {
            obs.warning(&w.message);
        }
        obs.note(&format!(
            "({}/{}) {}: {:.2} s at {} Hz, {} signals",
            i + 1,
            p.runs.len(),
            r.name,
            ing.run.duration(),
            p.ingest.rate,
            ing.run.signals.len()
        ));
        out.push((r.name.clone(), ing));
    }
    Ok(out)
}

/// Refuses a run whose channels disagree with each other through the vehicle by a unit's
/// factor (or beyond what physics allows): a fit on it would be confidently wrong.
fn check_redundancy(run: &str, log: &str, ing: &Ingested, params: &Params) -> Result<()> {
    let v = &params.vehicle;
    for c in sandvib_ingest::quality::redundancy(&ing.run, v.gear_ratio, v.tire_radius) {
        if let Some(message) = c.fault {
            return Err(crate::PipelineError::DataFault {
                run: run.to_string(),
                log: log.to_string(),
                channel: c.channel.to_string(),
                message,
            });
        }
    }
    Ok(())
}

/// Every run of the pipeline ingested and checked ([`ingest`]: a run that is refused stops
/// here, naming it), and what ingest found in each (`sandvib inspect PIPELINE.toml`).
pub fn data_quality(
    file: &PipelineFile,
    obs: &Obs,
) -> Result<Vec<crate::data_quality::RunQuality>> {
    let runs = ingest(file, obs)?;
    Ok(runs
        .iter()
        .zip(&file.pipeline.runs)
        .map(|((name, ing), entry)| {
            crate::data_quality::RunQuality::of(name, entry.log.0.len(), ing)
        })
        .collect())
}

/// Every vehicle's parameters with the pipeline's sand file.
pub fn vehicles(file: &PipelineFile) -> Result<BTreeMap<String, Params>> {
    let sand = file.resolve(&file.pipeline.sand);
    let mut params = BTreeMap::new();
    for (name, v) in &file.pipeline.vehicles {
        let p = load_params(&file.resolve(v), &sand)
            .context_of(|| format!("{}: vehicle `{name}`", file.origin()))?;
        params.insert(name.clone(), p);
    }
    Ok(params)
}

/// Where the outputs go as soon as a stage has made them: a stage that fails later leaves
/// the earlier stages' files (a refused calibration still leaves `fit.json`).
pub trait Sink {
    fn put(&mut self, artifact: Artifact) -> std::io::Result<()>;
}

/// Collects the artifacts in memory (tests, and callers that write them elsewhere).
impl Sink for Vec<Artifact> {
    fn put(&mut self, artifact: Artifact) -> std::io::Result<()> {
        self.push(artifact);
        Ok(())
    }
}

/// Hands one artifact to the sink.
pub fn put(sink: &mut dyn Sink, a: Artifact) -> Result<()> {
    let path = a.path.clone();
    sink.put(a)
        .map_err(|source| crate::PipelineError::Write { path, source })
}

fn put_all(sink: &mut dyn Sink, artifacts: impl IntoIterator<Item = Artifact>) -> Result<()> {
    artifacts.into_iter().try_for_each(|a| put(sink, a))
}

/// One aligned run in `ingest.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IngestedRun {
    pub attachments: Vec<String>,
    pub duration_s: f64,
    /// The aligned CSV, beside ingest.json.
    pub file: String,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub rate_hz: f64,
    pub run: String,
    pub samples: usize,
    pub signals: Vec<String>,
    pub t0_ns: i64,
    pub warnings: Vec<sandvib_model::Warning>,
    /// What ingest found in the run, as `fit.json` and `summary.json` carry it.
    pub data_quality: crate::data_quality::RunQuality,
}

/// `ingest.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IngestReport {
    pub runs: Vec<IngestedRun>,
}

/// `sandvib ingest`: one aligned CSV per run and `ingest.json` with what was read.
pub fn ingest_outputs(file: &PipelineFile, obs: &Obs, sink: &mut dyn Sink) -> Result<usize> {
    let runs = ingest(file, obs)?;
    let mut report = IngestReport { runs: Vec::new() };
    for ((name, ing), entry) in runs.iter().zip(&file.pipeline.runs) {
        let csv = format!("{name}.csv");
        put(
            sink,
            Artifact::new(csv.clone(), sandvib_ingest::to_csv(&ing.frame)?),
        )?;
        report.runs.push(IngestedRun {
            attachments: ing
                .meta
                .attachments
                .iter()
                .map(|a| a.name.clone())
                .collect(),
            duration_s: ing.run.duration(),
            file: csv,
            metadata: ing.meta.metadata.clone(),
            rate_hz: ing.run.rate,
            run: name.clone(),
            samples: ing.run.t.len(),
            signals: ing.run.signals.keys().cloned().collect(),
            t0_ns: ing.run.t0_ns,
            warnings: ing.warnings.clone(),
            data_quality: crate::data_quality::RunQuality::of(name, entry.log.0.len(), ing),
        });
    }
    put(sink, Artifact::json("ingest.json", &report))?;
    Ok(runs.len())
}

/// What a pipeline run produced besides its files: the results the binary prints.
#[derive(Debug)]
pub struct Outputs {
    pub fit: FitStage,
    pub modes: crate::stage::calibrate::Modes,
    pub calibration: CalibrationStage,
    pub validation: Validation,
    pub summary: Summary,
}

/// The stage clock: wall time per stage for `summary.json`, and the observer's begin/end.
struct Stages<'a> {
    obs: &'a Obs,
    start: Instant,
    done: Vec<(&'static str, f64)>,
}

impl Stages<'_> {
    fn begin(&mut self, k: usize, name: &'static str, what: &str) {
        self.obs.stage(k, 6, name, what);
        self.start = Instant::now();
    }
    fn end(&mut self, name: &'static str) {
        let s = self.start.elapsed().as_secs_f64();
        self.obs.stage_done(name, s);
        self.done.push((name, s));
    }
}

/// Per run, what `summary.json` says of it.
fn run_summaries(runs: &[(String, Ingested)], file: &PipelineFile) -> Vec<RunSummary> {
    runs.iter()
        .zip(&file.pipeline.runs)
        .map(|((name, ing), entry)| RunSummary {
            run: name.clone(),
            log: entry.log.to_string(),
            vehicle: entry.vehicle.clone(),
            role: entry.role,
            control: entry.control,
            calibration: entry.calibration.clone(),
            start_utc: ing.start_ns.map(sandvib_ingest::utc::format),
            duration_s: ing.run.duration(),
            samples: ing.run.t.len(),
            signals: ing.run.signals.keys().cloned().collect(),
            warnings: ing.warnings.clone(),
            data_quality: Some(crate::data_quality::RunQuality::of(
                name,
                entry.log.0.len(),
                ing,
            )),
        })
        .collect()
}

/// Runs the pipeline of `file` through every stage; every output goes to `sink`.
pub fn run(file: &PipelineFile, obs: &Obs, sink: &mut dyn Sink) -> Result<Outputs> {
    let total = Instant::now();
    let p = &file.pipeline;
    let vehicles = vehicles(file)?;
    let mut st = Stages {
        obs,
        start: Instant::now(),
        done: Vec::new(),
    };

    st.begin(1, "ingest", &format!("{} run(s)", p.runs.len()));
    let mut runs = ingest(file, obs)?;
    st.end("ingest");
    let run_summaries = run_summaries(&runs, file);
    let logs_start_ns = runs.iter().filter_map(|(_, ing)| ing.start_ns).min();

    st.begin(2, "fit", "sand and traction parameters");
    let fit = fit(file, &mut runs, &vehicles, obs)?;
    put_all(sink, fit.artifacts())?;
    // Every vehicle gets the fitted values (the sand is shared by all runs).
    let params: BTreeMap<String, Params> = vehicles
        .keys()
        .map(|name| (name.clone(), fit.apply_vehicle(name).0))
        .collect();
    st.end("fit");

    st.begin(
        3,
        "linearize",
        &format!("G_p(s) of {} vehicle(s)", params.len()),
    );
    let modes = modes(&params)?;
    put_all(sink, [Artifact::json("modes.json", &modes)])?;
    st.end("linearize");

    st.begin(4, "synthesize", "the vibration controller");
    let calibration = calibrate(file, &fit, &params, obs)?;
    let mut cal_files = calibration_artifacts(&calibration.calibration);
    let dcm = cal_files[0].bytes.clone();
    cal_files.extend(calibration.merged.clone());
    put_all(sink, cal_files)?;
    st.end("synthesize");

    st.begin(
        5,
        "validate",
        &format!("{} run(s), {} scenario(s)", p.runs.len(), p.simulate.len()),
    );
    let mut validation = validate(file, &runs, &params, &fit, &calibration.calibration, obs)?;
    validation
        .report
        .prepend_verdicts(vec![calibration.verdict()]);
    let scenarios = crate::stage::simulate::simulate_scenarios(file, &params, obs)?;
    put_all(
        sink,
        [Artifact::json("validation.json", &validation.report)],
    )?;
    put_all(sink, scenarios.iter().map(|s| s.csv.clone()))?;
    st.end("validate");

    st.begin(6, "report", "plots and report.html");
    let inputs = crate::stage::report::ReportInputs {
        file,
        ingested: &runs,
        params: &params,
        fit: &fit,
        calibration: &calibration,
        validation: &validation,
        scenarios: &scenarios,
    };
    put_all(sink, crate::stage::report::report(&inputs, &dcm)?)?;
    st.end("report");

    let summary = Summary {
        tool: crate::tool(),
        pipeline: file.origin(),
        logs_start_ns,
        logs_start_utc: logs_start_ns.map(sandvib_ingest::utc::format),
        runs: run_summaries,
        simulations: scenarios.iter().map(|s| s.summary.clone()).collect(),
        stages_s: st
            .done
            .iter()
            .map(|(n, s)| ((*n).to_string(), *s))
            .collect(),
        total_s: total.elapsed().as_secs_f64(),
    };
    put_all(sink, [Artifact::json("summary.json", &summary)])?;
    Ok(Outputs {
        fit,
        modes,
        calibration,
        validation,
        summary,
    })
}
