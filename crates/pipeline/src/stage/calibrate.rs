//! The linear plant and the calibration stage: `G_p(s)` of every vehicle with the fitted
//! sand (`modes.json`), and the vibration controller (SPEC §5) synthesized, checked and
//! written as DCM, CDFX and JSON, with the fit's provenance and the calibration gate.

use crate::config::{CalibrationConfig, Control, PipelineFile};
use crate::error::{Context, PipelineError, Result};
use crate::inputs::read_tool_text;
use crate::progress::{Artifact, Obs};
use crate::stage::fit::FitStage;
use sandvib_calib::{Calibration, Provenance, to_cdfx, to_dcm, to_json};
use sandvib_model::control::{Checks, Design};
use sandvib_model::{Factored, Gp, Params, Region};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// A region by its name in the pipeline file or on the command line.
pub fn region_of(name: &str, slip: Option<f64>) -> Result<Region> {
    let bad = |m: &str| PipelineError::invalid("region", m);
    Ok(match (name, slip) {
        ("linear", None) => Region::Linear,
        ("nonlinear", None) => Region::NonLinear,
        ("operating", Some(s)) if s.is_finite() => Region::Operating { slip: s },
        ("operating", _) => return Err(bad("`operating` needs a finite slip speed in m/s")),
        (_, Some(_)) => return Err(bad("a slip speed is only used with `operating`")),
        (other, None) => return Err(bad(&format!("unknown region {other:?}"))),
    })
}

/// One pole or zero pair of `G_p`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ModeFigures {
    pub freq_hz: f64,
    pub omega_rad_s: f64,
    pub zeta: f64,
}

/// `G_p(s)` of one vehicle in one region, as `modes.json` and `linearize --json` give it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantModes {
    /// Denominator coefficients, s⁴ … s⁰.
    pub alpha: [f64; 5],
    /// Numerator coefficients, s⁴ … s⁰.
    pub beta: [f64; 5],
    pub m_p: f64,
    pub m_p1: f64,
    pub poles: Vec<ModeFigures>,
    pub region: String,
    pub traction_slope: f64,
    pub zeros: Vec<ModeFigures>,
}

/// The table `sandvib linearize` prints.
impl std::fmt::Display for PlantModes {
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let m = self;
        writeln!(
            out,
            "G_p(s), {} region (traction slope K = {:.6} N s/m)",
            m.region, m.traction_slope
        )?;
        writeln!(out, "  factor   freq [Hz]   zeta")?;
        let named = [("pole 1", &m.poles[0]), ("pole 2", &m.poles[1])]
            .into_iter()
            .chain([("zero 1", &m.zeros[0]), ("zero 2", &m.zeros[1])]);
        for (name, f) in named {
            writeln!(out, "  {name}  {:>10.4}  {:>7.4}", f.freq_hz, f.zeta)?;
        }
        writeln!(out, "  M_p = {:.6}   M_p1 = {:.6}", m.m_p, m.m_p1)?;
        let coef = |c: &[f64; 5]| {
            c.iter()
                .map(|v| format!("{v:.6e}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        writeln!(out, "  alpha (s^4..s^0) = [{}]", coef(&m.alpha))?;
        writeln!(out, "  beta  (s^4..s^0) = [{}]", coef(&m.beta))
    }
}

/// `G_p`, its factors, and their figures.
pub fn analyse(p: &Params, region: Region) -> Result<(Gp, Factored, PlantModes)> {
    let gp = Gp::new(p, region)?;
    let f = gp.factor()?;
    let modes = |m: &[sandvib_model::Mode]| {
        m.iter()
            .map(|m| ModeFigures {
                freq_hz: m.freq_hz(),
                omega_rad_s: m.omega,
                zeta: m.zeta,
            })
            .collect()
    };
    let figures = PlantModes {
        alpha: gp.alpha,
        beta: gp.beta,
        m_p: f.m_p,
        m_p1: f.m_p1(),
        poles: modes(&f.poles),
        region: region.label().to_string(),
        traction_slope: gp.slope,
        zeros: modes(&f.zeros),
    };
    Ok((gp, f, figures))
}

/// `modes.json`: per vehicle, the linear and the non-linear region.
pub type Modes = BTreeMap<String, BTreeMap<String, PlantModes>>;

/// Every vehicle's plant in both regions.
pub fn modes(params: &BTreeMap<String, Params>) -> Result<Modes> {
    let mut out = Modes::new();
    for (name, p) in params {
        let mut per_region = BTreeMap::new();
        for (key, region) in [("linear", Region::Linear), ("nonlinear", Region::NonLinear)] {
            let (_, _, m) = analyse(p, region).context_of(|| format!("vehicle `{name}`"))?;
            per_region.insert(key.to_string(), m);
        }
        out.insert(name.clone(), per_region);
    }
    Ok(out)
}

/// Checks a `[calibration.labels]` map: every key is a label sandvib writes, every ECU name
/// is a plain identifier used once.
pub fn check_labels(labels: &BTreeMap<String, String>, origin: &str) -> Result<()> {
    let own = sandvib_calib::own_labels();
    let mut seen = BTreeMap::new();
    for (ours, ecu) in labels {
        if !own.contains(ours) {
            return Err(PipelineError::invalid(
                origin,
                format!(
                    "[calibration.labels] `{ours}` is not a label sandvib writes (labels: {})",
                    own.join(", ")
                ),
            ));
        }
        let ident = !ecu.is_empty()
            && ecu
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '[' | ']'));
        if !ident {
            return Err(PipelineError::invalid(
                origin,
                format!(
                    "[calibration.labels] `{ours}` = \"{ecu}\" is not an ECU label (letters, digits, _ . [ ])"
                ),
            ));
        }
        if let Some(other) = seen.insert(ecu.clone(), ours.clone()) {
            return Err(PipelineError::invalid(
                origin,
                format!("[calibration.labels] `{other}` and `{ours}` both map to `{ecu}`"),
            ));
        }
    }
    Ok(())
}

