//! `sandvib run` end to end on the sample pipeline, the CI gate, the report in a browser,
//! and reproducibility across thread counts.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

mod common;
use common::{root, tempdir};

fn sandvib(args: &[&str], threads: Option<&str>) -> Output {
    common::sandvib_on(args, threads)
}

/// `sandvib COMMAND INPUT --out OUT`, which must succeed (its output shown when not).
fn sandvib_into(command: &str, input: &str, out: &Path, threads: Option<&str>) {
    let res = sandvib(&[command, input, "--out", out.to_str().unwrap()], threads);
    assert!(
        res.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&res.stdout),
        String::from_utf8_lossy(&res.stderr)
    );
}

fn run_sample(tag: &str, threads: Option<&str>) -> PathBuf {
    let dir = tempdir(tag).join("out");
    sandvib_into("run", "pipelines/sample.toml", &dir, threads);
    dir
}

/// One run of the sample pipeline shared by the tests of this file (on the default threads).
fn sample() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| run_sample("shared", None))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn run_writes_every_output_and_the_verdicts_pass() {
    let dir = sample();
    for f in [
        "fit.json",
        "sand-fitted.toml",
        "calibration.dcm",
        "calibration.json",
        "calibration.cdfx",
        "validation.json",
        "report.html",
        "summary.json",
        "modes.json",
    ] {
        assert!(dir.join(f).metadata().unwrap().len() > 0, "{f} missing");
    }
    for fig in [
        "parameters",
        "innovations",
        "spectra",
        "bode-plant",
        "bode-controller",
        "ev-vs-conventional",
        "timeseries-ev-off-220-ev-on-220",
        "bandpass-ev-off-220-ev-on-220",
        "bandpass-ev-off-180-ev-on-180",
        "timeseries-ev-off-180-ev-on-180",
        "timeseries-conventional-off-150",
    ] {
        for ext in ["png", "svg"] {
            let p = dir.join("plots").join(format!("{fig}.{ext}"));
            assert!(p.exists(), "{} missing", p.display());
        }
    }
    let v = json(&dir.join("validation.json"));
    assert_eq!(v["passed"], true, "{:#}", v["verdicts"]);
    let checks = v["verdicts"].as_array().unwrap();
    assert!(
        checks[0]["check"]
            .as_str()
            .unwrap()
            .starts_with("calibration checks")
    );
    assert!(checks.len() >= 21, "{} verdicts", checks.len());
    let pairs = v["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 2);
    for p in pairs {
        for q in ["accel_body", "slip_speed"] {
            let (m, s) = (
                p["measured_db"][q].as_f64().unwrap(),
                p["simulated_db"][q].as_f64().unwrap(),
            );
            assert!(
                (m - s).abs() <= 3.0,
                "{}: {q} measured {m} simulated {s}",
                p["on"]
            );
        }
    }
    // The calibration carries the fit's provenance.
    let dcm = std::fs::read_to_string(dir.join("calibration.dcm")).unwrap();
    assert!(dcm.contains("KONSERVIERUNG_FORMAT 2.0"));
    assert!(dcm.contains("* log: ev-off-150 sha256="), "{dcm}");
    // The held-out off-run is validated over windows, the on-runs in closed loop.
    assert!(
        v["runs"]["ev-off-180"]["fit_percent_windows"]["motor_speed"]
            .as_f64()
            .unwrap()
            > 90.0
    );
    assert!(
        v["runs"]["ev-on-220"]["calibration"]
            .as_str()
            .unwrap()
            .contains("attachment")
    );
    let summary = json(&dir.join("summary.json"));
    for stage in [
        "ingest",
        "fit",
        "linearize",
        "synthesize",
        "validate",
        "report",
    ] {
        assert!(summary["stages_s"][stage].is_number(), "{stage}");
    }
}

/// `fit.json`, `validation.json` and `summary.json` of the sample run validate against the
/// committed schemas in `schemas/` (which `sandvib-pipeline`'s schema test keeps generated).
#[test]
fn the_outputs_validate_against_the_committed_schemas() {
    let dir = sample();
    for (out, schema) in [
        ("fit.json", "fit.schema.json"),
        ("validation.json", "validation.schema.json"),
        ("summary.json", "summary.schema.json"),
    ] {
        let schema = json(&root().join("schemas").join(schema));
        let errors = sandvib_pipeline::schema::validate(&schema, &json(&dir.join(out)));
        assert!(errors.is_empty(), "{out}:\n{}", errors.join("\n"));
        // A document that breaks its schema is caught: the test can fail.
        let mut broken = json(&dir.join(out));
        broken["tool"] = serde_json::json!(1);
        assert_eq!(
            sandvib_pipeline::schema::validate(&schema, &broken).len(),
            1,
            "{out}"
        );
    }
}

/// The sample run's `fit.json` and `validation.json` as snapshots: a change to the fit, the
/// validation or the report types shows up in review as a diff of `tests/snapshots/`. Wall
/// times and the tool's version are redacted; the paths are relative to the repository.
#[test]
fn fit_and_validation_json_snapshots() {
    let dir = sample();
    // Redacted by hand: insta's `redactions` feature would compile polars' build scripts a
    // second time for the tests (workspace Cargo.toml).
    let mut fit = json(&dir.join("fit.json"));
    fit["wall_time_s"] = "[time]".into();
    fit["tool"] = "[tool]".into();
    insta::assert_json_snapshot!("fit.json", fit);
    let mut validation = json(&dir.join("validation.json"));
    validation["tool"] = "[tool]".into();
    insta::assert_json_snapshot!("validation.json", validation);
}

/// The gate's table on the sample run against the committed baseline, as `sandvib check`
/// prints it, as a snapshot (in-process: the gate is a pure function of the reports).
#[test]
fn check_table_snapshot() {
    use sandvib_pipeline::check::{Baseline, compare, reached, table};
    let dir = sample();
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
    let fit = sandvib_pipeline::FitReport::from_json(&read("fit.json"), "fit.json").unwrap();
    let validation =
        sandvib_pipeline::ValidationReport::from_json(&read("validation.json"), "validation.json")
            .unwrap();
    let committed = std::fs::read_to_string(root().join("pipelines/sample.baseline.toml")).unwrap();
    let baseline: Baseline = toml::from_str(&committed).unwrap();
    let outcomes = compare(&baseline, &reached(&fit, &validation));
    assert!(outcomes.iter().all(|o| o.passed));
    insta::assert_snapshot!("check-table", table(&outcomes));
}

/// Runs the gate on the shared run with `baseline` (TOML text); returns the exit status and
/// the JUnit file.
fn gate(tag: &str, baseline: &str) -> (bool, String) {
    let base = tempdir(tag);
    let b = base.join("baseline.toml");
    std::fs::write(&b, baseline).unwrap();
    // A copy of the run, so that parallel tests do not overwrite each other's junit.xml.
    let dir = base.join("run");
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["fit.json", "validation.json"] {
        std::fs::copy(sample().join(f), dir.join(f)).unwrap();
    }
    let out = sandvib(
        &[
            "check",
            dir.to_str().unwrap(),
            "--baseline",
            b.to_str().unwrap(),
        ],
        None,
    );
    (
        out.status.success(),
        std::fs::read_to_string(dir.join("junit.xml")).unwrap(),
    )
}

#[test]
fn the_gate_passes_on_the_committed_baseline_and_catches_regressions() {
    let committed = std::fs::read_to_string(root().join("pipelines/sample.baseline.toml")).unwrap();
    let (ok, junit) = gate("gate-ok", &committed);
    assert!(ok, "{junit}");
    assert!(junit.contains("failures=\"0\""));
    assert!(junit.contains("<testcase classname=\"parameters\" name=\"f0\">"));

    // One sand parameter moved outside its tolerance.
    let mut b: toml::Table = committed.parse().unwrap();
    let f0 = b["parameters"]["f0"]["value"].as_float().unwrap();
    b["parameters"]["f0"]["value"] = toml::Value::Float(f0 * 1.2);
    let (ok, junit) = gate("gate-f0", &toml::to_string(&b).unwrap());
    assert!(!ok);
    assert!(
        junit.contains("<testcase classname=\"parameters\" name=\"f0\"><failure"),
        "{junit}"
    );
    assert!(junit.contains("failures=\"1\""), "{junit}");

    // A fit percent above what the run reaches.
    let mut b: toml::Table = committed.parse().unwrap();
    let key = "ev-off-150/motor_speed";
    b["fit_percent"]["values"][key] = toml::Value::Float(99.99 + 1.0);
    let (ok, junit) = gate("gate-fit", &toml::to_string(&b).unwrap());
    assert!(!ok);
    assert!(
        junit.contains(&format!(
            "<testcase classname=\"fit_percent\" name=\"{key}\"><failure"
        )),
        "{junit}"
    );

    // A warning code the baseline fails on: the sample fit says a0 and a1 are hardly
    // determined (the rolling coefficient's tolerance, issue 33).
    let mut b: toml::Table = committed.parse().unwrap();
    b["warnings"]["fail_on"] = toml::Value::Array(vec!["wide_interval".into()]);
    let (ok, junit) = gate("gate-warning", &toml::to_string(&b).unwrap());
    assert!(!ok);
    assert!(
        junit.contains("<testcase classname=\"warnings\" name=\"wide_interval\"><failure"),
        "{junit}"
    );
    assert!(junit.contains("failures=\"1\""), "{junit}");
}

/// What headless Chromium saw of a page at 1280 px wide.
#[derive(Debug)]
struct Probe {
    images: usize,
    loaded: usize,
    /// The page's scroll width beyond its client width, px (0: no horizontal scroll).
    overflow_x: i64,
    /// Figures whose image has no alt text equal to the figure's heading.
    bad_alts: Vec<String>,
    height: u64,
    /// The screenshot's PNG width and height, px, and its size, bytes.
    screenshot: (u32, u32, usize),
}

/// The browser, or `None` (with a message) when there is none. `.ci/run` sets
/// SANDVIB_REQUIRE_CHROMIUM, so that there the test fails instead of passing without a look.
fn browser(test: &str) -> Option<&'static str> {
    let found = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        });
    if found.is_none() {
        assert!(
            std::env::var_os("SANDVIB_REQUIRE_CHROMIUM").is_none(),
            "{test}: SANDVIB_REQUIRE_CHROMIUM is set but no chromium is on PATH"
        );
        eprintln!(
            "SKIPPED {test}: no chromium on PATH (Debian: apt-get install chromium; .ci/run installs it and requires it)"
        );
    }
    found
}

