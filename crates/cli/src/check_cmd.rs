//! `sandvib check --baseline BASELINE.toml DIR`: the CI gate. Reads a run's `fit.json` and
//! `validation.json` as their types, compares them with a committed baseline
//! ([`sandvib_pipeline::check`]), prints the table, writes `DIR/junit.xml` (one test case per
//! check) and fails when any check fails. `--write-baseline` writes a baseline from a run,
//! with default tolerances, to start from.

use crate::files::write_atomic;
use anyhow::{Context, Result, bail};
use sandvib_pipeline::check::{Baseline, Reached, baseline_from, compare, junit, reached, table};
use sandvib_pipeline::days::read_reports;
use sandvib_pipeline::inputs::read_text;
use std::path::Path;

/// What the run in `dir` reached.
pub fn reached_in(dir: &Path) -> Result<Reached> {
    let (fit, validation) = read_reports(dir)?;
    Ok(reached(&fit, &validation))
}

/// Reads a baseline file.
pub fn load_baseline(path: &Path) -> Result<Baseline> {
    toml::from_str(&read_text(path)?)
        .with_context(|| format!("{}: invalid baseline file", path.display()))
}

/// Runs the gate; returns whether every check passed.
pub fn run(baseline_path: &Path, dir: &Path) -> Result<bool> {
    let baseline = load_baseline(baseline_path)?;
    let outcomes = compare(&baseline, &reached_in(dir)?);
    if outcomes.is_empty() {
        bail!("{}: the baseline has no checks", baseline_path.display());
    }
    println!("{}", table(&outcomes));
    write_atomic(&dir.join("junit.xml"), junit(&outcomes).as_bytes())?;
    eprintln!("wrote {}", dir.join("junit.xml").display());
    Ok(outcomes.iter().all(|o| o.passed))
}

/// Writes a baseline from the run in `dir` ([`baseline_from`]).
pub fn write_baseline(dir: &Path, path: &Path) -> Result<()> {
    let b = baseline_from(&reached_in(dir)?);
    let text = format!(
        "# sandvib baseline, written by `sandvib check --write-baseline` from {}.\n# Parameters: relative tolerance; fit percents and reductions: not worse than value − margin.\n{}",
        dir.display(),
        toml::to_string(&b)?
    );
    write_atomic(path, text.as_bytes())?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
