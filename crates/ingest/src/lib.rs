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
pub mod generate;
pub mod mcap_read;
pub mod mdf_read;
pub mod quality;
pub mod raw;
pub mod units;
pub mod utc;

pub use config::{Canonical, ChannelMap, ChannelSpec, DelaySetting, IngestOptions};
pub use error::{IngestError, Result};
pub use mcap_read::{Attachment, LogMeta, Recovered};
pub use quality::ChannelQuality;

use polars::prelude::DataFrame;
use sandvib_model::{RunData, Warning, WarningCode};
use std::collections::BTreeMap;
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
    pub warnings: Vec<sandvib_model::Warning>,
    /// Per mapped channel: samples read and used, sorted, duplicates, gaps and masks (times
    /// on the run's grid clock, as `run.masks`).
    pub quality: Vec<ChannelQuality>,
}

/// Reads, checks and aligns one log. `map_name` names the channel map in messages.
pub fn ingest(
    run_name: &str,
    path: &Path,
    map_name: &str,
    map: &ChannelMap,
    opts: &IngestOptions,
) -> Result<Ingested> {
    ingest_files(run_name, &[path], map_name, map, opts)
}

/// Reads one run's logs, one file or several that a logger split it into (rollover), in
/// time order: their samples are joined per channel, overlaps of identical samples dropped
/// as duplicates, a sample that another file has with a different value refused, and the
/// joint checked for gaps like any other stretch of the channel. Several files need a
/// format with wall-clock time (MCAP, MDF 4), all of one format.
pub fn ingest_files(
    run_name: &str,
    paths: &[&Path],
    map_name: &str,
    map: &ChannelMap,
    opts: &IngestOptions,
) -> Result<Ingested> {
    let Some(first) = paths.first() else {
        return Err(IngestError::Run {
            file: run_name.to_string(),
            message: "no log file given".into(),
        });
    };
    let file = paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(" + ");
    let format = Format::of(first)?;
    map.validate(map_name, format)?;
    let (raw, meta, mut warnings) = read_all(run_name, paths, format, map, opts)?;
    // Run time zero: the earliest sample of any mapped channel.
    let t0_ns = raw
        .values()
        .filter_map(|r| r.time_ns.iter().min().copied())
        .min()
        .unwrap_or(0);
    if !(opts.min_valid > 0.0 && opts.min_valid <= 1.0) {
        return Err(IngestError::Run {
            file,
            message: format!("min_valid = {} must be in (0, 1]", opts.min_valid),
        });
    }
    let mut cleaned = Vec::with_capacity(raw.len());
    let mut quality = Vec::with_capacity(raw.len());
    for (signal, series) in raw {
        let spec = &map.signals[&signal];
        let log = raw::LogContext {
            file: &file,
            t0_ns,
            opts,
        };
        let c = raw::clean(log, signal, spec, series, &mut warnings)?;
        cleaned.push(c.series);
        quality.push(c.quality);
    }
    let (frame, start) = align::align(&file, &cleaned, opts)?;
    // Masks and gaps onto the grid's clock.
    for q in &mut quality {
        q.shift(start);
    }
    let masks = quality.iter().flat_map(|q| q.masks.clone()).collect();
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
    let sources = sources(map, format);
    let run = RunData {
        name: run_name.to_string(),
        t0_ns: t0_ns + (start * 1e9).round() as i64,
        rate: opts.rate,
        t,
        signals,
        samples,
        masks,
        sources,
    };
    check_plausible(&file, &run)?;
    let start_ns = matches!(format, Format::Mcap | Format::Mdf).then_some(t0_ns);
    Ok(Ingested {
        frame,
        run,
        meta,
        start_ns,
        warnings,
        quality,
    })
}

