//! The command-line interface end to end: the binary on the shipped files.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{root, tempdir};

fn sandvib(args: &[&str]) -> Output {
    common::sandvib_on(args, None)
}

/// Asserts that a command succeeded, showing its stderr when not.
fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs a pipeline command (`ingest`, `fit`, …) on the sample pipeline into a fresh directory.
fn on_sample_pipeline(command: &str) -> PathBuf {
    let dir = tempdir(command);
    ok(&sandvib(&[
        command,
        "pipelines/sample.toml",
        "--out",
        dir.to_str().unwrap(),
        "--force",
    ]));
    dir
}

/// The sample pipeline's `fit` output, run once for the tests that read it (two tests that
/// each ran it into the same directory raced each other).
fn sample_fit() -> &'static Path {
    static FIT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    FIT.get_or_init(|| on_sample_pipeline("fit"))
}

const EV: &str = "data-samples/vehicles/ev-csuv.toml";
const SAND: &str = "data-samples/sand/dry-sand.toml";

/// Runs `linearize --json` and checks its shape and that the first pole lies in `[lo, hi]` Hz.
fn check_linearize_json(region: &str, lo: f64, hi: f64) {
    let out = sandvib(&[
        "linearize",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--region",
        region,
        "--json",
    ]);
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let poles = v["poles"].as_array().unwrap();
    assert_eq!(poles.len(), 2);
    assert_eq!(v["zeros"].as_array().unwrap().len(), 2);
    let f: Vec<f64> = poles
        .iter()
        .map(|p| p["freq_hz"].as_f64().unwrap())
        .collect();
    assert!(f[0] < f[1], "poles not ascending: {f:?}");
    assert!(poles.iter().all(|p| p["zeta"].as_f64().unwrap() > 0.0));
    assert_eq!(v["alpha"].as_array().unwrap().len(), 5);
    assert_eq!(v["beta"].as_array().unwrap().len(), 5);
    // In both regions the low pole pair is the resonance that Fig. 9 shows.
    assert!(
        (lo..=hi).contains(&f[0]),
        "{region}: first pole at {} Hz",
        f[0]
    );
}

#[test]
fn linearize_prints_json_modes() {
    check_linearize_json("linear", 8.0, 12.0);
    check_linearize_json("nonlinear", 2.0, 4.0);
}

#[test]
fn linearize_reports_a_bad_file_with_its_key() {
    let dir = tempdir("badveh");
    let bad = dir.join("v.toml");
    let text = std::fs::read_to_string(root().join(EV))
        .unwrap()
        .replace("tire_radius = 0.338", "tire_radius = 338");
    std::fs::write(&bad, text).unwrap();
    let out = sandvib(&[
        "linearize",
        "--vehicle",
        bad.to_str().unwrap(),
        "--sand",
        SAND,
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("tire_radius") && err.contains("338") && err.contains("v.toml"),
        "{err}"
    );
}

#[test]
fn simulate_writes_every_state_and_output() {
    let dir = tempdir("sim");
    let csv = dir.join("run.csv");
    let out = sandvib(&[
        "simulate",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--scenario",
        "data-samples/scenarios/tip-in.toml",
        "--out",
        csv.to_str().unwrap(),
    ]);
    ok(&out);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "t[s]",
        "omega_m[rad/s]",
        "z_t[m]",
        "x[m]",
        "a_body[m/s^2]",
        "a_tire[m/s^2]",
        "slip[m/s]",
        "f_z[N]",
    ] {
        assert!(header.contains(&col), "missing column {col}");
    }
    // 10 s at 1 kHz, both ends included.
    assert_eq!(lines.clone().count(), 10_001);
    let last: Vec<f64> = lines
        .last()
        .unwrap()
        .split(',')
        .map(|c| c.parse().unwrap())
        .collect();
    assert_eq!(last.len(), header.len());
    assert!((last[0] - 10.0).abs() < 1e-9);
}

