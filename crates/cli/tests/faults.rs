//! The open fault set (`data-samples/open-faults`: the open set with one fault of a real
//! test day injected into one run by an independent tool), variant by variant as
//! `expected.toml` says: `sandvib fit` either handles the fault (every estimate inside the
//! clean fit's 95 % interval, and the fault in fit.json's `data_quality`) or refuses with a
//! message naming the run, the channel and the fault. None moves an estimate silently. The
//! same for `data-samples/faults-made`: faults of those kinds elsewhere.

mod common;

use common::{root, sandvib_on, tempdir};
use sandvib_pipeline::data_quality::{STD_RATIO_MAX, WHITENESS_RATIO_MAX};
use serde_json::Value;

/// The fault sets: the independent one, and faults of its kinds at other places, magnitudes
/// and channels (`data-samples/faults-made/make.py`).
const FAULT_SETS: [&str; 2] = ["open-faults", "faults-made"];

fn fit(pipeline: &str, out: &std::path::Path) -> Result<Value, String> {
    let o = sandvib_on(
        &["fit", pipeline, "--out", out.to_str().unwrap(), "--force"],
        None,
    );
    if !o.status.success() {
        return Err(String::from_utf8_lossy(&o.stderr).into_owned());
    }
    let text = std::fs::read_to_string(out.join("fit.json")).unwrap();
    Ok(serde_json::from_str(&text).unwrap())
}

fn run_quality<'a>(fit: &'a Value, run: &str) -> &'a Value {
    fit["data_quality"]
        .as_array()
        .unwrap()
        .iter()
        .find(|q| q["run"] == run)
        .unwrap_or_else(|| panic!("no data_quality for run {run}"))
}

fn channel<'a>(fit: &'a Value, run: &str, ch: &str) -> &'a Value {
    run_quality(fit, run)["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["channel"] == ch)
        .unwrap_or_else(|| panic!("no channel {ch} in run {run}"))
}

/// Whether fit.json reports anything at all beyond a clean run.
fn anything_reported(fit: &Value) -> Vec<String> {
    let mut found = Vec::new();
    for q in fit["data_quality"].as_array().unwrap() {
        let run = q["run"].as_str().unwrap();
        if !q["warnings"].as_array().unwrap().is_empty() {
            found.push(format!("{run}: warnings {}", q["warnings"]));
        }
        for c in q["channels"].as_array().unwrap() {
            let busy = !c["masks"].as_array().unwrap().is_empty()
                || !c["gaps"].as_array().unwrap().is_empty()
                || c["sorted"] != 0
                || c["duplicates"] != 0;
            if busy {
                found.push(format!("{run}: {c}"));
            }
        }
        for o in q["offsets"].as_array().unwrap() {
            if o["compensated"] == true {
                found.push(format!("{run}: offset {o}"));
            }
        }
    }
    found
}

