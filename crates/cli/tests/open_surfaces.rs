//! Courses of other spectra (issue 32): every day of `data-samples/open-surfaces` (an
//! independent model and logger on five surfaces that are not the filter's n⁻² family, and a
//! control; truth in its README) fitted by `sandvib fit` with the tool's defaults, and what
//! the fit reaches there held against `open-surfaces/reached.toml`, so that no change makes
//! it worse: per variant the largest error of a parameter the fit does not flag (a flagged
//! one must hold the truth in its interval), the static sinkage at both loads (beyond issue
//! 32's 5 % the fit must flag it, `levels_scatter`, with an interval that holds the truth), and the share
//! of intervals that hold the truth; and where a variant says so, the `surface_mismatch`
//! warning (silent, or naming the parameters it must), the richer surface models the fit
//! estimated because the data asked for them, and whether the runs' own levels widened the
//! loads' line. The table it prints is BENCHMARKS.md's "Courses of other
//! spectra".

mod common;

use common::{OPEN_TRUTH as TRUTH, against_truth, fit_json as fit, root, tempdir};
use serde_json::Value;

/// Whether the fit says it hardly determines `p` (its interval wide, not determined, or
/// at a bound).
fn flagged(f: &Value, p: &str) -> bool {
    f["warnings"].as_array().unwrap().iter().any(|w| {
        matches!(
            w["code"].as_str(),
            Some("wide_interval" | "not_determined" | "at_bound")
        ) && w["parameters"]
            .as_array()
            .is_some_and(|ps| ps.first().is_some_and(|x| x == p))
    })
}

/// The static sinkage's error at each load the fit reports, % (the truth a0·W + a1 at the
/// fit's load W).
fn sinkage_errors(f: &Value) -> Vec<f64> {
    let pe = &f["prediction_error"];
    let (a0, a1) = (TRUTH[2].1, TRUTH[3].1);
    if let Some(l) = pe.get("load_sinkages").filter(|l| !l.is_null()) {
        let loads = l["loads"].as_array().unwrap();
        let sums = l["sum"].as_array().unwrap();
        loads
            .iter()
            .zip(sums)
            .map(|(w, s)| (s.as_f64().unwrap() / (a0 * w.as_f64().unwrap() + a1) - 1.0) * 100.0)
            .collect()
    } else {
        let s = &pe["static_sinkage"];
        let w = s["load"].as_f64().unwrap();
        vec![(s["sum"].as_f64().unwrap() / (a0 * w + a1) - 1.0) * 100.0]
    }
}

/// Issue 32's bound on the static sinkage's error, %: beyond it the fit must say that the
/// sinkage is in doubt (`levels_scatter`) with an interval that holds the truth.
const SINKAGE_GOAL: f64 = 5.0;

/// Whether the fit warns that the runs' own levels put the static sinkage in doubt.
fn sinkage_flagged(f: &Value) -> bool {
    (f["warnings"].as_array().unwrap().iter()).any(|w| w["code"] == "levels_scatter")
}

/// What is wrong with the static sinkage on `day`: beyond [`SINKAGE_GOAL`] at some load
/// without the `levels_scatter` warning, or with it and a 95 % interval (`sum ± 1.96
/// sum_std`) that misses the truth at some load.
fn sinkage_failure(f: &Value, day: &str) -> Option<String> {
    let errors = sinkage_errors(f);
    let worst = errors.iter().copied().fold(0.0f64, |m, e| m.max(e.abs()));
    if worst <= SINKAGE_GOAL {
        return None;
    }
    if !sinkage_flagged(f) {
        return Some(format!(
            "{day}: static sinkage {worst:.2} % off and no `levels_scatter` warning"
        ));
    }
    let l = &f["prediction_error"]["load_sinkages"];
    let (a0, a1) = (TRUTH[2].1, TRUTH[3].1);
    let num = |v: &Value| v.as_f64().unwrap();
    let misses: Vec<String> = (l["loads"].as_array().unwrap().iter())
        .zip(l["sum"].as_array().unwrap())
        .zip(l["sum_std"].as_array().unwrap())
        .filter(|((w, s), sd)| (num(s) - (a0 * num(w) + a1)).abs() > 1.96 * num(sd))
        .map(|((w, s), sd)| {
            format!(
                "{:.2} ± {:.2} mm at {:.0} N",
                1e3 * num(s),
                1.96e3 * num(sd),
                num(w)
            )
        })
        .collect();
    (!misses.is_empty()).then(|| {
        format!(
            "{day}: static sinkage flagged, but its interval misses the truth: {}",
            misses.join(", ")
        )
    })
}

/// What is wrong with parameter `name` on `day` against `truth`: flagged as hardly
/// determined with an interval that misses the truth, or not flagged and more than `within`
/// % off.
fn parameter_failure(f: &Value, day: &str, name: &str, truth: f64, within: f64) -> Option<String> {
    let (err, (lo, hi), holds) = against_truth(f, name, truth);
    if flagged(f, name) {
        (!holds).then(|| {
            format!("{day}: {name} flagged, but its interval [{lo:.4e}, {hi:.4e}] misses {truth:e}")
        })
    } else {
        (err.abs() > within)
            .then(|| format!("{day}: {name} {err:+.2} % off and not flagged (reached: {within} %)"))
    }
}

