//! The test days `sandvib history` compares: what one `run` output directory reached (its
//! reports read back typed, its warnings counted by code), as `sandvib_report::history`
//! orders, marks and draws it, and a baseline's bands.

use crate::check::{Baseline, reached};
use crate::error::{PipelineError, Result};
use crate::inputs::read_text;
use crate::outputs::{FitReport, Summary, ValidationReport};
use sandvib_report::history::{Band, Day, Estimate};
use std::collections::BTreeMap;
use std::path::Path;

/// A run output directory's `fit.json` and `validation.json`, read as their types.
pub fn read_reports(dir: &Path) -> Result<(FitReport, ValidationReport)> {
    let (f, v) = (dir.join("fit.json"), dir.join("validation.json"));
    Ok((
        FitReport::from_json(&read_text(&f)?, &f.display().to_string())?,
        ValidationReport::from_json(&read_text(&v)?, &v.display().to_string())?,
    ))
}

/// What one output directory reached: its logs' start (`summary.json`), the estimates and
/// intervals (`fit.json`), f_p1 (`calibration.json`, when there is one), fit percents and
/// reductions (`validation.json`).
pub fn day(dir: &Path) -> Result<Day> {
    let summary_path = dir.join("summary.json");
    let summary = Summary::from_json(
        &read_text(&summary_path)?,
        &summary_path.display().to_string(),
    )?;
    let (fit, validation) = read_reports(dir)?;
    let parameters: BTreeMap<String, Estimate> = fit
        .parameters
        .iter()
        .map(|(name, p)| {
            let estimate = Estimate {
                estimate: p.estimate,
                ci95: p.ci95.map(|[lo, hi]| (lo, hi)),
                unit: p.unit.clone(),
            };
            (name.clone(), estimate)
        })
        .collect();
    if parameters.is_empty() {
        return Err(PipelineError::invalid(
            dir.join("fit.json").display(),
            "no parameters",
        ));
    }
    let cal = dir.join("calibration.json");
    let f_p1_hz = if cal.is_file() {
        let c = crate::inputs::load_calibration(&cal)?;
        Some(c.omega_p1 / std::f64::consts::TAU)
    } else {
        None
    };
    let r = reached(&fit, &validation);
    Ok(Day {
        dir: dir.display().to_string(),
        logs_start_ns: summary.logs_start_ns,
        logs_start_utc: summary.logs_start_utc,
        parameters,
        f_p1_hz,
        fit_percent: r.fit_percent,
        reductions: r.reductions,
        shifted: Vec::new(),
        outside_baseline: Vec::new(),
        warnings: r.warnings.iter().fold(BTreeMap::new(), |mut m, w| {
            *m.entry(w.code.to_string()).or_default() += 1;
            m
        }),
    })
}

/// The baseline's parameter bands, which the history draws.
pub fn bands(b: &Baseline) -> BTreeMap<String, Band> {
    b.parameters
        .iter()
        .map(|(k, p)| {
            let band = Band {
                value: p.value,
                tolerance: p.tolerance,
            };
            (k.clone(), band)
        })
        .collect()
}
