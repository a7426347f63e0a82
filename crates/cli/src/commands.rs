//! The subcommands that run the pipeline's stages: each reads its arguments, calls
//! `sandvib_pipeline`, prints what it got and writes the outputs through [`DirSink`].

use crate::files::{DirSink, ModelFiles, prepare_out_dir, write_atomic};
use crate::terminal::{Terminal, print_fit};
use anyhow::{Context, Result, bail};
use sandvib_calib::{Provenance, diff};
use sandvib_model::control::FILTER_NAMES;
use sandvib_pipeline::inputs::load_calibration;
use sandvib_pipeline::inputs::{load_scenario, read_text};
use sandvib_pipeline::run::Sink;
use sandvib_pipeline::stage::calibrate::{
    analyse, calibration_artifacts, check_a2l, diff_table, merge_files, read_labels, region_of,
    synthesize,
};
use sandvib_pipeline::stage::simulate::{simulate_with, to_csv};
use sandvib_pipeline::{FitReport, Obs, PipelineFile};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub fn terminal() -> Obs {
    Arc::new(Terminal)
}

/// `sandvib run`: every stage into `out`.
pub fn run(pipeline: &Path, out: &Path, force: bool) -> Result<()> {
    let total = std::time::Instant::now();
    let file = PipelineFile::load(pipeline)?;
    prepare_out_dir(out, force)?;
    let mut sink = DirSink::new(out);
    let o = sandvib_pipeline::run::run(&file, &terminal(), &mut sink)?;
    print_fit(&o.fit);
    for (name, regions) in &o.modes {
        for m in regions.values() {
            println!("{name}: {m}");
        }
    }
    let cal = &o.calibration;
    eprintln!(
        "f_p1 = {:.4} Hz for `{}`, |1 - H(e^(j omega_p1 T_s))| = {:.2e}",
        cal.calibration.omega_p1 / std::f64::consts::TAU,
        cal.vehicle,
        cal.checks.zeroing
    );
    let verdicts = &o.validation.report.verdicts;
    let failed: Vec<_> = verdicts.iter().filter(|v| !v.passed).collect();
    println!(
        "{} of {} checks pass",
        verdicts.len() - failed.len(),
        verdicts.len()
    );
    for v in &failed {
        println!(
            "FAIL {}: {} (threshold {}): {}",
            v.check, v.value, v.threshold, v.reason
        );
    }
    let report = out.join("report.html");
    eprintln!(
        "{} files in {} ({:.1} s); open {}",
        sink.written,
        out.display(),
        total.elapsed().as_secs_f64(),
        report.display()
    );
    if !failed.is_empty() {
        bail!(
            "{} of {} validation checks fail; see {}",
            failed.len(),
            verdicts.len(),
            report.display()
        );
    }
    Ok(())
}

/// `sandvib fit`: ingest and fit; writes fit.json and sand-fitted.toml.
pub fn fit(pipeline: &Path, out: &Path, force: bool) -> Result<()> {
    let file = PipelineFile::load(pipeline)?;
    prepare_out_dir(out, force)?;
    let obs = terminal();
    eprintln!("[1/2] ingesting {} run(s)", file.pipeline.runs.len());
    let vehicles = sandvib_pipeline::run::vehicles(&file)?;
    let mut runs = sandvib_pipeline::run::ingest(&file, &obs)?;
    eprintln!("[2/2] fitting");
    let fit = sandvib_pipeline::stage::fit::fit(&file, &mut runs, &vehicles, &obs)?;
    print_fit(&fit);
    let mut sink = DirSink::new(out);
    for a in fit.artifacts() {
        sink.put(a)?;
    }
    eprintln!("wrote {0}/fit.json and {0}/sand-fitted.toml", out.display());
    Ok(())
}

/// `sandvib ingest`: one aligned CSV per run and ingest.json.
pub fn ingest(pipeline: &Path, out: &Path, force: bool) -> Result<()> {
    let file = PipelineFile::load(pipeline)?;
    prepare_out_dir(out, force)?;
    eprintln!("ingesting {} run(s)", file.pipeline.runs.len());
    let n = sandvib_pipeline::run::ingest_outputs(&file, &terminal(), &mut DirSink::new(out))?;
    eprintln!("wrote {n} aligned run(s) to {}", out.display());
    Ok(())
}

/// `sandvib generate`: a plan's runs as logger files.
pub fn generate(plan: &Path, out: &Path, force: bool, truth: bool) -> Result<()> {
    prepare_out_dir(out, force)?;
    sandvib_pipeline::generate::logs(plan, truth, &terminal(), &mut DirSink::new(out))?;
    Ok(())
}

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    model: ModelFiles,
    /// Scenario file: torque profile, initial speed, duration, optional surface.
    #[arg(long)]
    scenario: PathBuf,
    /// Output CSV file.
    #[arg(long)]
    out: PathBuf,
    /// Close the loop with the vibration controller of this calibration (.dcm, .cdfx or .json):
    /// the scenario's torque becomes the torque request.
    #[arg(long)]
    calibration: Option<PathBuf>,
}

/// `sandvib simulate`.
pub fn simulate(args: &SimulateArgs) -> Result<()> {
    let p = args.model.load()?;
    let sc = load_scenario(&args.scenario)?;
    let cal = args
        .calibration
        .as_deref()
        .map(load_calibration)
        .transpose()?;
    let (tr, req) = simulate_with(&p, &sc, &args.scenario, cal.as_ref())?;
    write_atomic(&args.out, to_csv(&tr, &req).as_bytes())?;
    eprintln!("wrote {} samples to {}", tr.t.len(), args.out.display());
    Ok(())
}