/// Opens `page` in headless Chromium at 1280 × 900: counts the images that loaded, measures
/// horizontal overflow, checks every figure's alt text, and takes a screenshot. The page is
/// probed through a copy with a script that runs once the page has loaded.
fn probe_in_chromium(browser: &str, page: &str, tag: &str) -> Probe {
    let script = r#"<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  var de = document.documentElement;
  var bad = Array.prototype.slice.call(document.querySelectorAll('figure')).filter(function (f) {
    var img = f.querySelector('img'), h = f.querySelector('h3');
    return !img || !h || !img.alt || img.alt !== h.textContent;
  }).map(function (f) { return f.id; });
  document.body.setAttribute('data-probe', 'loaded ' + ok + ' of ' + imgs.length +
    ', overflow ' + (de.scrollWidth - de.clientWidth) + ', badalt [' + bad.join(' ') +
    '], height ' + document.body.scrollHeight);
});
</script>
"#;
    let dir = tempdir(tag);
    let file = dir.join("probe.html");
    std::fs::write(&file, page.replace("</body>", &format!("{script}</body>"))).unwrap();
    let url = format!("file://{}", file.display());
    let common = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        "--window-size=1280,900",
        "--virtual-time-budget=10000",
    ];
    let out = Command::new(browser)
        .args(common)
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    let at = dom.find("data-probe=\"loaded ").unwrap_or_else(|| {
        panic!(
            "no probe result; stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let text: String = dom[at + 12..].chars().take_while(|c| *c != '"').collect();
    eprintln!("chromium ({tag}): {text}");
    let word = |after: &str| -> String {
        let i = text
            .find(after)
            .unwrap_or_else(|| panic!("{after} in {text}"))
            + after.len();
        text[i..]
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '-')
            .collect()
    };
    let bad: String = text[text.find('[').unwrap() + 1..text.find(']').unwrap()].into();
    let shot = dir.join("screenshot.png");
    let out = Command::new(browser)
        .args(common)
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&url)
        .output()
        .unwrap();
    let png = std::fs::read(&shot).unwrap_or_else(|e| {
        panic!(
            "no screenshot ({e}); stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    let be = |k: usize| u32::from_be_bytes(png[k..k + 4].try_into().unwrap());
    Probe {
        loaded: word("loaded ").parse().unwrap(),
        images: word(" of ").parse().unwrap(),
        overflow_x: word("overflow ").parse().unwrap(),
        bad_alts: bad.split_whitespace().map(String::from).collect(),
        height: word("height ").parse().unwrap(),
        screenshot: (be(16), be(20), png.len()),
    }
}

/// Every probe result a page must show: all images loaded, no horizontal scroll at 1280 px,
/// every figure's alt text its title, and a screenshot that is not blank.
fn assert_page_ok(p: &Probe, min_images: usize) {
    assert!(p.images >= min_images, "{p:?}");
    assert_eq!(p.loaded, p.images, "{p:?}");
    assert!(p.overflow_x <= 0, "horizontal scroll at 1280 px: {p:?}");
    assert!(
        p.bad_alts.is_empty(),
        "figures without their alt text: {p:?}"
    );
    assert_eq!((p.screenshot.0, p.screenshot.1), (1280, 900), "{p:?}");
    // A blank white PNG of that size compresses to a few kB; text and figures do not.
    assert!(p.screenshot.2 > 30_000, "the screenshot looks blank: {p:?}");
}

/// At the sample's three loads a0's and a1's intervals are those of the line through the
/// loads' static sinkages, which `fit.json` gives and the report's parameter section names.
#[test]
fn the_report_and_fit_json_say_what_holds_a0_and_a1() {
    let fit = json(&sample().join("fit.json"));
    let line = &fit["prediction_error"]["load_sinkages"];
    assert_eq!(line["loads"].as_array().map(Vec::len), Some(3), "{line}");
    for p in ["a0", "a1"] {
        assert_eq!(
            fit["parameters"][p]["ci95"],
            line[format!("{p}_ci95")],
            "{p}: the line is the wider on the sample"
        );
    }
    let page = std::fs::read_to_string(sample().join("report.html")).unwrap();
    assert!(
        page.contains(
            "also hold the line through the static sinkages a0 F_z + a1 at the fit runs' 3 loads"
        ),
        "the report does not say what holds a0 and a1"
    );
    // And the surface the filter tracked, as fit.json has it.
    let surface = &fit["prediction_error"]["surface"];
    let said = format!(
        "The surface under the runs (the filter's model at the estimate): height {:.2} mm RMS, low-pass corner {:.2} m, longest wavelength {:.1} m",
        1e3 * surface["rms"].as_f64().unwrap(),
        surface["wavelength_min"].as_f64().unwrap(),
        surface["wavelength_max"].as_f64().unwrap()
    );
    assert!(page.contains(&said), "the report does not say: {said}");
    // The data-quality section: on the sample, nothing was found.
    assert!(
        page.contains("<h2>Data quality</h2>")
            && page.contains("Every sample of every run was used"),
        "the report has no data-quality section saying the sample is clean"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sample().join("summary.json")).unwrap())
            .unwrap();
    for r in summary["runs"].as_array().unwrap() {
        let q = &r["data_quality"];
        assert_eq!(q["run"], r["run"]);
        for c in q["channels"].as_array().unwrap() {
            assert_eq!(c["samples_used"], c["samples_read"], "{c}");
        }
    }
}

/// The report opens in headless Chromium at 1280 px: every image loads, nothing scrolls
/// sideways, every figure has its name as alt text, and a screenshot is taken. Every link of
/// the header and the verdict table points at a figure of the page.
#[test]
fn report_renders_in_headless_chromium() {
    let page = std::fs::read_to_string(sample().join("report.html")).unwrap();
    let mut hrefs = page.match_indices("href=\"#").peekable();
    assert!(hrefs.peek().is_some(), "no links to figures");
    for (i, _) in hrefs {
        let id: String = page[i + 7..].chars().take_while(|c| *c != '"').collect();
        assert!(
            page.contains(&format!("<figure id=\"{id}\">")),
            "link to #{id}, which is no figure"
        );
    }
    // Every check passes on the sample: the header says which file to flash, with its hash.
    let hash = sandvib_sha256(&sample().join("calibration.dcm"));
    assert!(
        page.contains(&format!(
            "Flash <code>calibration.dcm</code>, SHA-256 <code class=\"hash\">{hash}</code>"
        )),
        "no flash header with the DCM's hash"
    );
    let Some(browser) = browser("report_renders_in_headless_chromium") else {
        return;
    };
    let images = page.matches("<img ").count();
    let p = probe_in_chromium(browser, &page, "chromium-report");
    assert_page_ok(&p, images.max(9));
    assert!(
        p.height > 2000,
        "the page rendered only {} px high",
        p.height
    );
}

/// The SHA-256 of a file as lowercase hex, by `sha256sum` (an implementation that is not
/// ours).
fn sandvib_sha256(path: &Path) -> String {
    let out = Command::new("sha256sum").arg(path).output().unwrap();
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .next()
        .unwrap()
        .to_string()
}

/// One more test day: the sample's three loads at one torque and one off/on pair, generated
/// with `synth` on a sand that differs from the sample's (`scale`: factor per parameter) with
/// new noise seeds, recorded at `start`; then `run`. Returns the output directory.
fn another_day(tag: &str, start: &str, scale: &[(&str, f64)], seed: u64) -> PathBuf {
    let root = root();
    let dir = tempdir(tag);
    let mut sand: toml::Table = toml::from_str(
        &std::fs::read_to_string(root.join("data-samples/sand/dry-sand.toml")).unwrap(),
    )
    .unwrap();
    for (k, f) in scale {
        let v = sand[*k].as_float().unwrap();
        sand.insert((*k).into(), toml::Value::Float(v * f));
    }
    sand.insert("name".into(), toml::Value::String(format!("{tag} sand")));
    std::fs::write(dir.join("sand.toml"), toml::to_string(&sand).unwrap()).unwrap();
    let keep = [
        "ev-off-150",
        "ev-loaded-off-200",
        "ev-heavy-off-200",
        "ev-off-220",
        "ev-on-220",
    ];
    let samples = root.join("data-samples");
    let mut plan: toml::Table =
        toml::from_str(&std::fs::read_to_string(samples.join("generate-plan.toml")).unwrap())
            .unwrap();
    let runs: Vec<toml::Value> = plan["runs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| keep.contains(&r["name"].as_str().unwrap()))
        .map(|r| {
            let mut r = r.as_table().unwrap().clone();
            for k in ["vehicle", "scenario", "calibration"] {
                if let Some(v) = r.get(k).and_then(|v| v.as_str()) {
                    let abs = samples.join(v).display().to_string();
                    r.insert(k.into(), toml::Value::String(abs));
                }
            }
            r.insert(
                "sand".into(),
                toml::Value::String(dir.join("sand.toml").display().to_string()),
            );
            let s = r["seed"].as_integer().unwrap() + seed as i64;
            r.insert("seed".into(), toml::Value::Integer(s));
            r.insert("start".into(), toml::Value::String(start.into()));
            toml::Value::Table(r)
        })
        .collect();
    assert_eq!(runs.len(), keep.len());
    plan.insert("runs".into(), toml::Value::Array(runs));
    std::fs::write(dir.join("plan.toml"), toml::to_string(&plan).unwrap()).unwrap();
    let logs = dir.join("logs");
    sandvib_into(
        "generate",
        dir.join("plan.toml").to_str().unwrap(),
        &logs,
        None,
    );
    let mut pipeline: toml::Table =
        toml::from_str(&std::fs::read_to_string(root.join("pipelines/sample.toml")).unwrap())
            .unwrap();
    let runs: Vec<toml::Value> = pipeline["runs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| keep.contains(&r["name"].as_str().unwrap()))
        .map(|r| {
            let mut r = r.as_table().unwrap().clone();
            let name = r["name"].as_str().unwrap().to_string();
            let log = logs.join(format!("{name}.mcap")).display().to_string();
            r.insert("log".into(), toml::Value::String(log));
            toml::Value::Table(r)
        })
        .collect();
    pipeline.insert("runs".into(), toml::Value::Array(runs));
    pipeline.remove("simulate");
    let pipes = root.join("pipelines");
    for (_, v) in pipeline["vehicles"].as_table_mut().unwrap().iter_mut() {
        *v = toml::Value::String(pipes.join(v.as_str().unwrap()).display().to_string());
    }
    // The calibration's files (the A2L, the ECU's calibration) are named relative to the
    // pipeline file, which moves.
    for (_, v) in pipeline["calibration"].as_table_mut().unwrap().iter_mut() {
        if let Some(rel) = v.as_str().filter(|s| s.starts_with("..")) {
            *v = toml::Value::String(pipes.join(rel).display().to_string());
        }
    }
    let sand_start = pipes.join(pipeline["sand"].as_str().unwrap());
    pipeline.insert(
        "sand".into(),
        toml::Value::String(sand_start.display().to_string()),
    );
    std::fs::write(dir.join("day.toml"), toml::to_string(&pipeline).unwrap()).unwrap();
    let out_dir = dir.join("out");
    sandvib_into(
        "run",
        dir.join("day.toml").to_str().unwrap(),
        &out_dir,
        None,
    );
    out_dir
}

/// `history` over three test days given out of date order: the sample's day (2025-12-06)
/// and two generated later on sands that moved (f0 −15 %, then f0 +10 % of the sample's). history.json lists
/// them in date order with every free parameter's interval, f_p1, the fit percents and the
/// reductions; a shift is marked exactly where two consecutive intervals do not overlap; the
/// baseline's band is in the JSON; and history.html opens in Chromium with every image.
#[test]
fn history_orders_test_days_and_marks_shifts() {
    // Day 3's sand is not 20 % more slip sinkage (c0 × 1.2), as first tried: there the
    // 220 Nm fit run's windowed motor-speed fit is 85.6 % (issue 12), below the calibration
    // gate, and `run` stops before the validation the history reads.
    let later = another_day("day3", "2026-03-02T10:00:00Z", &[("f0", 1.1)], 2000);
    let sooner = another_day("day2", "2026-02-01T09:30:00Z", &[("f0", 0.85)], 1000);
    let out = tempdir("history").join("out");
    let res = sandvib(
        &[
            "history",
            later.to_str().unwrap(),
            sample().to_str().unwrap(),
            sooner.to_str().unwrap(),
            "--baseline",
            "pipelines/sample.baseline.toml",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let h = json(&out.join("history.json"));
    assert_eq!(h["ordered_by"], "logs start time");
    let days = h["days"].as_array().unwrap();
    // The first sample of a log is its start time plus the sensor's jitter and latency.
    let starts: Vec<&str> = days
        .iter()
        .map(|d| &d["logs_start_utc"].as_str().unwrap()[..16])
        .collect();
    assert_eq!(
        starts,
        ["2025-12-06T05:46", "2026-02-01T09:30", "2026-03-02T10:00"]
    );
    assert_eq!(days[0]["dir"], sample().display().to_string());
    let names = ["f0", "c0", "a0", "a1", "e0", "k_slip", "tau_kt"];
    for d in days {
        for n in names {
            let ci = d["parameters"][n]["ci95"].as_array().unwrap();
            let e = d["parameters"][n]["estimate"].as_f64().unwrap();
            assert!(
                ci[0].as_f64().unwrap() <= e && e <= ci[1].as_f64().unwrap(),
                "{n}"
            );
        }
        let f = d["f_p1_hz"].as_f64().unwrap();
        assert!((1.0..6.0).contains(&f), "f_p1 {f}");
        assert!(d["fit_percent"]["ev-off-150/motor_speed"].as_f64().unwrap() > 90.0);
        assert!(d["reductions"]["ev-on-220 vs ev-off-220/measured/accel_body"].is_number());
    }
    // The day-2 sand has 15 % less f0, day 3's 10 % more than the sample's: the estimates
    // move by about that.
    let f0 = |i: usize| days[i]["parameters"]["f0"]["estimate"].as_f64().unwrap();
    assert!((f0(1) / f0(0) - 0.85).abs() < 0.05, "{} {}", f0(0), f0(1));
    assert!((f0(2) / f0(0) - 1.10).abs() < 0.05, "{} {}", f0(0), f0(2));
    // A shift is marked where, and only where, consecutive intervals do not overlap.
    for i in 1..days.len() {
        for n in names {
            let ci = |d: &serde_json::Value| {
                let c = d["parameters"][n]["ci95"].as_array().unwrap();
                (c[0].as_f64().unwrap(), c[1].as_f64().unwrap())
            };
            let (a, b) = (ci(&days[i - 1]), ci(&days[i]));
            let apart = a.1 < b.0 || b.1 < a.0;
            let marked = days[i]["shifted"]
                .as_array()
                .unwrap()
                .iter()
                .any(|s| s == n);
            assert_eq!(apart, marked, "day {i} {n}: {a:?} {b:?}");
        }
    }
    assert!(
        days[1]["shifted"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s == "f0"),
        "f0 fell 15 % and was not marked: {:#}",
        days[1]
    );
    assert!(h["baseline"]["f0"]["tolerance"].is_number());
    assert!(
        stdout.contains("interval does not overlap the day before"),
        "{stdout}"
    );
    for f in [
        "history-parameters",
        "history-fp1",
        "history-fit-percent",
        "history-reductions",
    ] {
        assert!(out.join("plots").join(format!("{f}.png")).exists(), "{f}");
    }
    let page = std::fs::read_to_string(out.join("history.html")).unwrap();
    assert!(page.contains("3 test day(s), ordered by logs start time"));
    let Some(browser) = browser("history_orders_test_days_and_marks_shifts") else {
        return;
    };
    let p = probe_in_chromium(browser, &page, "chromium-history");
    assert_page_ok(&p, 4);
}

/// The same inputs give the same numbers on 1 and 2 threads: fit.json (wall times aside),
/// the calibration files and validation.json byte for byte.
#[test]
fn outputs_do_not_depend_on_the_thread_count() {
    let one = run_sample("threads-1", Some("1"));
    let two = sample();
    let mut a = json(&one.join("fit.json"));
    let mut b = json(&two.join("fit.json"));
    for v in [&mut a, &mut b] {
        v["wall_time_s"] = serde_json::Value::Null;
        v["pipeline"] = serde_json::Value::Null;
    }
    assert_eq!(a, b);
    for f in [
        "calibration.dcm",
        "calibration.json",
        "calibration.cdfx",
        "validation.json",
        "sand-fitted.toml",
    ] {
        let (x, y) = (
            std::fs::read(one.join(f)).unwrap(),
            std::fs::read(two.join(f)).unwrap(),
        );
        assert!(x == y, "{f} differs between 1 and 2 threads");
    }
}

/// A calibration is refused when the fit does not meet the pipeline's `[calibration]
/// min_fit_percent`: `run` stops after the fit with a message naming the run and channel,
/// and no calibration file is written.
#[test]
fn a_poor_fit_gets_no_calibration() {
    let dir = tempdir("poorfit");
    let root = root();
    let text = std::fs::read_to_string(root.join("pipelines/sample.toml"))
        .unwrap()
        .replace("\"../", &format!("\"{}/", root.display()))
        .replace(
            "ts = 0.001\nmin_fit_percent = 90.0",
            "ts = 0.001\nmin_fit_percent = 99.9",
        );
    assert!(text.contains("min_fit_percent = 99.9"));
    let pipeline = dir.join("strict.toml");
    std::fs::write(&pipeline, text).unwrap();
    let out_dir = dir.join("out");
    let out = sandvib(
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
        ],
        None,
    );
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(
            "the fit is not good enough for a calibration ([calibration] min_fit_percent)"
        ) && stderr.contains("below the required 99.9 %; no calibration is written"),
        "{stderr}"
    );
    assert!(out_dir.join("fit.json").exists());
    assert!(!out_dir.join("calibration.dcm").exists());
    assert!(!out_dir.join("calibration.json").exists());
}