/// Each channel's clock source: its MCAP topic or MDF 4 group (a CSV has one clock).
fn sources(map: &ChannelMap, format: Format) -> BTreeMap<String, String> {
    map.signals
        .iter()
        .map(|(c, spec)| {
            let source = match format {
                Format::Mcap => spec.topic.clone().unwrap_or_default(),
                Format::Mdf => spec.group.clone().unwrap_or_else(|| "file".into()),
                Format::Csv => "file".into(),
            };
            (c.name().to_string(), source)
        })
        .collect()
}

/// Every file of a run read and joined in time order: the mapped series, the metadata and
/// what was recovered (a cut file), and that the run was joined.
type Joined = (BTreeMap<Canonical, raw::RawSeries>, LogMeta, Vec<Warning>);

fn read_all(
    run_name: &str,
    paths: &[&Path],
    format: Format,
    map: &ChannelMap,
    opts: &IngestOptions,
) -> Result<Joined> {
    let mut raw: BTreeMap<Canonical, raw::RawSeries> = BTreeMap::new();
    let mut meta = LogMeta::default();
    let mut warnings = Vec::new();
    for path in paths {
        let this = Format::of(path)?;
        if this != format || (paths.len() > 1 && format == Format::Csv) {
            return Err(IngestError::Run {
                file: path.display().to_string(),
                message: format!(
                    "a run of several files needs them all MCAP or all MDF 4 (files with wall-clock time); this one is {this:?} and the first {format:?}"
                ),
            });
        }
        let (r, m) = read_one(path, format, map)?;
        if let Some(rec) = m.recovered {
            warnings.push(cut_file(run_name, path, &r, rec));
        }
        for (c, series) in r {
            let e = raw.entry(c).or_default();
            if let (Some(prev_end), Some(start)) =
                (e.time_ns.iter().max(), series.time_ns.iter().min())
                && *start < *prev_end - (opts.max_reorder * 1e9) as i64
            {
                return Err(IngestError::Channel {
                    file: path.display().to_string(),
                    channel: c.name().to_string(),
                    message: format!(
                        "starts {:.3} s before the previous file of the run ends: the files overlap, or are not given in time order",
                        (*prev_end - *start) as f64 * 1e-9
                    ),
                });
            }
            e.time_ns.extend(series.time_ns);
            e.values.extend(series.values);
        }
        meta.metadata.extend(m.metadata);
        meta.attachments.extend(m.attachments);
        meta.recovered = meta.recovered.or(m.recovered);
    }
    if paths.len() > 1 {
        warnings.push(
            Warning::new(
                WarningCode::JoinedFiles,
                format!(
                    "run `{run_name}`: joined from {} files in time order",
                    paths.len()
                ),
            )
            .run(run_name),
        );
    }
    Ok((raw, meta, warnings))
}

/// The warning for a file cut short: how much of it was recovered.
fn cut_file(
    run_name: &str,
    path: &Path,
    r: &BTreeMap<Canonical, raw::RawSeries>,
    rec: Recovered,
) -> Warning {
    let last = r
        .values()
        .filter_map(|s| s.time_ns.iter().max().copied())
        .max();
    let first_t = r
        .values()
        .filter_map(|s| s.time_ns.iter().min().copied())
        .min();
    let kept = match (first_t, last) {
        (Some(a), Some(b)) => format!("{:.2} s of messages", (b - a) as f64 * 1e-9),
        _ => "no message".into(),
    };
    Warning::new(
        WarningCode::CutFile,
        format!(
            "{}: the file is cut short (power loss, or the logger still writing): {kept} recovered from the complete records, {} of its {} bytes ({:.0} %); the rest is lost",
            path.display(),
            rec.kept_bytes,
            rec.file_bytes,
            100.0 * rec.kept_bytes as f64 / rec.file_bytes as f64
        ),
    )
    .run(run_name)
}

/// One file's mapped series and what it says about itself.
fn read_one(
    path: &Path,
    format: Format,
    map: &ChannelMap,
) -> Result<(BTreeMap<Canonical, raw::RawSeries>, LogMeta)> {
    let file = path.display().to_string();
    if !path.exists() {
        return Err(IngestError::Io {
            file,
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    Ok(match format {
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