#[test]
fn every_fault_is_handled_or_refused_by_name() {
    let dir = tempdir("faults");
    let clean = fit("pipelines/open-set.toml", &dir.join("clean")).expect("the clean fit");
    assert!(
        anything_reported(&clean).is_empty(),
        "the clean open set reports {:?}",
        anything_reported(&clean)
    );
    let mut variants = Vec::new();
    for set in FAULT_SETS {
        let path = root().join(format!("data-samples/{set}/expected.toml"));
        let table: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
        for v in table["variant"].as_array().unwrap() {
            variants.push((set, v.clone()));
        }
    }
    assert!(variants.len() >= 18, "{} variants", variants.len());
    let mut failures = Vec::new();
    for (set, v) in &variants {
        let name = v["name"].as_str().unwrap();
        let pipeline = format!("data-samples/{set}/pipelines/{name}.toml");
        let result = fit(&pipeline, &dir.join(name));
        match (v["outcome"].as_str().unwrap(), result) {
            ("refused", Err(msg)) => {
                for needle in v["error"].as_array().unwrap() {
                    let needle = needle.as_str().unwrap();
                    if !msg.contains(needle) {
                        failures.push(format!("{name}: refusal lacks `{needle}`: {msg}"));
                    }
                }
            }
            ("refused", Ok(_)) => failures.push(format!("{name}: fitted, should be refused")),
            ("handled", Err(msg)) => failures.push(format!("{name}: refused: {msg}")),
            ("handled", Ok(f)) => {
                failures.extend(outside_clean(name, &clean, &f));
                failures.extend(unexplained(name, &f));
                failures.extend(reported(name, v, &f));
            }
            (other, _) => panic!("{name}: unknown outcome {other}"),
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Every free parameter's estimate inside the clean fit's 95 % interval.
fn outside_clean(name: &str, clean: &Value, f: &Value) -> Vec<String> {
    let mut out = Vec::new();
    for (p, c) in clean["parameters"].as_object().unwrap() {
        if c["free"] != true {
            continue;
        }
        let (lo, hi) = (
            c["ci95"][0].as_f64().unwrap(),
            c["ci95"][1].as_f64().unwrap(),
        );
        let e = f["parameters"][p]["estimate"].as_f64().unwrap();
        if !(lo..=hi).contains(&e) {
            out.push(format!(
                "{name}: {p} = {e:e} outside the clean interval [{lo:e}, {hi:e}]"
            ));
        }
    }
    out
}

/// A handled fault leaves every fit run explained as well as the others (fit.json
/// `explained`, each with a score at most 1), else no calibration would be written.
fn unexplained(name: &str, f: &Value) -> Vec<String> {
    let e = f["explained"].as_array().unwrap();
    let mut out: Vec<String> = e
        .iter()
        .filter(|x| {
            x["std_ratio"].as_f64().unwrap() > STD_RATIO_MAX
                || x["ljung_box_ratio"].as_f64().unwrap() > WHITENESS_RATIO_MAX
        })
        .map(|x| format!("{name}: the model does not explain {x}"))
        .collect();
    if e.len() != 4 {
        out.push(format!("{name}: {} runs in `explained`, not 4", e.len()));
    }
    out
}

/// What `expected.toml` says fit.json must report.
fn reported(name: &str, v: &toml::Value, f: &Value) -> Vec<String> {
    let mut out = Vec::new();
    let mut need = |ok: bool, what: String| {
        if !ok {
            out.push(format!("{name}: {what}"));
        }
    };
    if v.get("clean").is_some() {
        let found = anything_reported(f);
        need(found.is_empty(), format!("reports {found:?}"));
    }
    if let Some(m) = v.get("mask") {
        let (run, ch) = (m["run"].as_str().unwrap(), m["channel"].as_str().unwrap());
        let reason = m["reason"].as_str().unwrap();
        let masks: Vec<&Value> = channel(f, run, ch)["masks"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|x| x["reason"] == reason)
            .collect();
        let n: u64 = masks.iter().map(|x| x["samples"].as_u64().unwrap()).sum();
        let count_ok = match (m.get("samples"), m.get("min_samples")) {
            (Some(k), _) => n == k.as_integer().unwrap() as u64,
            (None, Some(k)) => n >= k.as_integer().unwrap() as u64,
            (None, None) => true,
        };
        need(
            !masks.is_empty() && count_ok,
            format!("{run}/{ch}: {} {reason} mask(s), {n} samples", masks.len()),
        );
    }
    // Each finding is also a typed warning of fit.json, keyed by its code.
    let coded = |code: &str, run: &str, channel: Option<&str>| {
        f["warnings"].as_array().unwrap().iter().any(|w| {
            w["code"] == code && w["run"] == run && channel.is_none_or(|c| w["channel"] == c)
        })
    };
    if let Some(m) = v.get("mask") {
        let (run, ch) = (m["run"].as_str().unwrap(), m["channel"].as_str().unwrap());
        need(
            coded("masked", run, Some(ch)),
            format!("{run}/{ch}: no `masked` warning in {}", f["warnings"]),
        );
    }
    if let Some(o) = v.get("offset") {
        let run = o["run"].as_str().unwrap();
        need(
            coded("clock_offset", run, None),
            format!("{run}: no `clock_offset` warning in {}", f["warnings"]),
        );
    }
    if v.get("clean").is_some() {
        let dq = [
            "masked",
            "clock_offset",
            "cut_file",
            "joined_files",
            "sorted_samples",
            "duplicate_samples",
            "unexplained",
        ];
        let found: Vec<&Value> = f["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|w| dq.iter().any(|c| w["code"] == *c))
            .collect();
        need(found.is_empty(), format!("data-quality warnings {found:?}"));
    }
    if let Some(o) = v.get("offset") {
        let run = o["run"].as_str().unwrap();
        let found = run_quality(f, run)["offsets"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["source"] == o["source"].as_str().unwrap())
            .cloned();
        let want = o["seconds"].as_float().unwrap();
        let within = o["within"].as_float().unwrap();
        need(
            found.as_ref().is_some_and(|x| {
                x["compensated"] == true && (x["offset_s"].as_f64().unwrap() - want).abs() <= within
            }),
            format!("{run}: offset {found:?}, want {want} ± {within} s compensated"),
        );
    }
    if let Some(w) = v.get("warning") {
        let run = w["run"].as_str().unwrap();
        let needle = w["contains"].as_str().unwrap();
        let ws = &run_quality(f, run)["warnings"];
        need(
            ws.as_array()
                .unwrap()
                .iter()
                .any(|x| x["message"].as_str().unwrap().contains(needle)),
            format!("{run}: warnings {ws} lack `{needle}`"),
        );
        need(
            coded(w["code"].as_str().unwrap(), run, None),
            format!(
                "{run}: no `{}` warning in fit.json's {}",
                w["code"], f["warnings"]
            ),
        );
    }
    if let Some(x) = v.get("files") {
        let run = x["run"].as_str().unwrap();
        let n = run_quality(f, run)["files"].as_i64().unwrap();
        need(
            n == x["count"].as_integer().unwrap(),
            format!("{run}: {n} files"),
        );
    }
    if let Some(r) = v.get("repaired") {
        let (run, ch) = (r["run"].as_str().unwrap(), r["channel"].as_str().unwrap());
        let c = channel(f, run, ch);
        need(
            c["sorted"].as_i64() == r["sorted"].as_integer()
                && c["duplicates"].as_i64() == r["duplicates"].as_integer(),
            format!(
                "{run}/{ch}: sorted {}, duplicates {}",
                c["sorted"], c["duplicates"]
            ),
        );
    }
    if let Some(g) = v.get("gap") {
        let (run, ch) = (g["run"].as_str().unwrap(), g["channel"].as_str().unwrap());
        let gaps = &channel(f, run, ch)["gaps"];
        need(
            !gaps.as_array().unwrap().is_empty(),
            format!("{run}/{ch}: no gap reported"),
        );
    }
    out
}
