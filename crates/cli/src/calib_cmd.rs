//! `sandvib synthesize` and `sandvib diff-cal`: the vibration controller's calibration.

use crate::files::{ModelFiles, read_text, write_atomic};
use crate::linearize::region_of;
use anyhow::{Context, Result};
use sandvib_calib::{
    Calibration, Provenance, diff, from_cdfx, from_dcm, from_json, parse_cdfx, parse_dcm, to_cdfx,
    to_dcm, to_json,
};
use sandvib_model::control::{Design, FILTER_NAMES};
use sandvib_model::{Gp, Params, Region};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    #[command(flatten)]
    model: ModelFiles,
    /// Output directory for calibration.dcm and calibration.json.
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

/// The pipeline's `[calibration]` table: how `sandvib run` synthesizes the controller.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationConfig {
    /// The vehicle (a key of `[vehicles]`) the controller is for; default: the vehicle of the
    /// first control-on run, else the first vehicle.
    #[serde(default)]
    pub vehicle: Option<String>,
    /// `linear`, `nonlinear` or `operating`.
    #[serde(default = "default_region")]
    pub region: String,
    /// Slip speed of the operating point, m/s (with region = "operating").
    #[serde(default)]
    pub slip: Option<f64>,
    #[serde(default = "default_k")]
    pub k: f64,
    /// Control period, s.
    #[serde(default = "default_ts")]
    pub ts: f64,
    /// No calibration is written when a speed channel of a fit run fits worse than this, %.
    #[serde(default = "default_min_fit")]
    pub min_fit_percent: f64,
    /// The ECU's A2L file (relative to the pipeline file): the calibration is checked against
    /// it before anything is written.
    #[serde(default)]
    pub a2l: Option<String>,
    /// sandvib's label → the ECU's label; the files are written with the ECU's names.
    #[serde(default)]
    pub labels: BTreeMap<String, String>,
}

/// Checks a `[calibration.labels]` map: every key is a label sandvib writes, every ECU name
/// is a plain identifier used once.
pub fn check_labels(labels: &BTreeMap<String, String>, origin: &str) -> Result<()> {
    let own = sandvib_calib::own_labels();
    let mut seen = BTreeMap::new();
    for (ours, ecu) in labels {
        if !own.contains(ours) {
            anyhow::bail!(
                "{origin}: [calibration.labels] `{ours}` is not a label sandvib writes (labels: {})",
                own.join(", ")
            );
        }
        let ident = !ecu.is_empty()
            && ecu
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '[' | ']'));
        if !ident {
            anyhow::bail!(
                "{origin}: [calibration.labels] `{ours}` = \"{ecu}\" is not an ECU label (letters, digits, _ . [ ])"
            );
        }
        if let Some(other) = seen.insert(ecu.clone(), ours.clone()) {
            anyhow::bail!(
                "{origin}: [calibration.labels] `{other}` and `{ours}` both map to `{ecu}`"
            );
        }
    }
    Ok(())
}

