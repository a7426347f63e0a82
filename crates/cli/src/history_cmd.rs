//! `sandvib history DIR…`: several `run` output directories (one per test day) compared over
//! time. Reads each directory's `summary.json` (when its logs were recorded), `fit.json`
//! (estimates and intervals), `calibration.json` (f_p1) and `validation.json` (fit percents,
//! reductions); writes `history.json`, `history.html` and `plots/history-*.png|svg` into
//! `--out`. The ordering and the marks are `sandvib_report::history`'s.

use crate::check_cmd::load_baseline;
use crate::files::{prepare_out_dir, write_atomic};
use anyhow::{Context, Result, bail};
use sandvib_pipeline::days::{bands, day};
use sandvib_report::history::{self, History};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Reads the days, orders and marks them, and writes the history into `out`.
pub fn run(dirs: &[PathBuf], baseline: Option<&Path>, out: &Path, force: bool) -> Result<History> {
    if dirs.len() < 2 {
        bail!(
            "history compares test days: give at least two `run` output directories, not {}",
            dirs.len()
        );
    }
    let mut days = Vec::with_capacity(dirs.len());
    for (i, d) in dirs.iter().enumerate() {
        days.push(day(d).with_context(|| format!("test day {} ({})", i + 1, d.display()))?);
        eprintln!("  ({}/{}) {}", i + 1, dirs.len(), d.display());
    }
    let bands = match baseline {
        None => BTreeMap::new(),
        Some(b) => bands(&load_baseline(b)?),
    };
    let h = history::build(days, bands);
    if h.ordered_by != "logs start time" {
        eprintln!(
            "  warning: a day has no logs start time in its summary.json (CSV logs only); the days stay in the order given"
        );
    }
    prepare_out_dir(out, force)?;
    write_atomic(
        &out.join("history.json"),
        (serde_json::to_string_pretty(&h)? + "\n").as_bytes(),
    )?;
    let figures = history::figures(&h);
    let (plots, rendered) = sandvib_pipeline::stage::report::render_plots(&figures)?;
    let mut sink = crate::files::DirSink::new(out);
    for a in plots {
        sandvib_pipeline::run::Sink::put(&mut sink, a)?;
    }
    let pairs: Vec<_> = figures
        .iter()
        .zip(&rendered)
        .map(|(f, p)| (f, p.as_slice()))
        .collect();
    let page = sandvib_report::html_page(
        "sandvib history",
        &format!(
            "{} test days, sandvib {}{}.",
            h.days.len(),
            env!("CARGO_PKG_VERSION"),
            baseline.map_or(String::new(), |b| format!(", baseline {}", b.display()))
        ),
        &history::sections(&h),
        &pairs,
    );
    write_atomic(&out.join("history.html"), page.as_bytes())?;
    for d in &h.days {
        if !d.shifted.is_empty() {
            println!(
                "{}: interval does not overlap the day before: {}",
                d.logs_start_utc.as_deref().unwrap_or(&d.dir),
                d.shifted.join(", ")
            );
        }
    }
    eprintln!(
        "wrote {} and {}",
        out.join("history.json").display(),
        out.join("history.html").display()
    );
    Ok(h)
}
