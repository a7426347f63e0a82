//! A reader for DCM files (`KONSERVIERUNG_FORMAT 2.0`) as calibration tools write them.
//!
//! Accepted: comment lines starting with `*` (or `!`), blank lines, several values per
//! `WERT` line and a block's values split over several `WERT` lines, attribute lines this
//! tool does not use (`FUNKTION`, `DISPLAYNAME`, `VAR`, …). Refused with the line number:
//! a block whose declared length disagrees with its values, a value that is not a number,
//! a missing `END`, a keyword outside a block, an entry kind this reader does not know.

use crate::{CalibError, Provenance, Result};

/// The entry kinds sandvib writes and reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntryKind {
    /// A scalar.
    Festwert,
    /// A one-dimensional array `FESTWERTEBLOCK name n`.
    Festwerteblock,
}

/// One entry of a DCM file.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    pub kind: EntryKind,
    pub name: String,
    pub values: Vec<f64>,
    pub unit: Option<String>,
    pub long_name: Option<String>,
    /// The line of the entry's keyword (1-based).
    pub line: usize,
}

/// A parsed DCM file: its entries in file order and its comment lines.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dcm {
    pub entries: Vec<Entry>,
    pub comments: Vec<String>,
}

impl Dcm {
    pub fn get(&self, name: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.name == name)
    }

    /// Provenance from the header comments that [`crate::to_dcm`] writes.
    pub fn provenance(&self) -> Provenance {
        let mut p = Provenance::default();
        for c in &self.comments {
            let c = c.trim();
            if let Some(v) = c.strip_prefix("tool: ") {
                p.tool = v.to_string();
            } else if let Some(v) = c.strip_prefix("source: ") {
                p.source = v.to_string();
            } else if let Some(v) = c.strip_prefix("log: ") {
                if let Some((name, hash)) = v.rsplit_once(" sha256=") {
                    p.logs.insert(name.to_string(), hash.to_string());
                }
            } else if let Some(v) = c.strip_prefix("label: ") {
                if let Some((name, ecu)) = v.split_once(" = ") {
                    p.labels
                        .insert(name.trim().to_string(), ecu.trim().to_string());
                }
            } else if let Some(v) = c.strip_prefix("fit: ")
                && let Some((name, x)) = v.split_once(" = ")
                && let Ok(x) = x.trim().parse()
            {
                p.fit_quality.insert(name.to_string(), x);
            }
        }
        p
    }
}

/// Attribute keywords of DCM entries that carry nothing this tool uses.
const IGNORED: [&str; 6] = [
    "FUNKTION",
    "DISPLAYNAME",
    "VAR",
    "EINHEIT_X",
    "EINHEIT_Y",
    "TEXT",
];

fn unquote(s: &str) -> String {
    s.trim().trim_matches('"').to_string()
}

/// Parses DCM text. `origin` names the file in errors.
pub fn parse_dcm(text: &str, origin: &str) -> Result<Dcm> {
    let err = |line: usize, message: String| CalibError::Syntax {
        origin: origin.to_string(),
        line,
        message,
    };
    let mut dcm = Dcm::default();
    let mut open: Option<(Entry, Option<usize>)> = None;
    let mut saw_format = false;
    for (i, raw) in text.lines().enumerate() {
        let n = i + 1;
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(c) = line.strip_prefix('*').or_else(|| line.strip_prefix('!')) {
            dcm.comments.push(c.to_string());
            continue;
        }
        let (kw, rest) = line
            .split_once(char::is_whitespace)
            .map_or((line, ""), |(k, r)| (k, r.trim()));
        match (&mut open, kw) {
            (None, "KONSERVIERUNG_FORMAT") => {
                if rest != "2.0" {
                    return Err(err(
                        n,
                        format!("KONSERVIERUNG_FORMAT {rest}: only 2.0 is read"),
                    ));
                }
                saw_format = true;
            }
            (None, "FESTWERT") => {
                if rest.is_empty() {
                    return Err(err(n, "FESTWERT without a name".into()));
                }
                open = Some((
                    Entry {
                        kind: EntryKind::Festwert,
                        name: rest.to_string(),
                        values: vec![],
                        unit: None,
                        long_name: None,
                        line: n,
                    },
                    Some(1),
                ));
            }
            (None, "FESTWERTEBLOCK") => {
                let mut parts = rest.split_whitespace();
                let name = parts
                    .next()
                    .ok_or_else(|| err(n, "FESTWERTEBLOCK without a name".into()))?;
                let len = parts
                    .next()
                    .ok_or_else(|| err(n, format!("FESTWERTEBLOCK {name} without a length")))?;
                let len: usize = len.parse().map_err(|_| {
                    err(
                        n,
                        format!("FESTWERTEBLOCK {name}: length {len:?} is not a number"),
                    )
                })?;
                if parts.next().is_some() {
                    return Err(err(
                        n,
                        format!(
                            "FESTWERTEBLOCK {name}: only one-dimensional blocks (`name n`) are read"
                        ),
                    ));
                }
                open = Some((
                    Entry {
                        kind: EntryKind::Festwerteblock,
                        name: name.to_string(),
                        values: vec![],
                        unit: None,
                        long_name: None,
                        line: n,
                    },
                    Some(len),
                ));
            }
            (None, other) => {
                return Err(err(
                    n,
                    format!("`{other}` outside an entry (known entries: FESTWERT, FESTWERTEBLOCK)"),
                ));
            }
            (Some((e, _)), "LANGNAME") => e.long_name = Some(unquote(rest)),
            (Some((e, _)), "EINHEIT_W") => e.unit = Some(unquote(rest)),
            (Some((e, _)), "WERT") => {
                for tok in rest.split_whitespace() {
                    let v: f64 = tok
                        .parse()
                        .map_err(|_| err(n, format!("{}: WERT {tok:?} is not a number", e.name)))?;
                    if !v.is_finite() {
                        return Err(err(n, format!("{}: WERT {tok} is not finite", e.name)));
                    }
                    e.values.push(v);
                }
            }
            (Some(_), "END") => {
                let (e, expected) = open.take().expect("matched Some");
                if let Some(len) = expected
                    && e.values.len() != len
                {
                    let what = if e.kind == EntryKind::Festwert {
                        "FESTWERT".to_string()
                    } else {
                        format!("FESTWERTEBLOCK {} {len}", e.name)
                    };
                    return Err(err(
                        e.line,
                        format!("{what} declares {len} value(s) but has {}", e.values.len()),
                    ));
                }
                if dcm.get(&e.name).is_some() {
                    return Err(err(e.line, format!("entry `{}` appears twice", e.name)));
                }
                dcm.entries.push(e);
            }
            (Some(_), kw) if IGNORED.contains(&kw) => {}
            (Some((e, _)), "FESTWERT" | "FESTWERTEBLOCK") => {
                return Err(err(
                    n,
                    format!(
                        "`{kw}` inside `{}` (opened at line {}): missing END",
                        e.name, e.line
                    ),
                ));
            }
            (Some((e, _)), other) => {
                return Err(err(n, format!("{}: unknown keyword `{other}`", e.name)));
            }
        }
    }
    if let Some((e, _)) = open {
        return Err(err(e.line, format!("`{}` has no END", e.name)));
    }
    if !saw_format {
        return Err(err(
            1,
            "no `KONSERVIERUNG_FORMAT 2.0` line: not a DCM file".into(),
        ));
    }
    Ok(dcm)
}
