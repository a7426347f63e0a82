//! Vehicle logs in, aligned runs out.
//!
//! Users bring MCAP files, MDF 4 files and CSV exports from their own data loggers; a channel map from
//! the pipeline file says where each canonical signal is and in which unit. [`ingest`]
//! reads a log ([`mcap_read`], [`mdf_read`] or [`csv_read`]), checks and converts every channel
//! ([`raw`]), and aligns them onto one uniform grid ([`align`]). Bad data is refused with
//! an [`IngestError`] that names the file and the channel; nothing is silently repaired
//! beyond what a warning reports.
//!
//! polars is used here and nowhere else in the workspace.

pub mod align;
pub mod config;
pub mod csv_read;
pub mod error;
pub mod mcap_read;
pub mod mdf_read;
pub mod raw;
pub mod synth;
pub mod units;
pub mod utc;

pub use config::{Canonical, ChannelMap, ChannelSpec, IngestOptions};
pub use error::{IngestError, Result};
pub use mcap_read::{Attachment, LogMeta};

use polars::prelude::DataFrame;
use sandvib_model::RunData;
use std::path::Path;

/// The log formats sandvib reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Mcap,
    Csv,
    /// ASAM MDF 4 (`.mf4`, or `.mdf` of version 4.x).
    Mdf,
}

impl Format {
    /// From the file name: `.mcap`, `.csv`, `.mf4` or `.mdf`.
    pub fn of(path: &Path) -> Result<Format> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("mcap") => Ok(Format::Mcap),
            Some("csv") => Ok(Format::Csv),
            Some("mf4") | Some("mdf") => Ok(Format::Mdf),
            other => Err(IngestError::Run {
                file: path.display().to_string(),
                message: format!(
                    "unknown log format {:?}: expected a .mcap, .csv, .mf4 or .mdf file",
                    other.unwrap_or("")
                ),
            }),
        }
    }
}

/// One log, ingested.
#[derive(Debug, Clone)]
pub struct Ingested {
    /// The aligned table (column `t` and one column per mapped signal).
    pub frame: DataFrame,
    /// The same, as plain vectors for identification.
    pub run: RunData,
    pub meta: LogMeta,
    /// The log's wall-clock start (its first sample of a mapped channel), ns since the Unix
    /// epoch, when the format keeps wall-clock time (MCAP log times, MDF 4 start time plus
    /// master time); `None` for CSV exports, which count from zero.
    pub start_ns: Option<i64>,
    /// What was repaired (sorted, duplicates dropped), one sentence each.
    pub warnings: Vec<String>,
}

/// Reads, checks and aligns one log. `map_name` names the channel map in messages.
pub fn ingest(
    run_name: &str,
    path: &Path,
    map_name: &str,
    map: &ChannelMap,
    opts: &IngestOptions,
) -> Result<Ingested> {
    let file = path.display().to_string();
    let format = Format::of(path)?;
    map.validate(map_name, format)?;
    if !path.exists() {
        return Err(IngestError::Io {
            file,
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    let (raw, meta) = match format {
        Format::Mcap => mcap_read::read(path, map)?,
        Format::Csv => (csv_read::read(path, map)?, LogMeta::default()),
        Format::Mdf => (
            mcap_read::guarded_by(
                || mdf_read::read(path, map),
                |message| IngestError::Mdf {
                    file: file.clone(),
                    message: format!("the MDF 4 parser failed on this file ({message})"),
                },
            )?,
            LogMeta::default(),
        ),
    };
    // Run time zero: the earliest sample of any mapped channel.
    let t0_ns = raw
        .values()
        .filter_map(|r| r.time_ns.iter().min().copied())
        .min()
        .unwrap_or(0);
    let mut warnings = Vec::new();
    let mut cleaned = Vec::with_capacity(raw.len());
    for (signal, series) in raw {
        let spec = &map.signals[&signal];
        let log = raw::LogContext {
            file: &file,
            t0_ns,
            opts,
        };
        cleaned.push(raw::clean(log, signal, spec, series, &mut warnings)?);
    }
    let (frame, start) = align::align(&file, &cleaned, opts)?;
    let t = align::column(&frame, "t").expect("align writes t");
    let signals = align::signals(&frame)
        .into_iter()
        .map(|c| {
            (
                c.name().to_string(),
                align::column(&frame, c.name()).expect("listed column"),
            )
        })
        .collect();
    // The samples at their own instants, kept for the prediction-error fit (it must not see
    // interpolated noise); flags are not measurements and stay on the grid only.
    let samples = cleaned
        .into_iter()
        .filter(|c| !c.signal.is_flag())
        .map(|c| {
            let t = c.t.into_iter().map(|ti| ti - start).collect();
            (
                c.signal.name().to_string(),
                sandvib_model::Samples { t, v: c.v },
            )
        })
        .collect();
    let run = RunData {
        name: run_name.to_string(),
        t0_ns: t0_ns + (start * 1e9).round() as i64,
        rate: opts.rate,
        t,
        signals,
        samples,
    };
    check_plausible(&file, &run)?;
    let start_ns = matches!(format, Format::Mcap | Format::Mdf).then_some(t0_ns);
    Ok(Ingested {
        frame,
        run,
        meta,
        start_ns,
        warnings,
    })
}

/// Refuses runs that cannot be what the tool is for: a vehicle that never moves, a motor
/// torque that is constant zero.
fn check_plausible(file: &str, run: &RunData) -> Result<()> {
    let err = |channel: &str, message: String| IngestError::Channel {
        file: file.to_string(),
        channel: channel.to_string(),
        message,
    };
    if let Some(v) = run.signal("vehicle_speed") {
        let vmax = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if vmax < 0.5 {
            return Err(err(
                "vehicle_speed",
                format!("the vehicle never moves (largest speed {vmax:.3} m/s < 0.5 m/s)"),
            ));
        }
    }
    if let Some(tq) = run.signal("motor_torque")
        && tq.iter().all(|x| x.abs() < 1e-9)
    {
        return Err(err(
            "motor_torque",
            "the motor torque is zero throughout the run".into(),
        ));
    }
    Ok(())
}

/// The aligned table as CSV bytes (header `t` and the canonical names, SI units).
pub fn to_csv(frame: &DataFrame) -> Result<Vec<u8>> {
    use polars::prelude::{CsvWriter, SerWriter};
    let mut buf = Vec::new();
    let mut df = frame.clone();
    CsvWriter::new(&mut buf)
        .include_header(true)
        .finish(&mut df)
        .map_err(|e| IngestError::Polars {
            file: "aligned table".into(),
            message: e.to_string(),
        })?;
    Ok(buf)
}