#[derive(Debug, clap::Args)]
pub struct LinearizeArgs {
    #[command(flatten)]
    model: ModelFiles,
    /// Traction region: linear (K = K_t), nonlinear (K = K_slip), or operating (K = dF/ds at --slip).
    #[arg(long, value_parser = ["linear", "nonlinear", "operating"], default_value = "nonlinear")]
    region: String,
    /// Slip speed of the operating point, m/s (with --region operating).
    #[arg(long)]
    slip: Option<f64>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// `sandvib linearize`.
pub fn linearize(args: &LinearizeArgs) -> Result<()> {
    let p = args.model.load()?;
    let region = region_of(&args.region, args.slip).context("--region/--slip")?;
    let (_, _, modes) = analyse(&p, region)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&modes)?);
    } else {
        print!("{modes}");
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    #[command(flatten)]
    model: ModelFiles,
    /// Output directory for calibration.dcm, .cdfx and .json.
    #[arg(long)]
    out: PathBuf,
    /// Region of the plant the controller is designed on.
    #[arg(long, value_parser = ["linear", "nonlinear", "operating"], default_value = "nonlinear")]
    region: String,
    /// Slip speed of the operating point, m/s (with --region operating).
    #[arg(long)]
    slip: Option<f64>,
    /// Band-pass gain k of eq (16); 1 is perfect zeroing.
    #[arg(long, default_value_t = 1.0)]
    k: f64,
    /// Control period, s.
    #[arg(long, default_value_t = 1e-3)]
    ts: f64,
    /// The fit.json the sand file came from: its fit quality and input-log hashes go into the
    /// calibration's provenance.
    #[arg(long)]
    fit: Option<PathBuf>,
    /// Refuse to write a calibration when any speed channel of any fit run has a lower fit
    /// percent than this (needs --fit).
    #[arg(long, requires = "fit")]
    min_fit_percent: Option<f64>,
    /// The ECU's A2L: every label must be a CHARACTERISTIC of matching kind and size, every
    /// value inside its limits; otherwise nothing is written.
    #[arg(long)]
    a2l: Option<PathBuf>,
}

/// `sandvib synthesize`.
pub fn synthesize_cmd(args: &SynthArgs) -> Result<()> {
    let mut p = args.model.load()?;
    let region = region_of(&args.region, args.slip).context("--region/--slip")?;
    let (mut logs, mut fit_quality, mut estimated) = Default::default();
    if let Some(f) = &args.fit {
        let origin = f.display().to_string();
        let report = FitReport::from_json(&read_text(f)?, &origin)?;
        (logs, fit_quality) = report.provenance(&origin, args.min_fit_percent)?;
        (p, estimated) = report.estimated_vehicle(&p);
    }
    let provenance = Provenance {
        tool: sandvib_pipeline::tool(),
        source: format!(
            "{} + {} ({} region{estimated})",
            args.model.vehicle.display(),
            args.model.sand.display(),
            region.label()
        ),
        logs,
        fit_quality,
        labels: BTreeMap::new(),
    };
    let (c, _, checks) = synthesize(&p, region, args.k, args.ts, provenance)?;
    println!(
        "G_p1: omega_p1 = {:.6} rad/s ({:.4} Hz), zeta_p1 = {:.6}, omega_z1 = {:.6} rad/s, zeta_z1 = {:.6}, M_p1 = {:.6}",
        c.omega_p1,
        c.omega_p1 / std::f64::consts::TAU,
        c.zeta_p1,
        c.omega_z1,
        c.zeta_z1,
        c.m_p1
    );
    println!("checks (T_s = {} s, k = {}):", c.ts, c.k);
    for (i, name) in FILTER_NAMES.iter().enumerate() {
        println!(
            "  {name:<12} pole radius {:.6}   response error {:.4} % of peak",
            checks.pole_radius[i],
            100.0 * checks.response_error[i]
        );
    }
    println!("  |1 - H(e^(j omega_p1 T_s))| = {:.3e}", checks.zeroing);
    if let Some(a2l) = &args.a2l {
        check_a2l(a2l, &c)?;
        eprintln!(
            "every label is a characteristic of {} with its size, inside its limits",
            a2l.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut sink = DirSink::new(&args.out);
    for a in calibration_artifacts(&c) {
        sink.put(a)?;
    }
    eprintln!(
        "wrote {0}/calibration.dcm, {0}/calibration.cdfx and {0}/calibration.json",
        args.out.display()
    );
    Ok(())
}

/// `sandvib merge-cal`: the controller into the ECU's own calibration file.
pub fn merge_cal(
    ecu: &Path,
    controller: &Path,
    out: &Path,
    a2l: Option<&Path>,
    force: bool,
) -> Result<()> {
    if out.exists() && !force {
        bail!("{} exists (--force replaces it)", out.display());
    }
    let merged = merge_files(ecu, controller, out, a2l)?;
    write_atomic(out, &merged.bytes)?;
    eprintln!(
        "wrote {}: {}",
        out.display(),
        merged.summary(&ecu.display().to_string())
    );
    Ok(())
}

/// `sandvib diff-cal`; returns whether any value differs.
pub fn diff_cal(a: &Path, b: &Path) -> Result<bool> {
    let changes = diff(&read_labels(a)?, &read_labels(b)?);
    let (a, b) = (a.display().to_string(), b.display().to_string());
    crate::terminal::out(&diff_table(&a, &b, &changes))?;
    Ok(!changes.is_empty())
}