/// Designs and checks the controller; nothing is returned that failed a check.
pub fn synthesize(
    p: &Params,
    region: Region,
    k: f64,
    ts: f64,
    provenance: Provenance,
) -> Result<(Calibration, Design, Checks)> {
    let f = Gp::new(p, region)?
        .factor()
        .context_of(|| "factoring G_p for the controller")?;
    let d = Design::new(&f, k, ts)?;
    let checks = d
        .check()
        .context_of(|| "the synthesized controller failed a check; no calibration is written")?;
    Ok((Calibration::from_design(&d, provenance), d, checks))
}

/// The characteristics of an ECU's A2L file.
pub fn load_a2l(path: &Path) -> Result<sandvib_calib::A2l> {
    // a2lfile reads the file itself: its `/include`s relative to the including file, and
    // the encodings tools write (a byte-order mark, UTF-16, Latin-1).
    let origin = path.display().to_string();
    let (file, _) = sandvib_calib::a2lfile::load(path, None, false).map_err(|e| {
        sandvib_calib::CalibError::Content {
            origin: origin.clone(),
            message: format!("not a readable A2L file: {e}"),
        }
    })?;
    Ok(sandvib_calib::from_a2l_file(&file, &origin))
}

/// Checks a calibration against the ECU's A2L file.
pub fn check_a2l(path: &Path, c: &Calibration) -> Result<()> {
    let desc = load_a2l(path)?;
    sandvib_calib::check_a2l(&desc, c).context_of(|| "no calibration is written")
}

/// The controller's calibration merged into the ECU's own calibration file `base` (a DCM
/// or CDFX, by its extension), checked against the A2L when one is given
/// ([`sandvib_calib::merge`]); nothing is written by it.
pub fn merge_into(
    base: &Path,
    c: &Calibration,
    a2l: Option<&Path>,
) -> Result<sandvib_calib::merge::Merged> {
    use sandvib_calib::merge::{Base, Format, merge};
    let format = match crate::inputs::extension(base).as_deref() {
        Some("dcm") => Format::Dcm,
        Some("cdfx") => Format::Cdfx,
        other => {
            return Err(sandvib_calib::CalibError::Content {
                origin: base.display().to_string(),
                message: format!(
                    "an ECU calibration to merge into is a .dcm or a .cdfx, not `.{}`",
                    other.unwrap_or("")
                ),
            }
            .into());
        }
    };
    let bytes = std::fs::read(base).map_err(|source| PipelineError::Read {
        path: base.to_path_buf(),
        source,
    })?;
    let a2l = a2l.map(load_a2l).transpose()?;
    let origin = base.display().to_string();
    let merged = merge(
        &Base {
            bytes: &bytes,
            origin: &origin,
            format,
        },
        c,
        a2l.as_ref(),
    );
    merged.context_of(|| "nothing is merged")
}

