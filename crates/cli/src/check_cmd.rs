//! `sandvib check --baseline BASELINE.toml DIR`: the CI gate. Compares a run's `fit.json`
//! and `validation.json` with a committed baseline, prints a table, writes `DIR/junit.xml`
//! (one test case per check) and fails when any check fails.
//! `--write-baseline` writes a baseline from a run, with default tolerances, to start from.

use crate::files::{read_text, write_atomic};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// A parameter's committed value and its relative tolerance.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ParamBaseline {
    pub value: f64,
    /// Relative: the estimate must lie within `value · (1 ± tolerance)`.
    pub tolerance: f64,
}

/// Figures that must not get worse than the baseline by more than `margin`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Floors {
    pub margin: f64,
    /// `run/channel` (fit percent) or `pair/quantity` (reduction, dB) to the baseline value.
    pub values: BTreeMap<String, f64>,
}

/// The baseline file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    #[serde(default)]
    pub parameters: BTreeMap<String, ParamBaseline>,
    /// Fit percents: fit runs over the windows (fit.json), held-out runs over the windows
    /// (validation.json).
    pub fit_percent: Option<Floors>,
    /// On/off reductions in dB: measured, simulated and predicted (validation.json).
    pub reductions: Option<Floors>,
    /// Whether every verdict of validation.json must pass (default true).
    #[serde(default = "yes")]
    pub verdicts_pass: bool,
}

fn yes() -> bool {
    true
}

/// One check's outcome.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub group: &'static str,
    pub name: String,
    pub passed: bool,
    pub message: String,
}

pub(crate) fn load_json(path: &Path) -> Result<serde_json::Value> {
    serde_json::from_str(&read_text(path)?)
        .with_context(|| format!("{}: not valid JSON", path.display()))
}

/// What a run reached: parameters, fit percents and reductions, keyed as in the baseline.
pub(crate) struct Reached {
    pub parameters: BTreeMap<String, f64>,
    pub fit_percent: BTreeMap<String, f64>,
    pub reductions: BTreeMap<String, f64>,
    pub verdicts: Vec<(String, bool, String)>,
}

pub(crate) fn reached(dir: &Path) -> Result<Reached> {
    let fit = load_json(&dir.join("fit.json"))?;
    let val = load_json(&dir.join("validation.json"))?;
    let mut parameters = BTreeMap::new();
    for (k, v) in fit["parameters"].as_object().into_iter().flatten() {
        if let Some(e) = v["estimate"].as_f64() {
            parameters.insert(k.clone(), e);
        }
    }
    let mut fit_percent = BTreeMap::new();
    for (run, chans) in fit["fit_percent"].as_object().into_iter().flatten() {
        for (ch, v) in chans.as_object().into_iter().flatten() {
            if let Some(v) = v.as_f64() {
                fit_percent.insert(format!("{run}/{ch}"), v);
            }
        }
    }
    for (run, r) in val["runs"].as_object().into_iter().flatten() {
        for (ch, v) in r["fit_percent_windows"].as_object().into_iter().flatten() {
            if let Some(v) = v.as_f64() {
                fit_percent.insert(format!("{run}/{ch}"), v);
            }
        }
    }
    let mut reductions = BTreeMap::new();
    for p in val["pairs"].as_array().into_iter().flatten() {
        let pair = format!(
            "{} vs {}",
            p["on"].as_str().unwrap_or("?"),
            p["off"].as_str().unwrap_or("?")
        );
        for kind in [
            "measured_db",
            "simulated_db",
            "predicted_db_new_calibration",
        ] {
            for (q, v) in p[kind].as_object().into_iter().flatten() {
                if let Some(v) = v.as_f64() {
                    let short = kind
                        .trim_end_matches("_db_new_calibration")
                        .trim_end_matches("_db");
                    reductions.insert(format!("{pair}/{short}/{q}"), v);
                }
            }
        }
    }
    let verdicts = val["verdicts"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|v| {
            (
                v["check"].as_str().unwrap_or("?").to_string(),
                v["passed"].as_bool().unwrap_or(false),
                format!(
                    "{} (threshold {})",
                    v["value"].as_str().unwrap_or(""),
                    v["threshold"].as_str().unwrap_or("")
                ),
            )
        })
        .collect();
    Ok(Reached {
        parameters,
        fit_percent,
        reductions,
        verdicts,
    })
}

