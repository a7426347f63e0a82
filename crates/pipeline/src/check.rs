//! The CI gate: a run's [`FitReport`] and [`ValidationReport`] against a committed
//! [`Baseline`]. Pure: the binary reads the files, prints [`table`] and writes [`junit`].

use crate::outputs::{FitReport, ValidationReport};
use sandvib_model::{Warning, WarningCode};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A parameter's committed value and its relative tolerance.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ParamBaseline {
    pub value: f64,
    /// Relative: the estimate must lie within `value · (1 ± tolerance)`.
    pub tolerance: f64,
}

/// Figures that must not get worse than the baseline by more than `margin`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Floors {
    pub margin: f64,
    /// `run/channel` (fit percent) or `pair/quantity` (reduction, dB) to the baseline value.
    pub values: BTreeMap<String, f64>,
}

/// The baseline file.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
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
    /// Warnings of fit.json that fail the gate, by code.
    #[serde(default)]
    pub warnings: Option<WarningGate>,
}

/// `[warnings]` of a baseline: the codes (`at_bound`, `not_determined`, …) that fail the
/// gate when fit.json has a warning of that code.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WarningGate {
    pub fail_on: Vec<WarningCode>,
}

fn yes() -> bool {
    true
}

/// One check's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub group: &'static str,
    pub name: String,
    pub passed: bool,
    pub message: String,
}

/// What a run reached: parameters, fit percents and reductions, keyed as in the baseline.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Reached {
    pub parameters: BTreeMap<String, f64>,
    pub free: Vec<String>,
    pub fit_percent: BTreeMap<String, f64>,
    pub reductions: BTreeMap<String, f64>,
    /// `(check, passed, "value (threshold …)")`.
    pub verdicts: Vec<(String, bool, String)>,
    /// fit.json's warnings.
    pub warnings: Vec<Warning>,
}

/// What the run of `fit` and `validation` reached.
pub fn reached(fit: &FitReport, validation: &ValidationReport) -> Reached {
    let mut r = Reached::default();
    for (k, p) in &fit.parameters {
        r.parameters.insert(k.clone(), p.estimate);
        if p.free {
            r.free.push(k.clone());
        }
    }
    for (run, chans) in &fit.fit_percent {
        for (ch, v) in chans {
            if let Some(v) = v {
                r.fit_percent.insert(format!("{run}/{ch}"), *v);
            }
        }
    }
    for (run, v) in &validation.runs {
        for (ch, fp) in v.fit_percent_windows.iter().flatten() {
            if let Some(fp) = fp {
                r.fit_percent.insert(format!("{run}/{ch}"), *fp);
            }
        }
    }
    for p in &validation.pairs {
        let pair = format!("{} vs {}", p.on, p.off);
        for (short, red) in [
            ("measured", &p.measured_db),
            ("simulated", &p.simulated_db),
            ("predicted", &p.predicted_db_new_calibration),
        ] {
            for (q, v) in [
                ("accel_body", red.accel_body),
                ("slip_speed", red.slip_speed),
            ] {
                if let Some(v) = v {
                    r.reductions.insert(format!("{pair}/{short}/{q}"), v);
                }
            }
        }
    }
    r.verdicts = validation
        .verdicts
        .iter()
        .map(|v| {
            (
                v.check.clone(),
                v.passed,
                format!("{} (threshold {})", v.value, v.threshold),
            )
        })
        .collect();
    r.warnings = fit.warnings.clone();
    r
}

/// Every check of `baseline` against what a run reached.
pub fn compare(baseline: &Baseline, r: &Reached) -> Vec<Outcome> {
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
    for code in baseline.warnings.iter().flat_map(|w| &w.fail_on) {
        let hits: Vec<&Warning> = r.warnings.iter().filter(|w| w.code == *code).collect();
        out.push(Outcome {
            group: "warnings",
            name: code.to_string(),
            passed: hits.is_empty(),
            message: match hits.first() {
                None => "none in fit.json".into(),
                Some(w) => format!("{} in fit.json; the first: {}", hits.len(), w.message),
            },
        });
    }
    if baseline.verdicts_pass {
        for (check, passed, msg) in &r.verdicts {
            out.push(Outcome {
                group: "verdicts",
                name: check.clone(),
                passed: *passed,
                message: msg.clone(),
            });
        }
    }
    out
}

/// The gate's table as `sandvib check` prints it, with the closing count.
pub fn table(outcomes: &[Outcome]) -> String {
    let mut s = format!("{:<6} {:<12} {:<58} detail\n", "result", "group", "check");
    for o in outcomes {
        s += &format!(
            "{:<6} {:<12} {:<58} {}\n",
            if o.passed { "pass" } else { "FAIL" },
            o.group,
            o.name,
            o.message
        );
    }
    let failed = outcomes.iter().filter(|o| !o.passed).count();
    s + &format!(
        "{} of {} checks pass",
        outcomes.len() - failed,
        outcomes.len()
    )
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

/// A baseline from what a run reached: every free parameter with a relative tolerance of
/// 5 %, every fit percent with a margin of 0.5 points, every reduction with 1 dB, and
/// every [`GATED_WARNINGS`] code the run does not have.
pub fn baseline_from(r: &Reached) -> Baseline {
    Baseline {
        parameters: r
            .free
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
            values: r.fit_percent.clone(),
        }),
        reductions: Some(Floors {
            margin: 1.0,
            values: r.reductions.clone(),
        }),
        verdicts_pass: true,
        warnings: Some(WarningGate {
            fail_on: GATED_WARNINGS
                .into_iter()
                .filter(|c| r.warnings.iter().all(|w| w.code != *c))
                .collect(),
        }),
    }
}

/// The warnings a written baseline fails on (those the run it is written from has not):
/// a fit whose estimate is a bound's, whose split or parameter the data do not determine,
/// whose refit failed, one of whose runs the model does not explain, or whose surface
/// model the data now say is not the course's (silent on every well-specified fit measured,
/// so new where it appears: BENCHMARKS.md, "A mismatch warning with meaning"), or whose
/// runs' levels scatter beyond their errors (silent there too: "The runs' own levels").
pub const GATED_WARNINGS: [WarningCode; 6] = [
    WarningCode::AtBound,
    WarningCode::NotDetermined,
    WarningCode::RefitFailed,
    WarningCode::Unexplained,
    WarningCode::SurfaceMismatch,
    WarningCode::LevelsScatter,
];