/// `merge-cal`: the controller's calibration file (DCM, CDFX or JSON) merged into the ECU's
/// `ecu` for writing to `out`, which must not be `ecu` itself.
pub fn merge_files(
    ecu: &Path,
    controller: &Path,
    out: &Path,
    a2l: Option<&Path>,
) -> Result<sandvib_calib::merge::Merged> {
    if let (Ok(a), Ok(b)) = (ecu.canonicalize(), out.canonicalize())
        && a == b
    {
        return Err(sandvib_calib::CalibError::Content {
            origin: ecu.display().to_string(),
            message: format!(
                "the merged file {} would replace the ECU's calibration itself; write it beside it",
                out.display()
            ),
        }
        .into());
    }
    merge_into(ecu, &crate::inputs::load_calibration(controller)?, a2l)
}

/// The table `diff-cal` prints: one line per changed value, with its relative change, or
/// that no values differ.
pub fn diff_table(a: &str, b: &str, changes: &[sandvib_calib::Change]) -> String {
    use sandvib_calib::Value;
    if changes.is_empty() {
        return "no values differ\n".into();
    }
    let mut s = format!(
        "{:<20} {:>5} {a:>24} {b:>24} {:>10}\n",
        "entry", "index", "change"
    );
    for c in changes {
        let fmt = |v: &Option<Value>| v.as_ref().map_or("-".to_string(), Value::to_string);
        let rel = match (&c.old, &c.new) {
            (Some(Value::Number(x)), Some(Value::Number(y))) if *x != 0.0 => {
                format!("{:+.3} %", 100.0 * (y - x) / x.abs())
            }
            _ => "-".into(),
        };
        let idx = c.index.map_or(String::new(), |i| i.to_string());
        let (old, new) = (fmt(&c.old), fmt(&c.new));
        s += &format!("{:<20} {idx:>5} {old:>24} {new:>24} {rel:>10}\n", c.name);
    }
    s
}

/// Every label of a calibration file of any format, for `diff-cal`: DCM and CDFX as they
/// are (labels of other tools included), JSON through the calibration it holds.
pub fn read_labels(path: &Path) -> Result<sandvib_calib::Dcm> {
    use sandvib_calib::{from_json, parse_cdfx, parse_dcm};
    let (text, origin) = read_tool_text(path)?;
    Ok(match crate::inputs::extension(path).as_deref() {
        Some("json") => parse_dcm(&to_dcm(&from_json(&text, &origin)?), &origin)?,
        Some("cdfx") => parse_cdfx(&text, &origin)?,
        _ => parse_dcm(&text, &origin)?,
    })
}

/// `calibration.dcm`, `calibration.cdfx` and `calibration.json`.
pub fn calibration_artifacts(c: &Calibration) -> Vec<Artifact> {
    vec![
        Artifact::new("calibration.dcm", to_dcm(c)),
        Artifact::new("calibration.cdfx", to_cdfx(c)),
        Artifact::new("calibration.json", to_json(c)),
    ]
}

/// What the calibration stage hands on.
#[derive(Debug)]
pub struct CalibrationStage {
    /// The vehicle the controller is for.
    pub vehicle: String,
    pub calibration: Calibration,
    /// The design the calibration was made from (the report draws its continuous filters).
    pub design: Design,
    pub checks: Checks,
    /// `[calibration] base` with the controller merged in: the file to write and its bytes.
    pub merged: Option<Artifact>,
}