/// Every check of `baseline` against the run in `dir`.
pub fn compare(baseline: &Baseline, dir: &Path) -> Result<Vec<Outcome>> {
    let r = reached(dir)?;
    let mut out = Vec::new();
    for (name, b) in &baseline.parameters {
        let (passed, message) = match r.parameters.get(name) {
            Some(&e) => {
                let rel = (e - b.value) / b.value.abs().max(f64::MIN_POSITIVE);
                (
                    rel.abs() <= b.tolerance,
                    format!(
                        "estimate {e:.6e}, baseline {:.6e} ± {:.1} %: {:+.2} %",
                        b.value,
                        100.0 * b.tolerance,
                        100.0 * rel
                    ),
                )
            }
            None => (false, "not in fit.json".into()),
        };
        out.push(Outcome {
            group: "parameters",
            name: name.clone(),
            passed,
            message,
        });
    }
    for (group, floors, got, unit) in [
        ("fit_percent", &baseline.fit_percent, &r.fit_percent, "%"),
        ("reductions", &baseline.reductions, &r.reductions, "dB"),
    ] {
        let Some(f) = floors else { continue };
        for (name, &b) in &f.values {
            let (passed, message) = match got.get(name) {
                Some(&v) => (
                    v >= b - f.margin,
                    format!(
                        "reached {v:.2} {unit}, baseline {b:.2} {unit}, margin {} {unit}",
                        f.margin
                    ),
                ),
                None => (false, "not in this run's outputs".into()),
            };
            out.push(Outcome {
                group,
                name: name.clone(),
                passed,
                message,
            });
        }
    }
    if baseline.verdicts_pass {
        for (check, passed, msg) in r.verdicts {
            out.push(Outcome {
                group: "verdicts",
                name: check,
                passed,
                message: msg,
            });
        }
    }
    Ok(out)
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// JUnit XML: one `testcase` per check, classname = its group.
pub fn junit(outcomes: &[Outcome]) -> String {
    let failures = outcomes.iter().filter(|o| !o.passed).count();
    let mut s = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites name=\"sandvib check\" tests=\"{0}\" failures=\"{failures}\">\n<testsuite name=\"sandvib check\" tests=\"{0}\" failures=\"{failures}\">\n",
        outcomes.len()
    );
    for o in outcomes {
        s += &format!(
            "  <testcase classname=\"{}\" name=\"{}\">",
            o.group,
            xml(&o.name)
        );
        if o.passed {
            s += &format!("<system-out>{}</system-out></testcase>\n", xml(&o.message));
        } else {
            s += &format!("<failure message=\"{}\"/></testcase>\n", xml(&o.message));
        }
    }
    s + "</testsuite>\n</testsuites>\n"
}

/// Reads a baseline file.
pub fn load_baseline(path: &Path) -> Result<Baseline> {
    toml::from_str(&read_text(path)?)
        .with_context(|| format!("{}: invalid baseline file", path.display()))
}

/// Runs the gate; returns whether every check passed.
pub fn run(baseline_path: &Path, dir: &Path) -> Result<bool> {
    let baseline = load_baseline(baseline_path)?;
    let outcomes = compare(&baseline, dir)?;
    if outcomes.is_empty() {
        bail!("{}: the baseline has no checks", baseline_path.display());
    }
    println!("{:<6} {:<12} {:<58} detail", "result", "group", "check");
    for o in &outcomes {
        println!(
            "{:<6} {:<12} {:<58} {}",
            if o.passed { "pass" } else { "FAIL" },
            o.group,
            o.name,
            o.message
        );
    }
    let failed = outcomes.iter().filter(|o| !o.passed).count();
    write_atomic(&dir.join("junit.xml"), junit(&outcomes).as_bytes())?;
    println!(
        "{} of {} checks pass; wrote {}",
        outcomes.len() - failed,
        outcomes.len(),
        dir.join("junit.xml").display()
    );
    Ok(failed == 0)
}

/// Writes a baseline from the run in `dir`: every free parameter with a relative tolerance
/// of 5 %, every fit percent with a margin of 0.5 points, every reduction with 1 dB.
pub fn write_baseline(dir: &Path, path: &Path) -> Result<()> {
    let r = reached(dir)?;
    let fit = load_json(&dir.join("fit.json"))?;
    let free: Vec<String> = fit["parameters"]
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(_, v)| v["free"].as_bool() == Some(true))
        .map(|(k, _)| k.clone())
        .collect();
    let b = Baseline {
        parameters: free
            .iter()
            .map(|k| {
                (
                    k.clone(),
                    ParamBaseline {
                        value: r.parameters[k],
                        tolerance: 0.05,
                    },
                )
            })
            .collect(),
        fit_percent: Some(Floors {
            margin: 0.5,
            values: r.fit_percent,
        }),
        reductions: Some(Floors {
            margin: 1.0,
            values: r.reductions,
        }),
        verdicts_pass: true,
    };
    let text = format!(
        "# sandvib baseline, written by `sandvib check --write-baseline` from {}.\n# Parameters: relative tolerance; fit percents and reductions: not worse than value − margin.\n{}",
        dir.display(),
        toml::to_string(&b)?
    );
    write_atomic(path, text.as_bytes())?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
