//! `sandvib run` end to end on the sample pipeline, the CI gate, the report in a browser,
//! and reproducibility across thread counts.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn sandvib(args: &[&str], threads: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sandvib"));
    c.current_dir(root()).args(args);
    if let Some(t) = threads {
        c.env("RAYON_NUM_THREADS", t);
    }
    c.output().expect("run sandvib")
}

fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sandvib-pipe-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_sample(tag: &str, threads: Option<&str>) -> PathBuf {
    let dir = tempdir(tag).join("out");
    let out = sandvib(
        &[
            "run",
            "pipelines/sample.toml",
            "--out",
            dir.to_str().unwrap(),
        ],
        threads,
    );
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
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
}

/// The report opens in headless Chromium, and every image in it loads. The page is probed
/// through a copy with a script that counts the loaded images once the page has loaded.
#[test]
fn report_renders_in_headless_chromium() {
    let Some(browser) = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
    else {
        eprintln!(
            "SKIPPED report_renders_in_headless_chromium: no chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)"
        );
        return;
    };
    let page = std::fs::read_to_string(sample().join("report.html")).unwrap();
    let images = page.matches("<img ").count();
    assert!(images >= 9, "{images} images");
    let probe = r#"<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.setAttribute('data-probe', 'loaded ' + ok + ' of ' + imgs.length + ', height ' + document.body.scrollHeight);
});
</script>
"#;
    let dir = tempdir("chromium");
    let file = dir.join("probe.html");
    std::fs::write(&file, page.replace("</body>", &format!("{probe}</body>"))).unwrap();
    let out = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--virtual-time-budget=10000",
            "--dump-dom",
        ])
        .arg(format!("file://{}", file.display()))
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    let at = dom.find("data-probe=\"loaded ").unwrap_or_else(|| {
        panic!(
            "no probe result; stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let probe: String = dom[at + 12..].chars().take_while(|c| *c != '"').collect();
    eprintln!("chromium: {probe}");
    assert!(
        probe.starts_with(&format!("loaded {images} of {images},")),
        "{probe}"
    );
    let height: u64 = probe.rsplit(' ').next().unwrap().parse().unwrap();
    assert!(height > 2000, "the page rendered only {height} px high");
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
