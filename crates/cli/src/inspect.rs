//! `sandvib inspect`: what a log holds, printed as a table or as JSON.

use anyhow::Result;
use sandvib_ingest::csv_read::ColumnInfo;
use sandvib_ingest::mcap_read::TopicInfo;
use sandvib_ingest::mdf_read::GroupInfo;
use sandvib_ingest::{ChannelMap, Format, mcap_read};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The document `inspect --json` prints: the file, its `format` (`mcap`, `mdf4` or `csv`),
/// and what that format holds.
#[derive(Debug, Serialize)]
struct Report<'a> {
    file: String,
    #[serde(flatten)]
    content: Content<'a>,
}

#[derive(Debug, Serialize)]
#[serde(tag = "format", rename_all = "lowercase")]
enum Content<'a> {
    Mcap {
        topics: &'a [TopicInfo],
        /// MCAP metadata records by name.
        metadata: &'a BTreeMap<String, BTreeMap<String, String>>,
        attachments: Vec<AttachmentInfo<'a>>,
    },
    #[serde(rename = "mdf4")]
    Mdf {
        version: &'a str,
        /// The recording's start, ISO 8601 UTC.
        start_utc: String,
        groups: &'a [GroupInfo],
    },
    Csv {
        rows: usize,
        columns: &'a [ColumnInfo],
    },
}

/// An MCAP attachment without its bytes.
#[derive(Debug, Serialize)]
struct AttachmentInfo<'a> {
    name: &'a str,
    media_type: &'a str,
    bytes: usize,
}

fn print_json(log: &Path, content: Content<'_>) -> Result<()> {
    let report = Report {
        file: log.display().to_string(),
        content,
    };
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

/// What every run of a pipeline holds after ingest's checks: masks, gaps, sorted and
/// duplicate samples, per run and channel (`sandvib inspect PIPELINE.toml`).
fn inspect_pipeline(pipeline: &Path, json_out: bool) -> Result<()> {
    let file = sandvib_pipeline::config::PipelineFile::load(pipeline)?;
    let obs = crate::commands::terminal();
    let quality = sandvib_pipeline::run::data_quality(&file, &obs)?;
    if json_out {
        println!("{}", serde_json::to_string_pretty(&quality)?);
        return Ok(());
    }
    print!(
        "{}",
        sandvib_pipeline::data_quality::text(pipeline, &quality)
    );
    Ok(())
}

/// Lists what a log holds, like `mcap info`; for a pipeline file, what ingest's checks
/// found in each of its runs.
pub fn inspect(log: &Path, json_out: bool, separator: &str, decimal_comma: bool) -> Result<()> {
    if log.extension().is_some_and(|e| e == "toml") {
        return inspect_pipeline(log, json_out);
    }
    match Format::of(log)? {
        Format::Mcap => {
            let (topics, meta) = mcap_read::inspect(log)?;
            if json_out {
                let attachments = meta
                    .attachments
                    .iter()
                    .map(|a| AttachmentInfo {
                        name: &a.name,
                        media_type: &a.media_type,
                        bytes: a.data.len(),
                    })
                    .collect();
                print_json(
                    log,
                    Content::Mcap {
                        topics: &topics,
                        metadata: &meta.metadata,
                        attachments,
                    },
                )?;
            } else {
                crate::terminal::out(&mcap_read::inspect_text(log, &topics, &meta))?;
            }
        }
        Format::Mdf => {
            let info = sandvib_ingest::mdf_read::inspect(log)?;
            if json_out {
                print_json(
                    log,
                    Content::Mdf {
                        version: &info.version,
                        start_utc: sandvib_ingest::utc::format(info.start_ns),
                        groups: &info.groups,
                    },
                )?;
            } else {
                crate::terminal::out(&sandvib_ingest::mdf_read::inspect_text(log, &info))?;
            }
        }
        Format::Csv => {
            let mut map = ChannelMap {
                csv: Default::default(),
                signals: BTreeMap::new(),
            };
            map.csv.separator = separator.to_string();
            map.csv.decimal_comma = decimal_comma;
            let (cols, rows) = sandvib_ingest::csv_read::inspect(log, &map)?;
            if json_out {
                print_json(
                    log,
                    Content::Csv {
                        rows,
                        columns: &cols,
                    },
                )?;
            } else {
                println!(
                    "{}: CSV, {rows} row(s), {} column(s)",
                    log.display(),
                    cols.len()
                );
                println!("  {:<28} {:<8} {:>9}", "column", "type", "samples");
                for c in &cols {
                    println!("  {:<28} {:<8} {:>9}", c.column, c.dtype, c.samples);
                }
            }
        }
    }
    Ok(())
}