fn default_region() -> String {
    "nonlinear".into()
}
fn default_k() -> f64 {
    1.0
}
fn default_ts() -> f64 {
    1e-3
}
fn default_min_fit() -> f64 {
    90.0
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

/// The provenance a fit.json gives: its log hashes, and the fit percent of every run and
/// channel (`run/channel`). With `min_fit_percent`, a speed channel below it is an error.
pub fn fit_provenance(
    fit: &Path,
    min_fit_percent: Option<f64>,
) -> Result<(BTreeMap<String, String>, BTreeMap<String, f64>)> {
    let v: serde_json::Value = serde_json::from_str(&read_text(fit)?)
        .with_context(|| format!("{}: not valid JSON", fit.display()))?;
    fit_provenance_of(&v, &fit.display().to_string(), min_fit_percent)
}

/// [`fit_provenance`] of a fit.json already in memory; `origin` names it in messages.
pub fn fit_provenance_of(
    v: &serde_json::Value,
    origin: &str,
    min_fit_percent: Option<f64>,
) -> Result<(BTreeMap<String, String>, BTreeMap<String, f64>)> {
    let logs = v["logs"]
        .as_object()
        .map(|o| {
            o.iter()
                .filter_map(|(k, h)| h.as_str().map(|h| (k.clone(), h.to_string())))
                .collect()
        })
        .unwrap_or_default();
    let mut quality = BTreeMap::new();
    let runs = v["fit_percent"]
        .as_object()
        .with_context(|| format!("{origin}: no `fit_percent`"))?;
    for (run, chans) in runs {
        for (ch, fp) in chans.as_object().into_iter().flatten() {
            let Some(fp) = fp.as_f64() else { continue };
            if let Some(min) = min_fit_percent
                && ch.ends_with("_speed")
                && fp < min
            {
                anyhow::bail!(
                    "{origin}: run `{run}` channel `{ch}` has fit {fp:.2} %, below the required {min} %; no calibration is written"
                );
            }
            quality.insert(format!("{run}/{ch}"), fp);
        }
    }
    Ok((logs, quality))
}

/// Designs and checks the controller; nothing is returned that failed a check.
pub fn synthesize(
    p: &Params,
    region: Region,
    k: f64,
    ts: f64,
    provenance: Provenance,
) -> Result<(Calibration, sandvib_model::control::Checks)> {
    let f = Gp::new(p, region)?
        .factor()
        .context("factoring G_p for the controller")?;
    let d = Design::new(&f, k, ts)?;
    let checks = d
        .check()
        .context("the synthesized controller failed a check; no calibration is written")?;
    Ok((Calibration::from_design(&d, provenance), checks))
}

/// Checks the calibration against the ECU's A2L (when given), then writes calibration.dcm,
/// calibration.cdfx and calibration.json into `out`; a refused calibration writes nothing.
pub fn write_calibration(out: &Path, c: &Calibration, a2l: Option<&Path>) -> Result<()> {
    if let Some(path) = a2l {
        let desc = sandvib_calib::parse_a2l(&read_text(path)?, &path.display().to_string())?;
        sandvib_calib::check_a2l(&desc, c).context("no calibration is written")?;
        eprintln!(
            "      every label is a characteristic of {} with its size, inside its limits",
            path.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    write_atomic(&out.join("calibration.dcm"), to_dcm(c).as_bytes())?;
    write_atomic(&out.join("calibration.cdfx"), to_cdfx(c).as_bytes())?;
    write_atomic(&out.join("calibration.json"), to_json(c).as_bytes())
}

pub fn run_synthesize(args: &SynthArgs) -> Result<()> {
    let p = args.model.load()?;
    let region = region_of(&args.region, args.slip)?;
    let (logs, fit_quality) = match &args.fit {
        Some(f) => fit_provenance(f, args.min_fit_percent)?,
        None => Default::default(),
    };
    let provenance = Provenance {
        tool: format!("sandvib {}", env!("CARGO_PKG_VERSION")),
        source: format!(
            "{} + {} ({} region)",
            args.model.vehicle.display(),
            args.model.sand.display(),
            region.label()
        ),
        logs,
        fit_quality,
        labels: BTreeMap::new(),
    };
    let (c, checks) = synthesize(&p, region, args.k, args.ts, provenance)?;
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
    write_calibration(&args.out, &c, args.a2l.as_deref())?;
    eprintln!(
        "wrote {0}/calibration.dcm, {0}/calibration.cdfx and {0}/calibration.json",
        args.out.display()
    );
    Ok(())
}

/// A calibration file's format, from its extension (DCM when it has none we know).
fn format_of(path: &Path) -> &'static str {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("json") => "json",
        Some("cdfx") => "cdfx",
        _ => "dcm",
    }
}

/// Reads a calibration from a `.dcm`, `.cdfx` or `.json` file.
pub fn load_calibration(path: &Path) -> Result<Calibration> {
    let text = read_text(path)?;
    let origin = path.display().to_string();
    Ok(match format_of(path) {
        "json" => from_json(&text, &origin)?,
        "cdfx" => from_cdfx(&text, &origin)?,
        _ => from_dcm(&text, &origin)?,
    })
}

/// Every label of a calibration file of any format, for `diff-cal`: DCM and CDFX as they
/// are (labels of other tools included), JSON through the calibration it holds.
fn labels_of(path: &Path) -> Result<sandvib_calib::Dcm> {
    let text = read_text(path)?;
    let origin = path.display().to_string();
    Ok(match format_of(path) {
        "json" => parse_dcm(&to_dcm(&from_json(&text, &origin)?), &origin)?,
        "cdfx" => parse_cdfx(&text, &origin)?,
        _ => parse_dcm(&text, &origin)?,
    })
}

pub fn run_diff(a: &Path, b: &Path) -> Result<bool> {
    let da = labels_of(a)?;
    let db = labels_of(b)?;
    let changes = diff(&da, &db);
    if changes.is_empty() {
        println!("no values differ");
        return Ok(false);
    }
    println!(
        "{:<20} {:>5} {:>24} {:>24} {:>10}",
        "entry",
        "index",
        a.display(),
        b.display(),
        "change"
    );
    for c in &changes {
        let fmt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:e}"));
        let rel = match (c.old, c.new) {
            (Some(x), Some(y)) if x != 0.0 => format!("{:+.3} %", 100.0 * (y - x) / x.abs()),
            _ => "-".into(),
        };
        let idx = c.index.map_or(String::new(), |i| i.to_string());
        println!(
            "{:<20} {:>5} {:>24} {:>24} {:>10}",
            c.name,
            idx,
            fmt(c.old),
            fmt(c.new),
            rel
        );
    }
    Ok(true)
}