#[test]
fn run_refuses_a_non_empty_out_dir() {
    let dir = tempdir("runout");
    std::fs::write(dir.join("old.txt"), "x").unwrap();
    let out = sandvib(&[
        "run",
        "pipelines/sample.toml",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert!(dir.join("old.txt").exists());
}

#[test]
fn simulate_reads_a_csv_torque_column() {
    let dir = tempdir("csvtorque");
    std::fs::write(
        dir.join("torque.csv"),
        "time,tq\n0,100\n1,100\n1.5,200\n3,200\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("sc.toml"),
        "duration = 3.0\ninitial_speed = 3.0\n[torque]\nkind = \"csv\"\nfile = \"torque.csv\"\ncolumn = \"tq\"\ntime_column = \"time\"\n",
    )
    .unwrap();
    let csv = dir.join("out.csv");
    let out = sandvib(&[
        "simulate",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--scenario",
        dir.join("sc.toml").to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    ok(&out);
    let text = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "t_m[Nm]").unwrap();
    let tm_at = |row: usize| -> f64 {
        text.lines()
            .nth(row + 1)
            .unwrap()
            .split(',')
            .nth(col)
            .unwrap()
            .parse()
            .unwrap()
    };
    assert_eq!(tm_at(500), 100.0);
    assert!((tm_at(1250) - 150.0).abs() < 1e-9, "{}", tm_at(1250));
    assert_eq!(tm_at(2500), 200.0);

    // A missing column is an error naming the file and the column.
    std::fs::write(
        dir.join("sc.toml"),
        "duration = 3.0\n[torque]\nkind = \"csv\"\nfile = \"torque.csv\"\ncolumn = \"nope\"\n",
    )
    .unwrap();
    let out = sandvib(&[
        "simulate",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--scenario",
        dir.join("sc.toml").to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("torque.csv") && err.contains("`t`"),
        "{err}"
    );
}

#[test]
fn synthesize_writes_a_checked_calibration_and_diff_cal_compares() {
    let dir = tempdir("synth");
    let out = sandvib(&[
        "synthesize",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--out",
        dir.to_str().unwrap(),
    ]);
    ok(&out);
    let dcm = std::fs::read_to_string(dir.join("calibration.dcm")).unwrap();
    assert!(
        dcm.contains("KONSERVIERUNG_FORMAT 2.0") && dcm.contains("FESTWERTEBLOCK VIBCTL_FF_B 3")
    );
    assert!(dir.join("calibration.json").exists());
    // Against itself: no difference, exit 0. Against a changed k: exit 1, the entry listed.
    let same = sandvib(&[
        "diff-cal",
        dir.join("calibration.dcm").to_str().unwrap(),
        dir.join("calibration.dcm").to_str().unwrap(),
    ]);
    assert!(same.status.success());
    let other = dir.join("k08");
    let out = sandvib(&[
        "synthesize",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--k",
        "0.8",
        "--out",
        other.to_str().unwrap(),
    ]);
    ok(&out);
    let diff = sandvib(&[
        "diff-cal",
        dir.join("calibration.dcm").to_str().unwrap(),
        other.join("calibration.dcm").to_str().unwrap(),
    ]);
    assert_eq!(diff.status.code(), Some(1));
    let text = String::from_utf8_lossy(&diff.stdout);
    assert!(
        text.contains("VIBCTL_K") && text.contains("VIBCTL_BP_B") && !text.contains("VIBCTL_FF_B"),
        "{text}"
    );
    // A failing check writes nothing.
    let bad = dir.join("bad");
    let out = sandvib(&[
        "synthesize",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--ts",
        "0.01",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("check"));
    assert!(!bad.join("calibration.dcm").exists());
}

/// The three calibration files hold the same values: `diff-cal` finds none between the DCM,
/// the CDFX and the JSON, and `simulate --calibration` gives the same CSV from each.
/// `--a2l` checks first: the sample ECU description accepts; one whose f_p1 limit is below
/// the calibration's refuses with the label, the line and the limit, and writes nothing.
#[test]
fn cdfx_holds_the_dcms_values_and_the_a2l_check_gates_the_write() {
    let dir = tempdir("cdfx");
    let out = sandvib(&[
        "synthesize",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--a2l",
        "data-samples/ecu/ev-vibctl.a2l",
        "--out",
        dir.to_str().unwrap(),
    ]);
    ok(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("every label is a characteristic"));
    let f = |n: &str| dir.join(n).to_str().unwrap().to_string();
    for (a, b) in [
        ("calibration.dcm", "calibration.cdfx"),
        ("calibration.cdfx", "calibration.json"),
    ] {
        let d = sandvib(&["diff-cal", &f(a), &f(b)]);
        assert!(
            d.status.success() && String::from_utf8_lossy(&d.stdout).contains("no values differ"),
            "{a} vs {b}: {}",
            String::from_utf8_lossy(&d.stdout)
        );
    }
    let mut csv = Vec::new();
    for cal in ["calibration.dcm", "calibration.cdfx"] {
        let file = dir.join(format!("{cal}.csv"));
        ok(&sandvib(&[
            "simulate",
            "--vehicle",
            EV,
            "--sand",
            SAND,
            "--scenario",
            "data-samples/scenarios/ev-step-220.toml",
            "--calibration",
            &f(cal),
            "--out",
            file.to_str().unwrap(),
        ]));
        csv.push(std::fs::read(&file).unwrap());
    }
    assert!(csv[0] == csv[1], "closed loop differs between DCM and CDFX");
    let refused = dir.join("refused");
    let out = sandvib(&[
        "synthesize",
        "--vehicle",
        EV,
        "--sand",
        SAND,
        "--a2l",
        "crates/calib/tests/fixtures/a2l/out-of-limit.a2l",
        "--out",
        refused.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no calibration is written")
            && err.contains("label `VIBCTL_OMEGA_P1`")
            && err.contains("UPPER_LIMIT 1.5e1")
            && err.contains("out-of-limit.a2l line 19"),
        "{err}"
    );
    assert!(!refused.exists() || std::fs::read_dir(&refused).unwrap().next().is_none());
}

#[test]
fn simulate_closes_the_loop_with_a_calibration() {
    let dir = tempdir("closed");
    let (off, on) = (dir.join("off.csv"), dir.join("on.csv"));
    let sc = "data-samples/scenarios/fig10-2000nm.toml";
    let cal = "data-samples/calibration/calibration.dcm";
    for (csv, extra) in [(&off, None), (&on, Some(cal))] {
        let mut args = vec![
            "simulate",
            "--vehicle",
            EV,
            "--sand",
            SAND,
            "--scenario",
            sc,
            "--out",
            csv.to_str().unwrap(),
        ];
        if let Some(c) = extra {
            args.extend(["--calibration", c]);
        }
        let out = sandvib(&args);
        ok(&out);
    }
    // After the start-up, the body acceleration around f_p1 (2.84 Hz) is at least halved.
    let band = |p: &PathBuf| {
        let text = std::fs::read_to_string(p).unwrap();
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let col = header.iter().position(|h| *h == "a_body[m/s^2]").unwrap();
        let v: Vec<f64> = text
            .lines()
            .skip(2001)
            .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
            .collect();
        sandvib_model::signal::welch(&v, 1000.0, 4096).band_rms(2.0, 4.0)
    };
    assert!(
        band(&on) < 0.5 * band(&off),
        "on {} vs off {}",
        band(&on),
        band(&off)
    );
}

#[test]
fn inspect_reports_what_a_day_s_logs_got_wrong() {
    // A pipeline: ingest's checks per run and channel.
    let out = sandvib(&[
        "inspect",
        "data-samples/open-faults/pipelines/o04_wheels_nan_inf.toml",
    ]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    let row = text
        .lines()
        .find(|l| l.contains("o04 | wheel_speed"))
        .unwrap_or_else(|| panic!("no row for o04/wheel_speed:\n{text}"));
    assert!(row.contains("1467 / 1500"), "{row}");
    assert!(row.contains("non-finite 3.09–3.11 s (1)"), "{row}");
    assert!(row.contains("non-finite 5.19–5.50 s (30)"), "{row}");
    let rows = text.lines().filter(|l| l.starts_with("  o0")).count();
    assert_eq!(rows, 1, "one row only:\n{text}");
    let out = sandvib(&["inspect", "pipelines/open-set.toml"]);
    ok(&out);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("every sample of every run is used"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // A log: per topic, messages out of order, duplicates and gaps.
    let out = sandvib(&[
        "inspect",
        "data-samples/open-faults/logs/run01_ev_protobuf_wheels_dup_swap.mcap",
        "--json",
    ]);
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let wheels = v["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/chassis/wheels")
        .unwrap();
    assert_eq!(
        (
            wheels["out_of_order"].as_u64(),
            wheels["duplicates"].as_u64()
        ),
        (Some(15), Some(15))
    );
    let out = sandvib(&[
        "inspect",
        "data-samples/open-faults/logs/run01_ev_protobuf_gnss_dropout3s.mcap",
        "--json",
    ]);
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let gnss = v["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/gnss/vel")
        .unwrap();
    assert_eq!(gnss["gaps"], 1);
    assert!((gnss["longest_interval_s"].as_f64().unwrap() - 3.1).abs() < 0.01);
}

#[test]
fn inspect_and_ingest_the_sample_logs() {
    let out = sandvib(&["inspect", "data-samples/logs/ev-on-220.mcap", "--json"]);
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let topics = v["topics"].as_array().unwrap();
    assert_eq!(topics.len(), 5);
    let imu = topics.iter().find(|t| t["topic"] == "/imu/body").unwrap();
    assert_eq!(imu["messages"], 5001);
    assert!((imu["rate_hz"].as_f64().unwrap() - 500.0).abs() < 1.0);
    assert_eq!(v["attachments"][0]["name"], "calibration.dcm");
    let out = sandvib(&[
        "inspect",
        "data-samples/logs/ev-off-180.csv",
        "--separator",
        ";",
        "--decimal-comma",
        "--json",
    ]);
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["columns"].as_array().unwrap().len(), 14);

    let dir = on_sample_pipeline("ingest");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ingest.json")).unwrap()).unwrap();
    assert_eq!(summary["runs"].as_array().unwrap().len(), 11);
    for r in summary["runs"].as_array().unwrap() {
        assert_eq!(r["data_quality"]["run"], r["run"]);
        assert!(r["data_quality"]["channels"].as_array().unwrap().len() >= 4);
    }
    let csv = std::fs::read_to_string(dir.join("ev-off-150.csv")).unwrap();
    assert!(csv.starts_with("t,"));
    assert_eq!(csv.lines().count(), 9901 + 1);
}

#[test]
fn fit_writes_fit_json_and_a_sand_file_that_loads() {
    let dir = sample_fit();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("fit.json")).unwrap()).unwrap();
    for name in ["f0", "c0", "a0", "a1", "e0", "k_slip", "tau_kt"] {
        let p = &v["parameters"][name];
        assert!(p["estimate"].as_f64().unwrap() > 0.0, "{name}");
        assert_eq!(p["free"], true);
        assert_eq!(p["ci95"].as_array().unwrap().len(), 2);
        assert!(p["unit"].is_string());
    }
    assert_eq!(v["correlation"]["names"].as_array().unwrap().len(), 7);
    assert!(v["cost"]["final"].as_f64().unwrap() < v["cost"]["initial"].as_f64().unwrap());
    assert!(v["simulations"].as_u64().unwrap() > 0 && v["iterations"].as_u64().unwrap() > 0);
    assert!(
        v["fit_percent"]["ev-off-150"]["motor_speed"]
            .as_f64()
            .unwrap()
            > 90.0
    );
    // The fitted sand file is a sand file that linearize reads.
    let sand = dir.join("sand-fitted.toml");
    let out = sandvib(&[
        "linearize",
        "--vehicle",
        EV,
        "--sand",
        sand.to_str().unwrap(),
        "--json",
    ]);
    ok(&out);
}

#[test]
fn synthesize_from_a_fit_carries_provenance_and_refuses_a_poor_fit() {
    let fit = sample_fit();
    let sand = fit.join("sand-fitted.toml");
    let json = fit.join("fit.json");
    let out_dir = fit.join("cal");
    let args = |min: &str, out: &PathBuf| -> Vec<String> {
        [
            "synthesize",
            "--vehicle",
            EV,
            "--sand",
            sand.to_str().unwrap(),
            "--fit",
            json.to_str().unwrap(),
            "--min-fit-percent",
            min,
            "--out",
            out.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let run = |a: Vec<String>| sandvib(&a.iter().map(String::as_str).collect::<Vec<_>>());
    ok(&run(args("90", &out_dir)));
    let dcm = std::fs::read_to_string(out_dir.join("calibration.dcm")).unwrap();
    assert!(
        dcm.contains("* log: ev-off-150 sha256=")
            && dcm.contains("* fit: ev-off-150/motor_speed = "),
        "{dcm}"
    );
    // Designed on the vehicle values the fit estimated, as `run` does, and saying so.
    assert!(
        dcm.contains("vehicle values estimated from the logs: ") && dcm.contains("tire_radius = "),
        "{dcm}"
    );
    let refused = fit.join("refused");
    let out = run(args("99.99", &refused));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("below the required 99.99 %"));
    assert!(!refused.join("calibration.dcm").exists());
    // A fit whose model does not explain one run as it explains the others: refused,
    // naming the run and the channel.
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let e = &mut v["explained"][1];
    e["std_ratio"] = 1.9.into();
    let (bad_run, bad_channel) = (e["run"].clone(), e["channel"].clone());
    let bad = fit.join("unexplained.json");
    std::fs::write(&bad, serde_json::to_string(&v).unwrap()).unwrap();
    let mut a = args("90", &fit.join("unexplained"));
    a[6] = bad.to_str().unwrap().to_string();
    let out = run(a);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "the model does not explain run `{}` channel `{}`",
            bad_run.as_str().unwrap(),
            bad_channel.as_str().unwrap()
        )),
        "{err}"
    );
    assert!(!fit.join("unexplained").join("calibration.dcm").exists());
}

/// The `[[cli]]` cases of `data-samples/bad/expected.toml`: each corpus file that the CLI
/// reads is refused with exactly its error (the first line of stderr that starts with
/// "error: "). A new case is a new file and entry there, not a change here.
#[test]
fn bad_pipeline_and_parameter_files_are_refused_exactly() {
    let text = std::fs::read_to_string(root().join("data-samples/bad/expected.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let cases = table["cli"].as_array().expect("[[cli]] cases");
    assert!(cases.len() >= 4, "{} cases", cases.len());
    for (i, case) in cases.iter().enumerate() {
        let file = format!("data-samples/bad/{}", case["file"].as_str().unwrap());
        let out = tempdir(&format!("badcorpus-{i}")).join("out");
        let args: Vec<String> = case["args"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| {
                a.as_str()
                    .unwrap()
                    .replace("{file}", &file)
                    .replace("{out}", out.to_str().unwrap())
            })
            .collect();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let res = sandvib(&args);
        assert!(!res.status.success(), "{args:?} succeeded");
        let stderr = String::from_utf8_lossy(&res.stderr);
        let first = stderr
            .lines()
            .find(|l| l.starts_with("error: "))
            .unwrap_or("");
        assert_eq!(first, case["error"].as_str().unwrap(), "{file}: {stderr}");
    }
    // The whole chain reaches the user: the unknown signal's cause, below the first line.
    let dir = tempdir("badcorpus-chain").join("out");
    let unknown = sandvib(&[
        "run",
        "data-samples/bad/unknown-signal.toml",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&unknown.stderr).contains(
        "unknown canonical signal `motor_sped` (known: torque_request, motor_torque, motor_speed, wheel_speed, vehicle_speed, accel_body, accel_tire, vib_control, and the table `csv`)"
    ));
}

/// A log whose protobuf schema makes the descriptor parser panic (found by the fuzzer): the
/// user sees one error naming the file and the schema, not a panic message.
#[test]
fn a_parser_panic_on_a_corrupt_log_is_an_error_not_a_crash() {
    let dir = tempdir("parser-panic");
    let root = root().canonicalize().unwrap();
    let log = root.join("crates/ingest/tests/fuzz-regressions/mcap-malformed-descriptor-set.mcap");
    let text = std::fs::read_to_string(root.join("data-samples/bad/missing-log.toml"))
        .unwrap()
        .replace("../logs/ev-off-151.mcap", log.to_str().unwrap())
        .replace("\"../", &format!("\"{}/data-samples/", root.display()));
    let pipeline = dir.join("pipeline.toml");
    std::fs::write(&pipeline, text).unwrap();
    let out = sandvib(&[
        "ingest",
        pipeline.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr,
        format!(
            "ingesting 1 run(s)\nerror: ingesting run `ev-off-150`: {}: channel `vehicle_speed`: cannot decode message on topic `/gnss/vel` (protobuf): schema `sandvib.testrig.GnssVel` is a malformed FileDescriptorSet (the descriptor decoder failed: index out of bounds: the len is 0 but the index is 0)\n",
            log.display()
        )
    );
}

/// `inspect` reads every committed MF4 file (the fixtures and the bad corpus' good file):
/// groups, channels with units, samples and rates, as text and as JSON.
#[test]
fn inspect_reads_every_committed_mf4_file() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("data-samples/mdf"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mf4"))
        .collect();
    files.push(root().join("data-samples/bad/good-short.mf4"));
    assert!(files.len() >= 4, "{files:?}");
    for f in &files {
        let text = sandvib(&["inspect", f.to_str().unwrap()]);
        ok(&text);
        let out = String::from_utf8_lossy(&text.stdout);
        assert!(
            out.contains("MDF 4.10, started 2025-12-06T05:46:40.000Z, 5 channel group(s)")
                && out.contains("`IMU_Tire` (source `IMU knuckle`)")
                && out.contains("MotorSpeed"),
            "{}: {out}",
            f.display()
        );
        let json = sandvib(&["inspect", f.to_str().unwrap(), "--json"]);
        ok(&json);
        let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
        assert_eq!(v["format"], "mdf4");
        let groups = v["groups"].as_array().unwrap();
        assert_eq!(groups.len(), 5);
        let imu = groups
            .iter()
            .find(|g| g["acquisition_name"] == "IMU_Body")
            .unwrap();
        let acc = imu["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == "Acc_Z")
            .unwrap();
        assert_eq!(acc["unit"], "g");
        assert!((acc["rate_hz"].as_f64().unwrap() - 500.0).abs() < 1.0);
    }
}

/// Every number of two JSON documents equal to `rel`, every string and key equal, except
/// under the keys in `skip` (paths, hashes and wall times, which differ between the two).
fn same_json(a: &serde_json::Value, b: &serde_json::Value, rel: f64, skip: &[&str], at: &str) {
    use serde_json::Value::*;
    match (a, b) {
        (Number(x), Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= rel * x.abs().max(y.abs()),
                "{at}: {x} vs {y}"
            );
        }
        (Object(x), Object(y)) => {
            let keys = |o: &serde_json::Map<std::string::String, serde_json::Value>| {
                o.keys()
                    .filter(|k| !skip.contains(&k.as_str()))
                    .cloned()
                    .collect::<Vec<_>>()
            };
            assert_eq!(keys(x), keys(y), "{at}");
            for k in keys(x) {
                same_json(&x[&k], &y[&k], rel, skip, &format!("{at}.{k}"));
            }
        }
        (Array(x), Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                same_json(p, q, rel, skip, &format!("{at}[{i}]"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// `run` on a pipeline whose fit runs are three MF4 files (written by asammdf) gives the same
/// fit.json, every number to 1e-6 relative, as `run` on the same three runs as MCAP logs.
/// (The fixtures store what the fit reads without loss: counts with linear and rational
/// conversions, float64. With the accelerations in float32, as first written, the data
/// differed by float32 rounding and so did the fit: estimates by 3e-7, the surface RMS by
/// 1.6e-5, the initial cost by 1.2e-6.)
#[test]
fn run_on_mf4_runs_gives_the_fit_of_the_same_runs_as_mcap() {
    let dir = tempdir("mdf-fit");
    let root = root();
    let mdf = root.join("data-samples/mdf/mdf.toml");
    let mut twin: toml::Table = std::fs::read_to_string(&mdf).unwrap().parse().unwrap();
    let sample: toml::Table = std::fs::read_to_string(root.join("pipelines/sample.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let abs = |rel: &str| {
        root.join("data-samples/mdf")
            .join(rel)
            .display()
            .to_string()
    };
    twin.insert("sand".into(), abs(twin["sand"].as_str().unwrap()).into());
    for (_, v) in twin["vehicles"].as_table_mut().unwrap().iter_mut() {
        *v = abs(v.as_str().unwrap()).into();
    }
    for (_, v) in twin["calibration"].as_table_mut().unwrap().iter_mut() {
        *v = abs(v.as_str().unwrap()).into();
    }
    for r in twin["runs"].as_array_mut().unwrap() {
        let r = r.as_table_mut().unwrap();
        let name = r["name"].as_str().unwrap().to_string();
        let log = root.join(format!("data-samples/logs/{name}.mcap"));
        r.insert("log".into(), log.display().to_string().into());
        r.insert("channels".into(), "testrig".into());
    }
    let maps = twin["channels"].as_table_mut().unwrap();
    maps.insert("testrig".into(), sample["channels"]["testrig"].clone());
    let twin_path = dir.join("mcap.toml");
    std::fs::write(&twin_path, toml::to_string(&twin).unwrap()).unwrap();
    let fit = |pipeline: &str, out: &str| {
        let out = dir.join(out);
        ok(&sandvib(&["run", pipeline, "--out", out.to_str().unwrap()]));
        let text = std::fs::read_to_string(out.join("fit.json")).unwrap();
        serde_json::from_str::<serde_json::Value>(&text).unwrap()
    };
    let a = fit(mdf.to_str().unwrap(), "mf4");
    let b = fit(twin_path.to_str().unwrap(), "mcap");
    same_json(
        &a,
        &b,
        1e-6,
        &["pipeline", "logs", "wall_time_s", "offsets"],
        "fit.json",
    );
    assert_eq!(
        a["logs"].as_object().unwrap().keys().collect::<Vec<_>>(),
        ["ev-heavy-off-200", "ev-loaded-off-200", "ev-off-150"]
    );
}

/// `inspect --json` on one log of each format, as snapshots: the document is typed
/// (`inspect::Report`), and a change to its fields shows up in review. The paths are
/// relative to the repository, so nothing needs redacting.
#[test]
fn inspect_json_snapshots() {
    let cases: [(&str, &[&str]); 3] = [
        ("inspect-mcap", &["data-samples/logs/ev-on-220.mcap"]),
        ("inspect-mdf4", &["data-samples/mdf/ev-off-150.mf4"]),
        (
            "inspect-csv",
            &[
                "data-samples/logs/ev-off-180.csv",
                "--separator",
                ";",
                "--decimal-comma",
            ],
        ),
    ];
    for (name, args) in cases {
        let mut all = vec!["inspect", "--json"];
        all.extend_from_slice(args);
        let out = sandvib(&all);
        ok(&out);
        let text = String::from_utf8(out.stdout).expect("JSON is UTF-8");
        serde_json::from_str::<serde_json::Value>(&text).expect("inspect --json prints JSON");
        insta::assert_snapshot!(name, text);
    }
}

/// Every DCM file other tools wrote (`data-samples/ecu-files/dcm/`), in whatever encoding:
/// `diff-cal F F` finds nothing different; a Latin-1 file that does not parse is named
/// with how it was read.
#[test]
fn diff_cal_reads_other_tools_dcm_files() {
    let dir = std::path::Path::new("data-samples/ecu-files/dcm");
    let mut n = 0;
    for e in std::fs::read_dir(root().join(dir)).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "dcm") {
            continue;
        }
        let f = dir.join(p.file_name().unwrap());
        let d = sandvib(&["diff-cal", f.to_str().unwrap(), f.to_str().unwrap()]);
        assert!(
            d.status.success() && String::from_utf8_lossy(&d.stdout).contains("no values differ"),
            "{}: {}{}",
            f.display(),
            String::from_utf8_lossy(&d.stdout),
            String::from_utf8_lossy(&d.stderr)
        );
        n += 1;
    }
    assert!(n >= 4, "{n} files");
    let bad = tempdir("latin1-bad").join("bad.dcm");
    std::fs::write(
        &bad,
        b"KONSERVIERUNG_FORMAT 2.0\nFESTWERT X\n   EINHEIT_W \"\xB0C\"\n   WERT zwei\nEND\n",
    )
    .unwrap();
    let d = sandvib(&["diff-cal", bad.to_str().unwrap(), bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&d.stderr);
    assert!(
        !d.status.success()
            && err.contains("read as windows-1252")
            && err.contains(":4: X: WERT \"zwei\" is not a number"),
        "{err}"
    );
}

/// An A2L split as suppliers ship it (`data-samples/ecu/split/`): the characteristics in a
/// file of their own in ISO-8859-1, included by a path relative to the including file.
/// `synthesize --a2l` run from another directory reads it and accepts the calibration.
#[test]
fn an_a2l_with_a_relative_include_is_read_from_its_own_folder() {
    let dir = tempdir("a2l-include");
    let a2l = root().join("data-samples/ecu/split/ev-vibctl.a2l");
    let out = common::sandvib_in(
        &dir,
        &[
            "synthesize",
            "--vehicle",
            root().join(EV).to_str().unwrap(),
            "--sand",
            root().join(SAND).to_str().unwrap(),
            "--a2l",
            a2l.to_str().unwrap(),
            "--out",
            dir.join("out").to_str().unwrap(),
        ],
    );
    ok(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("every label is a characteristic"));
}

/// `merge-cal` into another tool's DCM and into a CDFX: with the ECU's A2L the controller's
/// labels are added, `diff-cal ECU NEW` lists only them, and merged again they are replaced
/// in place (the same bytes); a value beyond an A2L limit is refused with the label, the A2L
/// line and the limit, and nothing is written.
#[test]
fn merge_cal_puts_the_controller_into_an_ecu_calibration() {
    let out = tempdir("merge-cal");
    let a2l = "data-samples/ecu/ev-vibctl.a2l";
    for ecu in [
        "data-samples/ecu-files/dcm/dcmreader-sample.dcm",
        "data-samples/ecu-files/cdfx/own-cdf20-layout.cdfx",
    ] {
        let ext = ecu.rsplit('.').next().unwrap();
        let new = out.join(format!("merged.{ext}"));
        let new = new.to_str().unwrap();
        let m = sandvib(&[
            "merge-cal",
            ecu,
            "pipelines/outputs/sample/calibration.json",
            "--out",
            new,
            "--a2l",
            a2l,
        ]);
        ok(&m);
        assert!(
            String::from_utf8_lossy(&m.stderr).contains("15 added"),
            "{}",
            String::from_utf8_lossy(&m.stderr)
        );
        let d = sandvib(&["diff-cal", ecu, new]);
        let listed: std::collections::BTreeSet<String> = String::from_utf8_lossy(&d.stdout)
            .lines()
            .skip(1)
            .map(|l| l.split_whitespace().next().unwrap().to_string())
            .collect();
        assert_eq!(listed.len(), 15, "{ecu}: {listed:?}");
        assert!(
            listed.iter().all(|n| n.starts_with("VIBCTL_")),
            "{ecu}: {listed:?}"
        );
        // Merged into the merged file, the labels are replaced and nothing else moves.
        let again = out.join(format!("again.{ext}"));
        let again = again.to_str().unwrap();
        ok(&sandvib(&[
            "merge-cal",
            new,
            "pipelines/outputs/sample/calibration.dcm",
            "--out",
            again,
        ]));
        assert_eq!(
            std::fs::read(new).unwrap(),
            std::fs::read(again).unwrap(),
            "{ecu}"
        );
        // An existing output is kept unless --force.
        let kept = sandvib(&[
            "merge-cal",
            ecu,
            "pipelines/outputs/sample/calibration.dcm",
            "--out",
            again,
            "--a2l",
            a2l,
        ]);
        assert!(
            !kept.status.success() && String::from_utf8_lossy(&kept.stderr).contains("--force")
        );
        let refused = out.join(format!("refused.{ext}"));
        let r = sandvib(&[
            "merge-cal",
            ecu,
            "pipelines/outputs/sample/calibration.dcm",
            "--out",
            refused.to_str().unwrap(),
            "--a2l",
            "crates/calib/tests/fixtures/a2l/out-of-limit.a2l",
        ]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(
            !r.status.success()
                && err.contains("nothing is merged")
                && err.contains("is outside LOWER_LIMIT 6.2832e0 … UPPER_LIMIT 1.5e1")
                && err.contains("out-of-limit.a2l line 19"),
            "{err}"
        );
        // The label and the value it has in the calibration (the fit's, so not written here
        // to its last digit: about 17.85 rad/s, above the limit of 15).
        let value: f64 = err
            .split("label `VIBCTL_OMEGA_P1` = ")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no value of VIBCTL_OMEGA_P1 in: {err}"));
        assert!((value - 17.853).abs() < 0.05, "{err}");
        assert!(
            !refused.exists(),
            "a refused merge wrote {}",
            refused.display()
        );
    }
}