impl CalibrationStage {
    /// The verdict of the synthesis checks, the first of `validation.json`.
    pub fn verdict(&self) -> crate::Verdict {
        let radius = self.checks.pole_radius.iter().copied().fold(0.0, f64::max);
        crate::Verdict {
            check: format!("calibration checks ({})", self.vehicle),
            figure: Some("bode-controller".into()),
            limit: Some(1e-3),
            measured: Some(self.checks.zeroing),
            passed: true,
            reason: "every discrete filter passed the synthesis checks".into(),
            threshold: "stable, response within 1 %, |1 - H| < 1e-3".into(),
            value: format!(
                "|1 - H| = {:.1e}, largest pole radius {radius:.6}",
                self.checks.zeroing
            ),
        }
    }
}

/// The vehicle a calibration is for: `[calibration] vehicle`, else the vehicle of the first
/// control-on run, else the first vehicle.
fn calibration_vehicle(file: &PipelineFile, cfg: &CalibrationConfig) -> Result<String> {
    let p = &file.pipeline;
    let v = match &cfg.vehicle {
        Some(v) => v.clone(),
        None => p
            .runs
            .iter()
            .find(|r| r.control == Control::On)
            .map(|r| r.vehicle.clone())
            .or_else(|| p.vehicles.keys().next().cloned())
            .ok_or_else(|| PipelineError::invalid(file.origin(), "the pipeline has no vehicles"))?,
    };
    if !p.vehicles.contains_key(&v) {
        return Err(PipelineError::invalid(
            file.origin(),
            format!("[calibration] vehicle `{v}` is not in [vehicles]"),
        ));
    }
    Ok(v)
}

/// Synthesizes the controller for the pipeline's calibration vehicle with the fitted
/// parameters (`params`), after the gate on the fit ([`crate::FitReport::provenance`]) and
/// the A2L check when the pipeline names one.
pub fn calibrate(
    file: &PipelineFile,
    fit: &FitStage,
    params: &BTreeMap<String, Params>,
    obs: &Obs,
) -> Result<CalibrationStage> {
    let cfg = file.pipeline.calibration.clone().unwrap_or_default();
    let vehicle = calibration_vehicle(file, &cfg)?;
    let origin = format!("{} (fit stage)", file.origin());
    let (logs, fit_quality) = fit
        .report
        .provenance(&origin, Some(cfg.min_fit_percent))
        .context_of(
            || "the fit is not good enough for a calibration ([calibration] min_fit_percent)",
        )?;
    let region = region_of(&cfg.region, cfg.slip)
        .context_of(|| format!("{}: [calibration] region", file.origin()))?;
    // The plant is the vehicle with the values the fit estimated (they are the better
    // plant), and the calibration says which.
    let (_, estimated) = fit.apply_vehicle(&vehicle);
    let provenance = Provenance {
        tool: crate::tool(),
        source: format!(
            "{} (vehicle `{vehicle}`, fitted sand, {} region{estimated})",
            file.origin(),
            region.label()
        ),
        logs,
        fit_quality,
        labels: cfg.labels.clone(),
    };
    check_labels(&cfg.labels, &file.origin())?;
    let (calibration, design, checks) =
        synthesize(&params[&vehicle], region, cfg.k, cfg.ts, provenance)?;
    if let Some(a2l) = &cfg.a2l {
        let path = file.resolve(a2l);
        check_a2l(&path, &calibration)?;
        obs.note(&format!(
            "every label is a characteristic of {} with its size, inside its limits",
            path.display()
        ));
    }
    let merged = match &cfg.base {
        Some(base) => {
            let path = file.resolve(base);
            let a2l = cfg.a2l.as_ref().map(|a| file.resolve(a));
            let m = merge_into(&path, &calibration, a2l.as_deref())?;
            obs.note(&format!(
                "merged into {}: {} label(s) replaced, {} added, every other entry as it was ({})",
                path.display(),
                m.replaced.len(),
                m.added.len(),
                m.encoding
            ));
            let ext = crate::inputs::extension(&path).unwrap_or_default();
            Some(Artifact::new(format!("calibration-merged.{ext}"), m.bytes))
        }
        None => None,
    };
    Ok(CalibrationStage {
        vehicle,
        calibration,
        design,
        checks,
        merged,
    })
}
