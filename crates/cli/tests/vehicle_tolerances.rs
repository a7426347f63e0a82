//! Vehicle files as inexact as real ones (issue 33): the open set fitted with its vehicle
//! files perturbed within the default tolerances (`vehicle-cases/cases.toml`: single
//! values at ± their tolerance, and random combinations), and the fit must still hold the
//! published truth: the truth inside the 95 % interval in at least 90 % of the case ×
//! parameter pairs, every estimate the fit calls determined within 5 % of the truth (a
//! parameter flagged as hardly determined must hold the truth in its interval), and the
//! vehicle values the data determine back within their own intervals of the true value.

mod common;

use common::{OPEN_TRUTH as TRUTH, against_truth, fit_json as fit, root, tempdir};
use serde_json::Value;
use std::path::Path;

/// The open set's vehicle files (pipeline name, file).
const VEHICLES: [&str; 3] = ["ev.toml", "ev-loaded.toml", "ev-heavy.toml"];

/// `text` (a vehicle file) with each `name = value` line of `change` times its factor.
fn perturbed(text: &str, change: &toml::Table) -> String {
    text.lines()
        .map(|line| {
            let Some((key, value)) = line.split_once(" = ") else {
                return line.to_string();
            };
            match (change.get(key.trim()), value.trim().parse::<f64>()) {
                (Some(f), Ok(v)) => format!("{key} = {:?}", v * f.as_float().unwrap()),
                _ => line.to_string(),
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Writes the case's vehicle files and a copy of `pipelines/open-set.toml` that uses them
/// into `dir`; returns the pipeline's path.
fn case_pipeline(dir: &Path, change: &toml::Table) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let src = root().join("data-samples/open-set/vehicles");
    for v in VEHICLES {
        let text = std::fs::read_to_string(src.join(v)).unwrap();
        std::fs::write(dir.join(v), perturbed(&text, change)).unwrap();
    }
    let data = root().join("data-samples");
    let pipeline = std::fs::read_to_string(root().join("pipelines/open-set.toml"))
        .unwrap()
        .replace(
            "\"../data-samples/open-set/vehicles/",
            &format!("\"{}/", dir.display()),
        )
        .replace("\"../data-samples/", &format!("\"{}/", data.display()));
    let path = dir.join("open-set.toml");
    std::fs::write(&path, pipeline).unwrap();
    path
}

/// Whether the fit flags `p` as hardly or not determined.
fn flagged(f: &Value, p: &str) -> bool {
    f["warnings"].as_array().unwrap().iter().any(|w| {
        matches!(
            w["code"].as_str(),
            Some("wide_interval" | "not_determined" | "at_bound" | "vehicle_value")
        ) && w["parameters"]
            .as_array()
            .is_some_and(|ps| ps.first().is_some_and(|x| x == p))
    })
}

/// The true value of a vehicle value reported for runs `runs`: the published file's.
fn true_vehicle_value(name: &str, runs: &[Value]) -> f64 {
    let file = match runs.first().and_then(Value::as_str) {
        Some("o03") => "ev-loaded.toml",
        Some("o04") => "ev-heavy.toml",
        _ => "ev.toml",
    };
    let text =
        std::fs::read_to_string(root().join("data-samples/open-set/vehicles").join(file)).unwrap();
    let t: toml::Table = text.parse().unwrap();
    t[name].as_float().unwrap()
}

#[test]
fn perturbed_vehicle_files_keep_the_truth_inside_the_intervals() {
    let cases: toml::Table =
        std::fs::read_to_string(root().join("crates/cli/tests/vehicle-cases/cases.toml"))
            .unwrap()
            .parse()
            .unwrap();
    let cases = cases["case"].as_array().unwrap();
    assert!(cases.len() >= 20, "{} cases", cases.len());
    let dir = tempdir("vehicle-cases");
    let (mut pairs, mut inside, mut vehicle_pairs, mut vehicle_inside) = (0, 0, 0, 0);
    let mut failures = Vec::new();
    let mut table = Vec::new();
    for (k, case) in cases.iter().enumerate() {
        let name = case["name"].as_str().unwrap();
        let change = case["change"].as_table().unwrap();
        let case_dir = dir.join(format!("case{k:02}"));
        let f = fit(&case_pipeline(&case_dir, change), &case_dir.join("out"));
        let mut row = format!("{name:28}");
        for (p, truth) in TRUTH {
            let (err, _, holds) = against_truth(&f, p, truth);
            pairs += 1;
            inside += usize::from(holds);
            row.push_str(&format!(" {p} {err:+6.2}{}", if holds { " " } else { "*" }));
            if flagged(&f, p) {
                if !holds {
                    failures.push(format!(
                        "{name}: {p} flagged but its interval misses the truth"
                    ));
                }
            } else if err.abs() > 5.0 {
                failures.push(format!("{name}: {p} {err:+.2} % off, not flagged"));
            }
        }
        for v in f["vehicle"].as_array().unwrap() {
            if v["status"] != "determined by the data" {
                continue;
            }
            let vname = v["name"].as_str().unwrap();
            let truth = true_vehicle_value(vname, v["runs"].as_array().unwrap());
            let (lo, hi) = (
                v["ci95"][0].as_f64().unwrap(),
                v["ci95"][1].as_f64().unwrap(),
            );
            vehicle_pairs += 1;
            if (lo..=hi).contains(&truth) {
                vehicle_inside += 1;
            } else {
                row.push_str(&format!(" [{vname} {lo:.5e}..{hi:.5e} misses {truth:.5e}]"));
            }
        }
        eprintln!("{row}");
        table.push(row);
    }
    let share = inside as f64 / pairs as f64;
    let vshare = vehicle_inside as f64 / vehicle_pairs.max(1) as f64;
    eprintln!(
        "truth inside: {inside} of {pairs} case × parameter pairs ({:.1} %); determined vehicle values: {vehicle_inside} of {vehicle_pairs} ({:.1} %)",
        share * 100.0,
        vshare * 100.0
    );
    assert!(
        share >= 0.9,
        "truth inside {inside} of {pairs}:\n{}",
        table.join("\n")
    );
    assert!(
        vshare >= 0.9,
        "vehicle values inside {vehicle_inside} of {vehicle_pairs}:\n{}",
        table.join("\n")
    );
    assert!(
        failures.is_empty(),
        "{}\n{}",
        failures.join("\n"),
        table.join("\n")
    );
}
