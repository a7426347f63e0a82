//! `sandvib inspect`, `sandvib ingest` and `sandvib synth`: logs in and out.

use crate::files::{load_params, load_scenario, read_text, relative_to, write_atomic};
use crate::run::{ingest_runs, load, prepare_out_dir};
use anyhow::{Context, Result};
use sandvib_ingest::synth::{LogFormat, Plan, Recording};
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

/// Writes one aligned CSV per run and `ingest.json` with what was read.
pub fn ingest(pipeline: &Path, out: &Path, force: bool) -> Result<()> {
    let p = load(pipeline)?;
    prepare_out_dir(out, force)?;
    eprintln!("ingesting {} run(s)", p.runs.len());
    let runs = ingest_runs(pipeline, &p)?;
    let mut summary = Vec::new();
    for (name, ing) in &runs {
        let file = format!("{name}.csv");
        write_atomic(&out.join(&file), &sandvib_ingest::to_csv(&ing.frame)?)?;
        summary.push(json!({
            "run": name, "file": file, "t0_ns": ing.run.t0_ns, "rate_hz": ing.run.rate,
            "samples": ing.run.t.len(), "duration_s": ing.run.duration(),
            "signals": ing.run.signals.keys().collect::<Vec<_>>(),
            "metadata": ing.meta.metadata,
            "attachments": ing.meta.attachments.iter().map(|a| &a.name).collect::<Vec<_>>(),
            "warnings": ing.warnings,
        }));
    }
    write_atomic(
        &out.join("ingest.json"),
        serde_json::to_string_pretty(&json!({"runs": summary}))?.as_bytes(),
    )?;
    eprintln!("wrote {} aligned run(s) to {}", runs.len(), out.display());
    Ok(())
}

/// Simulates every run of a plan and writes its logs and truth.
pub fn synth(plan_path: &Path, out: &Path, force: bool, truth_csv: bool) -> Result<()> {
    let plan: Plan = toml::from_str(&read_text(plan_path)?)
        .with_context(|| format!("{}: invalid synth plan", plan_path.display()))?;
    prepare_out_dir(out, force)?;
    for (i, r) in plan.runs.iter().enumerate() {
        let p = load_params(
            &relative_to(plan_path, &r.vehicle),
            &relative_to(plan_path, &r.sand),
        )?;
        let sc_path = relative_to(plan_path, &r.scenario);
        let sc = load_scenario(&sc_path)?;
        let cal_path = r.calibration.as_ref().map(|c| relative_to(plan_path, c));
        let cal = cal_path
            .as_deref()
            .map(crate::calib_cmd::load_calibration)
            .transpose()?;
        let (truth, torque_request) =
            crate::simulate::simulate_with(&p, &sc, &sc_path, cal.as_ref())?;
        let mut metadata = BTreeMap::from([
            ("run".to_string(), r.name.clone()),
            ("vehicle".to_string(), r.vehicle.clone()),
            ("sand".to_string(), r.sand.clone()),
            ("scenario".to_string(), r.scenario.clone()),
            ("seed".to_string(), r.seed.to_string()),
            (
                "generator".to_string(),
                format!("sandvib {}", env!("CARGO_PKG_VERSION")),
            ),
            (
                "vib_control".to_string(),
                if cal.is_some() { "on" } else { "off" }.to_string(),
            ),
        ]);
        let mut attachments = Vec::new();
        if let (Some(path), Some(c)) = (&r.calibration, &cal) {
            metadata.insert("calibration".to_string(), path.clone());
            attachments.push((
                "calibration.dcm".to_string(),
                "text/x-dcm".to_string(),
                sandvib_calib::to_dcm(c).into_bytes(),
            ));
        }
        let start_ns = match &r.start {
            None => sandvib_ingest::synth::BASE_NS,
            Some(s) => sandvib_ingest::utc::parse(s).map_err(|e| {
                anyhow::anyhow!("{}: run `{}`: start: {e}", plan_path.display(), r.name)
            })?,
        };
        let rec = Recording {
            truth: &truth,
            torque_request: &torque_request,
            vib_control: cal.is_some(),
            tire_radius: p.vehicle.tire_radius,
            seed: r.seed,
            metadata,
            attachments,
            start_ns,
        };
        let mut mcap_written = 0;
        for f in &r.formats {
            let (file, bytes) = match f {
                LogFormat::Csv => (
                    format!("{}.csv", r.name),
                    sandvib_ingest::synth::to_csv(&rec),
                ),
                LogFormat::McapProtobuf | LogFormat::McapJson => {
                    let stem = if mcap_written == 0 {
                        r.name.clone()
                    } else {
                        format!("{}.json", r.name)
                    };
                    mcap_written += 1;
                    (
                        format!("{stem}.mcap"),
                        sandvib_ingest::synth::to_mcap(&rec, *f == LogFormat::McapProtobuf)?,
                    )
                }
            };
            write_atomic(&out.join(&file), &bytes)?;
            eprintln!(
                "  ({}/{}) {}: {} bytes",
                i + 1,
                plan.runs.len(),
                file,
                bytes.len()
            );
        }
        if truth_csv {
            write_atomic(
                &out.join(format!("{}.truth.csv", r.name)),
                &sandvib_ingest::synth::truth_csv(&rec),
            )?;
        }
    }
    Ok(())
}
