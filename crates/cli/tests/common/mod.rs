//! What the binary's integration tests (`cli.rs`, `pipeline.rs`) share: the repository
//! root, the binary, and a scratch directory per test.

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
#[allow(dead_code)]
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
