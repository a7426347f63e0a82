//! What the binary's integration tests (`cli.rs`, `pipeline.rs`, …) share: the repository
//! root, the binary, and a scratch directory per test.

// Each test binary compiles this module and uses a part of it.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The repository root, where the tests run the binary (the pipelines' paths are relative
/// to it).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `sandvib ARGS` from the repository root, on `threads` rayon threads when given.
pub fn sandvib_on(args: &[&str], threads: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sandvib"));
    c.current_dir(root()).args(args);
    if let Some(t) = threads {
        c.env("RAYON_NUM_THREADS", t);
    }
    c.output().expect("run sandvib")
}

/// `sandvib ARGS` from directory `dir` (for paths that must not depend on the working
/// directory).
pub fn sandvib_in(dir: &std::path::Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sandvib"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("run sandvib")
}

/// A fresh directory for one test's files under cargo's scratch directory for integration
/// tests (`target/tmp`), named by the test binary and the tag, emptied when a test asks
/// for it again: one per tag and not per process, so runs no longer pile up under /tmp
/// (1 268 such directories had), and what a failed test wrote is still there to look at.
pub fn tempdir(tag: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("sandvib-{}-{tag}", env!("CARGO_CRATE_NAME")));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The published truth of the independent sets (`data-samples/open-set`, `open-faults` and
/// `open-surfaces`: their READMEs).
pub const OPEN_TRUTH: [(&str, f64); 7] = [
    ("f0", 450000.0),
    ("c0", 0.030),
    ("a0", 1.8e-6),
    ("a1", 0.015),
    ("e0", 4.5),
    ("k_slip", 2100.0),
    ("tau_kt", 0.060),
];

/// `sandvib fit PIPELINE --out OUT --force`, asserted to succeed, and its `fit.json`.
pub fn fit_json(pipeline: &std::path::Path, out: &std::path::Path) -> serde_json::Value {
    let o = sandvib_on(
        &[
            "fit",
            pipeline.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--force",
        ],
        None,
    );
    assert!(
        o.status.success(),
        "{}: {}",
        pipeline.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(out.join("fit.json")).unwrap()).unwrap()
}

/// Parameter `name` of a `fit.json` against its `truth`: the error in % and the 95 %
/// interval, and whether that holds the truth.
pub fn against_truth(f: &serde_json::Value, name: &str, truth: f64) -> (f64, (f64, f64), bool) {
    let e = &f["parameters"][name];
    let est = e["estimate"].as_f64().unwrap();
    let (lo, hi) = (
        e["ci95"][0].as_f64().unwrap(),
        e["ci95"][1].as_f64().unwrap(),
    );
    (
        (est / truth - 1.0) * 100.0,
        (lo, hi),
        (lo..=hi).contains(&truth),
    )
}
