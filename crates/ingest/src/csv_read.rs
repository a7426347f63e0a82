//! CSV exports of measurement tools, read with polars.
//!
//! A header row names the columns; the separator is `,`, `;` or a tab; numbers may use a
//! decimal comma. In a union-of-timestamps export each row is one timestamp of any channel
//! and a channel's cells are empty between its own samples: empty cells are not samples.

use crate::config::{Canonical, ChannelMap};
use crate::error::{IngestError, Result};
use crate::raw::RawSeries;
use crate::units;
use polars::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

fn polars_err(file: &str, e: PolarsError) -> IngestError {
    IngestError::Csv {
        file: file.to_string(),
        message: e.to_string(),
    }
}

/// Reads the whole CSV into a data frame (strings where a column is not numeric).
pub fn frame(path: &Path, map: &ChannelMap) -> Result<DataFrame> {
    let file = path.display().to_string();
    if !path.exists() {
        return Err(IngestError::Io {
            file,
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    let sep = map
        .csv
        .separator
        .as_bytes()
        .first()
        .copied()
        .unwrap_or(b',');
    let bytes = std::fs::read(path).map_err(|source| IngestError::Io {
        file: file.clone(),
        source,
    })?;
    // A CSV that is not UTF-8 (a German-locale export in Windows-1252: `°C`, `µs` in its
    // header) or that has a byte-order mark is read as its text says, as UTF-8 for polars.
    let decoded = sandvib_model::text::decode(&bytes);
    let bytes = if decoded.encoding == "UTF-8" && !decoded.bom {
        bytes
    } else {
        decoded.text.into_bytes()
    };
    check_ragged(&file, &bytes, sep)?;
    CsvReadOptions::default()
        .with_has_header(true)
        .with_infer_schema_length(None)
        .map_parse_options(|p| {
            p.with_separator(sep)
                .with_decimal_comma(map.csv.decimal_comma)
        })
        .into_reader_with_file_handle(std::io::Cursor::new(bytes))
        .finish()
        .map_err(|e| polars_err(&file, e))
}

/// Refuses a row with another number of fields than the header. polars would fill a short
/// row with nulls, which ingest would then take for missing samples: a row cut short is a
/// broken or hand-edited file, not a union-of-timestamps export (whose empty cells are still
/// separated).
fn check_ragged(file: &str, bytes: &[u8], sep: u8) -> Result<()> {
    let fields = |line: &[u8]| {
        let mut quoted = false;
        1 + line
            .iter()
            .filter(|&&b| {
                if b == b'"' {
                    quoted = !quoted;
                }
                b == sep && !quoted
            })
            .count()
    };
    let mut lines = bytes
        .split(|&b| b == b'\n')
        .map(|l| l.strip_suffix(b"\r").unwrap_or(l));
    let Some(header) = lines.next() else {
        return Ok(());
    };
    let want = fields(header);
    for (i, line) in lines.enumerate() {
        if line.is_empty() {
            continue;
        }
        let got = fields(line);
        if got != want {
            return Err(IngestError::Csv {
                file: file.to_string(),
                message: format!(
                    "line {} has {got} fields, the header has {want}: a ragged row (is the file cut short or hand-edited, or is the separator {:?} wrong?)",
                    i + 2,
                    sep as char
                ),
            });
        }
    }
    Ok(())
}

/// One column as f64 with nulls for empty cells; a cell that is not a number is an error
/// naming its row.
fn numeric(
    file: &str,
    df: &DataFrame,
    name: &str,
    channel: &str,
    map: &ChannelMap,
) -> Result<Vec<Option<f64>>> {
    let col = df.column(name).map_err(|_| IngestError::Channel {
        file: file.to_string(),
        channel: channel.to_string(),
        message: format!(
            "no column `{name}` (columns: {})",
            df.get_column_names()
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })?;
    if let Ok(strings) = col.str() {
        // Inference left text: find the first cell that is not a number, for the message.
        for (row, cell) in strings.iter().enumerate() {
            if let Some(cell) = cell {
                let normalized = if map.csv.decimal_comma {
                    cell.replace(',', ".")
                } else {
                    cell.to_string()
                };
                if normalized.trim().parse::<f64>().is_err() {
                    let hint = if !map.csv.decimal_comma && cell.contains(',') {
                        " (decimal commas? set decimal_comma = true in the map's [csv] table)"
                    } else {
                        ""
                    };
                    return Err(IngestError::Channel {
                        file: file.to_string(),
                        channel: channel.to_string(),
                        message: format!(
                            "column `{name}` row {}: {cell:?} is not a number{hint}",
                            row + 2
                        ),
                    });
                }
            }
        }
    }
    let cast = col
        .cast(&DataType::Float64)
        .map_err(|e| polars_err(file, e))?;
    Ok(cast
        .f64()
        .map_err(|e| polars_err(file, e))?
        .iter()
        .collect())
}

/// Reads the mapped signals of a CSV log.
pub fn read(path: &Path, map: &ChannelMap) -> Result<BTreeMap<Canonical, RawSeries>> {
    let file = path.display().to_string();
    let df = frame(path, map)?;
    let tf = units::time_factor(&map.csv.time_unit).map_err(|message| IngestError::Csv {
        file: file.clone(),
        message,
    })?;
    let time = numeric(&file, &df, &map.csv.time_column, "time", map)?;
    let mut out = BTreeMap::new();
    for (signal, spec) in &map.signals {
        let cols: Vec<Vec<Option<f64>>> = spec
            .csv_columns()
            .iter()
            .map(|c| numeric(&file, &df, c, signal.name(), map))
            .collect::<Result<_>>()?;
        let mut series = RawSeries::default();
        for (row, t) in time.iter().enumerate() {
            // A row is a sample of this signal when every one of its columns has a cell.
            let cells: Option<Vec<f64>> = cols.iter().map(|c| c[row]).collect();
            let (Some(t), Some(cells)) = (t, cells) else {
                continue;
            };
            series.time_ns.push((t * tf * 1e9).round() as i64);
            series
                .values
                .push(cells.iter().sum::<f64>() / cells.len() as f64);
        }
        out.insert(*signal, series);
    }
    Ok(out)
}

/// A column of a CSV file as `inspect` lists it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ColumnInfo {
    pub column: String,
    pub dtype: String,
    pub samples: usize,
}

/// Lists the columns of a CSV file with their type and number of non-empty cells.
pub fn inspect(path: &Path, map: &ChannelMap) -> Result<(Vec<ColumnInfo>, usize)> {
    let df = frame(path, map)?;
    let cols = df
        .columns()
        .iter()
        .map(|c| ColumnInfo {
            column: c.name().to_string(),
            dtype: c.dtype().to_string(),
            samples: c.len() - c.null_count(),
        })
        .collect();
    Ok((cols, df.height()))
}
