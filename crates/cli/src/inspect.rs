//! `sandvib inspect`: what a log holds, printed as a table or as JSON.

use anyhow::Result;
use sandvib_ingest::{ChannelMap, Format, mcap_read};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;

/// Lists what a log holds, like `mcap info`.
pub fn inspect(log: &Path, json_out: bool, separator: &str, decimal_comma: bool) -> Result<()> {
    match Format::of(log)? {
        Format::Mcap => {
            let (topics, meta) = mcap_read::inspect(log)?;
            if json_out {
                let v = json!({
                    "file": log.display().to_string(),
                    "format": "mcap",
                    "topics": topics,
                    "metadata": meta.metadata,
                    "attachments": meta.attachments.iter().map(|a| json!({"name": a.name, "media_type": a.media_type, "bytes": a.data.len()})).collect::<Vec<_>>(),
                });
                println!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                println!("{}: MCAP, {} channel(s)", log.display(), topics.len());
                println!(
                    "  {:<24} {:<28} {:<9} {:>9} {:>9} {:>9}",
                    "topic", "schema", "encoding", "messages", "span [s]", "rate [Hz]"
                );
                for t in &topics {
                    println!(
                        "  {:<24} {:<28} {:<9} {:>9} {:>9.3} {:>9.1}",
                        t.topic,
                        t.schema,
                        t.message_encoding,
                        t.messages,
                        t.end_s - t.start_s,
                        t.rate_hz
                    );
                }
                for (name, m) in &meta.metadata {
                    println!("  metadata `{name}`: {m:?}");
                }
                for a in &meta.attachments {
                    println!(
                        "  attachment `{}` ({}, {} bytes)",
                        a.name,
                        a.media_type,
                        a.data.len()
                    );
                }
            }
        }
        Format::Mdf => {
            let info = sandvib_ingest::mdf_read::inspect(log)?;
            if json_out {
                let v = json!({
                    "file": log.display().to_string(),
                    "format": "mdf4",
                    "version": info.version,
                    "start_utc": sandvib_ingest::utc::format(info.start_ns),
                    "groups": info.groups,
                });
                println!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                println!(
                    "{}: MDF {}, started {}, {} channel group(s)",
                    log.display(),
                    info.version,
                    sandvib_ingest::utc::format(info.start_ns),
                    info.groups.len()
                );
                for g in &info.groups {
                    println!(
                        "  group {} `{}`{}: {} samples",
                        g.index,
                        g.acquisition_name,
                        g.source
                            .as_ref()
                            .map_or(String::new(), |s| format!(" (source `{s}`)")),
                        g.samples
                    );
                    println!(
                        "    {:<24} {:<10} {:>9} {:>9} {:>9}",
                        "channel", "unit", "samples", "span [s]", "rate [Hz]"
                    );
                    for c in &g.channels {
                        println!(
                            "    {:<24} {:<10} {:>9} {:>9} {:>9}{}",
                            c.name,
                            c.unit,
                            c.samples,
                            c.span_s
                                .map_or("-".into(), |(a, b)| format!("{:.3}", b - a)),
                            c.rate_hz.map_or("-".into(), |r| format!("{r:.1}")),
                            if c.master { "  (master)" } else { "" }
                        );
                    }
                }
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
                println!(
                    "{}",
                    serde_json::to_string_pretty(
                        &json!({"file": log.display().to_string(), "format": "csv", "rows": rows, "columns": cols})
                    )?
                );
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