/// Where `fit.json`'s `surface_mismatch` warnings disagree with what is `expected`: none
/// where it is false; where it is true at least one, and `names` among the parameters they
/// name.
fn mismatch_failure(f: &Value, expected: bool, names: &[&str]) -> Option<String> {
    let warned: Vec<&Value> = f["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["code"] == "surface_mismatch")
        .collect();
    let named: Vec<&str> = warned
        .iter()
        .filter_map(|w| w["parameters"].as_array())
        .flatten()
        .map(|p| p.as_str().unwrap())
        .collect();
    match (expected, warned.is_empty()) {
        (false, false) => Some(format!("surface_mismatch on {named:?}, expected none")),
        (true, true) => Some("no surface_mismatch, expected one".to_string()),
        (true, false) if !names.iter().all(|p| named.contains(p)) => Some(format!(
            "surface_mismatch on {named:?}, expected {names:?} among them"
        )),
        _ => None,
    }
}

/// Where the fit did not estimate every alternative in `wanted` (a mismatch check marked
/// `estimated` in `prediction_error.mismatch`: the data asked for it and the fit then
/// estimated it, `[fit.surface] estimate_asked`), which it did estimate.
fn estimated_failure(f: &Value, wanted: &[&str]) -> Option<String> {
    let estimated: Vec<&str> = f["prediction_error"]["mismatch"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["estimated"].as_bool() == Some(true))
        .map(|c| c["alternative"].as_str().unwrap())
        .collect();
    (!wanted.iter().all(|a| estimated.contains(a)))
        .then(|| format!("estimated {estimated:?}, expected {wanted:?} among them"))
}

#[test]
fn courses_of_other_spectra_do_not_get_worse() {
    let reached: toml::Table =
        std::fs::read_to_string(root().join("crates/cli/tests/open-surfaces/reached.toml"))
            .unwrap()
            .parse()
            .unwrap();
    let variants = reached["variants"].as_table().unwrap();
    let dir = root().join("data-samples/open-surfaces/pipelines");
    let mut pipelines: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    pipelines.sort();
    assert_eq!(pipelines.len(), 12, "{}", dir.display());
    let out = tempdir("open-surfaces");
    let (mut pairs, mut inside) = (0usize, 0usize);
    let (mut failures, mut table) = (Vec::new(), Vec::new());
    for p in &pipelines {
        let day = p.file_stem().unwrap().to_str().unwrap();
        let variant = day.rsplit_once("-day").unwrap().0;
        let Some(limits) = variants.get(variant) else {
            panic!("{day}: variant `{variant}` has no entry in reached.toml");
        };
        let (within, sinkage) = (
            limits["within"].as_float().unwrap(),
            limits["sinkage"].as_float().unwrap(),
        );
        let f = fit(p, &out.join(day));
        let mut row = format!("| `{day}` |");
        for (name, truth) in TRUTH {
            let (err, _, holds) = against_truth(&f, name, truth);
            let flag = flagged(&f, name);
            pairs += 1;
            inside += usize::from(holds);
            row.push_str(&format!(
                " {err:+.1} {}{} |",
                if holds { "in" } else { "**out**" },
                if flag { " (flagged)" } else { "" }
            ));
            failures.extend(parameter_failure(&f, day, name, truth, within));
        }
        if let Some(expected) = limits.get("mismatch") {
            let names: Vec<&str> = limits
                .get("mismatch_names")
                .and_then(|n| n.as_array())
                .map(|n| n.iter().map(|p| p.as_str().unwrap()).collect())
                .unwrap_or_default();
            if let Some(failure) = mismatch_failure(&f, expected.as_bool().unwrap(), &names) {
                failures.push(format!("{day}: {failure}"));
            }
        }
        if let Some(wanted) = limits.get("estimated").and_then(|e| e.as_array()) {
            let wanted: Vec<&str> = wanted.iter().map(|a| a.as_str().unwrap()).collect();
            if let Some(failure) = estimated_failure(&f, &wanted) {
                failures.push(format!("{day}: {failure}"));
            }
        }
        let warned = sinkage_flagged(&f);
        if let Some(expected) = limits.get("levels_widened").and_then(|w| w.as_bool()) {
            let line = &f["prediction_error"]["load_sinkages"];
            let scale = line["scale"].as_f64();
            if scale.map(|s| s > 1.0) != Some(expected) || warned != expected {
                failures.push(format!(
                    "{day}: the loads' line widened by the runs' levels: scale {scale:?}, χ² {}, `levels_scatter` {warned}, expected widened and warned {expected}",
                    line["level_chi2"],
                ));
            }
        }
        let sink = sinkage_errors(&f);
        row.push_str(&format!(
            " {}{} |",
            sink.iter()
                .map(|s| format!("{s:+.1}"))
                .collect::<Vec<_>>()
                .join(" / "),
            if warned { " (flagged)" } else { "" }
        ));
        failures.extend(sinkage_failure(&f, day));
        if let Some(s) = sink.iter().find(|s| s.abs() > sinkage) {
            failures.push(format!(
                "{day}: static sinkage {s:+.2} % off (reached: {sinkage} %)"
            ));
        }
        eprintln!("{row}");
        table.push(row);
    }
    let share = inside as f64 / pairs as f64;
    eprintln!(
        "truth inside {inside} of {pairs} intervals ({:.1} %)",
        100.0 * share
    );
    let coverage = reached["coverage"].as_float().unwrap();
    assert!(
        share >= coverage,
        "truth inside {inside} of {pairs} intervals, reached {coverage}:\n{}",
        table.join("\n")
    );
    assert!(
        failures.is_empty(),
        "{}\n{}",
        failures.join("\n"),
        table.join("\n")
    );
}
