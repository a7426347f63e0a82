//! DCM files (`KONSERVIERUNG_FORMAT` 2.0, and the 1.x files still around) as INCA, CANape,
//! ASCET and CDM write them: every entry kind of the format kept whole, so that a file read
//! and written back ([`write_dcm`]) has the same values, axes, texts and attributes.
//!
//! Read: `FESTWERT` (a number or a `TEXT`), `FESTWERTEBLOCK n` and `n @ m`, `KENNLINIE`,
//! `FESTKENNLINIE`, `GRUPPENKENNLINIE`, `KENNFELD`, `FESTKENNFELD`, `GRUPPENKENNFELD`,
//! `STUETZSTELLENVERTEILUNG`, `TEXTSTRING`; the `FUNKTIONEN` and `VARIANTENKODIERUNG`
//! blocks; inside an entry `LANGNAME`, `DISPLAYNAME`, `FUNKTION`, `EINHEIT_W`/`_X`/`_Y`,
//! `WERT`, `TEXT`, `ST/X`, `ST/Y`, `ST_TX/X`, `ST_TX/Y`, `SSTX`, `SSTY`, `VAR`; comment lines
//! starting with `*`, `!` or `.` (the format's technical note). Another writer's attribute
//! keywords (synarius writes `EINHEIT`, `LANGNAME_X`, `VAR NAME`) are kept and written back:
//! refusing them refused every file of that writer, and a misspelt value keyword still
//! fails the entry's counts, which name it. One pass over the lines and a hash set for the
//! names: linear in the file. Refused with the line number: a count that disagrees with the
//! entry's declared size, a value that is not a finite number, a missing `END`, a keyword
//! outside an entry, an entry kind the format does not have, a line inside an entry that is
//! no keyword (`[META_ONLY]`).

use crate::{CalibError, Provenance, Result};
use std::collections::HashSet;
use std::fmt::Write as _;

/// The entry kinds of the format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EntryKind {
    /// A scalar (a number, or a text with `TEXT`).
    #[default]
    Festwert,
    /// An array `FESTWERTEBLOCK name n`, or `n @ m` (m rows of n).
    Festwerteblock,
    /// A curve with its own axis (`ST/X`).
    Kennlinie,
    /// A curve with a fixed (computed) axis.
    Festkennlinie,
    /// A curve on a shared axis (`SSTX` names the distribution).
    Gruppenkennlinie,
    /// A map with its own axes (`ST/X`, one `ST/Y` per row).
    Kennfeld,
    Festkennfeld,
    /// A map on shared axes (`SSTX`, `SSTY`).
    Gruppenkennfeld,
    /// A shared axis (`ST/X` only).
    Stuetzstellenverteilung,
    /// A text (`TEXT`).
    Textstring,
}

impl EntryKind {
    /// The keyword of the kind.
    pub fn keyword(self) -> &'static str {
        match self {
            EntryKind::Festwert => "FESTWERT",
            EntryKind::Festwerteblock => "FESTWERTEBLOCK",
            EntryKind::Kennlinie => "KENNLINIE",
            EntryKind::Festkennlinie => "FESTKENNLINIE",
            EntryKind::Gruppenkennlinie => "GRUPPENKENNLINIE",
            EntryKind::Kennfeld => "KENNFELD",
            EntryKind::Festkennfeld => "FESTKENNFELD",
            EntryKind::Gruppenkennfeld => "GRUPPENKENNFELD",
            EntryKind::Stuetzstellenverteilung => "STUETZSTELLENVERTEILUNG",
            EntryKind::Textstring => "TEXTSTRING",
        }
    }

    fn of(keyword: &str) -> Option<EntryKind> {
        Some(match keyword {
            "FESTWERT" => EntryKind::Festwert,
            "FESTWERTEBLOCK" => EntryKind::Festwerteblock,
            "KENNLINIE" => EntryKind::Kennlinie,
            "FESTKENNLINIE" => EntryKind::Festkennlinie,
            "GRUPPENKENNLINIE" => EntryKind::Gruppenkennlinie,
            "KENNFELD" => EntryKind::Kennfeld,
            "FESTKENNFELD" => EntryKind::Festkennfeld,
            "GRUPPENKENNFELD" => EntryKind::Gruppenkennfeld,
            "STUETZSTELLENVERTEILUNG" => EntryKind::Stuetzstellenverteilung,
            "TEXTSTRING" => EntryKind::Textstring,
            _ => return None,
        })
    }

    /// The CDF 2.0 `CATEGORY` of the kind, for an entry that names none (a DCM's, or a
    /// CDFX instance without one).
    pub fn cdf_category(self) -> &'static str {
        match self {
            EntryKind::Festwert => "VALUE",
            EntryKind::Festwerteblock => "VAL_BLK",
            EntryKind::Textstring => "ASCII",
            EntryKind::Stuetzstellenverteilung => "COM_AXIS",
            k if k.is_map() => "MAP",
            _ => "CURVE",
        }
    }

    /// A map (two axes): `KENNFELD`, `FESTKENNFELD`, `GRUPPENKENNFELD`.
    pub fn is_map(self) -> bool {
        matches!(
            self,
            EntryKind::Kennfeld | EntryKind::Festkennfeld | EntryKind::Gruppenkennfeld
        )
    }
}

/// One entry of a DCM file, with everything the file says of it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Entry {
    pub kind: EntryKind,
    pub name: String,
    /// The numbers (`WERT`), row after row for a map or a two-dimensional block.
    pub values: Vec<f64>,
    /// The texts (`TEXT`) of a text value.
    pub texts: Vec<String>,
    /// The size on the keyword line: `(n, m)` of a block (`m` = 1 for `name n`), `(nx, ny)`
    /// of a curve (`ny` = 1) or a map; `(1, 1)` for a scalar or a text.
    pub size: (usize, usize),
    /// The axes (`ST/X`, `ST/Y`), and text axes (`ST_TX/X`, `ST_TX/Y`).
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub x_texts: Vec<String>,
    pub y_texts: Vec<String>,
    /// The shared axes a group curve or map uses (`SSTX`, `SSTY`).
    pub x_distribution: Option<String>,
    pub y_distribution: Option<String>,
    pub unit: Option<String>,
    pub unit_x: Option<String>,
    pub unit_y: Option<String>,
    pub long_name: Option<String>,
    pub display_name: Option<String>,
    /// `FUNKTION` names.
    pub functions: Vec<String>,
    /// `VAR` lines, as written after the keyword (`CRITERION=VALUE`); an entry of a
    /// variant-coded label appears once per variant, each with its own.
    pub variants: Vec<String>,
    /// The CDF 2.0 `CATEGORY` of an entry read from a CDFX (`VALUE`, `VALUE_ARRAY`,
    /// `CURVE_AXIS`, …), and of its axes (`STD_AXIS`, `FIX_AXIS`, `COM_AXIS`, …), written
    /// back as read; `None` for an entry of a DCM, whose kind says it.
    pub category: Option<String>,
    pub x_category: Option<String>,
    pub y_category: Option<String>,
    /// The CDFX `SW-INSTANCE-TREE` the entry is in (`None` in a DCM).
    pub group: Option<String>,
    /// The axes after the second of a CDFX `CUBOID`, `CUBE_4`, `CUBE_5` (a DCM has none).
    pub more_axes: Vec<Axis>,
    /// Attribute lines of a keyword the format does not have, as `(keyword, rest of the
    /// line)`, kept as written and written back (another writer's dialect: synarius'
    /// `LANGNAME_X`, `LANGNAME_Y`). A misspelt value keyword lands here too, and the entry's
    /// counts then refuse it, naming the keyword.
    pub attributes: Vec<(String, String)>,
    /// The line of the entry's keyword (1-based).
    pub line: usize,
    /// The byte range of the entry in the text it was read from, keyword line to `END` line
    /// (its line break included); empty for an entry not read from a file.
    pub span: std::ops::Range<usize>,
}

impl Entry {
    /// What tells the entry from every other of its file: its name, and for one variant of
    /// a variant-coded label, its variant (`NAME [VAR C=V, …]`).
    pub fn key(&self) -> String {
        if self.variants.is_empty() {
            self.name.clone()
        } else {
            format!("{} [VAR {}]", self.name, self.variants.join(", "))
        }
    }

    /// A scalar `FESTWERT`.
    pub fn scalar(name: impl Into<String>, value: f64) -> Entry {
        Entry {
            kind: EntryKind::Festwert,
            name: name.into(),
            values: vec![value],
            size: (1, 1),
            ..Entry::default()
        }
    }

    /// A one-dimensional `FESTWERTEBLOCK`.
    pub fn block(name: impl Into<String>, values: Vec<f64>) -> Entry {
        Entry {
            kind: EntryKind::Festwerteblock,
            name: name.into(),
            size: (values.len(), 1),
            values,
            ..Entry::default()
        }
    }
}

/// An axis of a CDFX value beyond its second (z, …), as read.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Axis {
    pub category: Option<String>,
    pub unit: Option<String>,
    /// The shared axis it is (`SW-INSTANCE-REF`).
    pub reference: Option<String>,
    pub points: Vec<f64>,
    pub texts: Vec<String>,
}

/// A `FKT` line of the `FUNKTIONEN` block.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Function {
    pub name: String,
    pub version: String,
    pub description: String,
}

/// A parsed DCM file: its entries in file order, its comment lines, its format version,
/// functions, and the lines of a `VARIANTENKODIERUNG` block.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dcm {
    pub entries: Vec<Entry>,
    pub comments: Vec<String>,
    /// `KONSERVIERUNG_FORMAT`'s version (`2.0`).
    pub format: String,
    pub functions: Vec<Function>,
    pub variant_coding: Vec<String>,
}

impl Dcm {
    /// The entries without where they were read from (line, span), which a write moves:
    /// what a file read, written and read again must give back.
    pub fn placeless(&self) -> Vec<Entry> {
        self.entries
            .iter()
            .map(|e| Entry {
                line: 0,
                span: 0..0,
                ..e.clone()
            })
            .collect()
    }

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

/// The words of an attribute line: quoted strings (quotes removed, `""` inside a quote is
/// one `"`) and bare words.
fn words(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut chars = s.chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_whitespace() {
            chars.next();
        } else if c == '"' {
            chars.next();
            let mut w = String::new();
            while let Some(c) = chars.next() {
                if c == '"' {
                    if chars.peek() == Some(&'"') {
                        chars.next();
                        w.push('"');
                    } else {
                        break;
                    }
                } else {
                    w.push(c);
                }
            }
            out.push(w);
        } else {
            let mut w = String::new();
            while let Some(&c) = chars.peek() {
                if c.is_whitespace() {
                    break;
                }
                w.push(c);
                chars.next();
            }
            out.push(w);
        }
    }
    out
}

/// The reader's state: the file, where it is, and the entry open.
struct Reader<'a> {
    origin: &'a str,
    dcm: Dcm,
    names: HashSet<String>,
    open: Option<Entry>,
    /// Inside `FUNKTIONEN` or `VARIANTENKODIERUNG` (until its `END`).
    block: Option<&'static str>,
}

impl Reader<'_> {
    fn err(&self, line: usize, message: String) -> CalibError {
        CalibError::Syntax {
            origin: self.origin.to_string(),
            line,
            message,
        }
    }

    /// A line outside an entry.
    fn top(&mut self, n: usize, kw: &str, rest: &str, start: usize) -> Result<()> {
        match kw {
            "KONSERVIERUNG_FORMAT" => {
                if !(rest.starts_with("2.") || rest.starts_with("1.")) {
                    return Err(self.err(
                        n,
                        format!("KONSERVIERUNG_FORMAT {rest}: versions 1.x and 2.x are read"),
                    ));
                }
                self.dcm.format = rest.to_string();
            }
            "FUNKTIONEN" => self.block = Some("FUNKTIONEN"),
            "VARIANTENKODIERUNG" => self.block = Some("VARIANTENKODIERUNG"),
            // 1.x headers: the module's name and attributes, kept as comments.
            "MODULKOPF" => self.dcm.comments.push(format!("MODULKOPF {rest}")),
            _ => {
                let Some(kind) = EntryKind::of(kw) else {
                    return Err(self.err(
                        n,
                        format!("`{kw}` outside an entry (not an entry kind of the DCM format)"),
                    ));
                };
                self.open = Some(self.header(n, kind, rest, start)?);
            }
        }
        Ok(())
    }

    /// The keyword line of an entry: its name and declared size.
    fn header(&self, n: usize, kind: EntryKind, rest: &str, start: usize) -> Result<Entry> {
        let kw = kind.keyword();
        let parts: Vec<&str> = rest.split_whitespace().collect();
        let name = parts
            .first()
            .ok_or_else(|| self.err(n, format!("{kw} without a name")))?
            .to_string();
        let num = |i: usize| -> Result<usize> {
            let s = parts
                .get(i)
                .ok_or_else(|| self.err(n, format!("{kw} {name} without its size")))?;
            s.parse()
                .map_err(|_| self.err(n, format!("{kw} {name}: size {s:?} is not a number")))
        };
        let size = match kind {
            EntryKind::Festwert | EntryKind::Textstring => (1, 1),
            EntryKind::Festwerteblock if parts.get(2) == Some(&"@") => (num(1)?, num(3)?),
            EntryKind::Festwerteblock
            | EntryKind::Kennlinie
            | EntryKind::Festkennlinie
            | EntryKind::Gruppenkennlinie
            | EntryKind::Stuetzstellenverteilung => (num(1)?, 1),
            EntryKind::Kennfeld | EntryKind::Festkennfeld | EntryKind::Gruppenkennfeld => {
                (num(1)?, num(2)?)
            }
        };
        Ok(Entry {
            kind,
            name,
            size,
            line: n,
            span: start..start,
            ..Entry::default()
        })
    }

    /// The numbers of a `WERT`, `ST/X` or `ST/Y` line.
    fn numbers(&self, n: usize, e: &Entry, kw: &str, rest: &str) -> Result<Vec<f64>> {
        rest.split_whitespace()
            .map(|tok| {
                let v: f64 = tok.parse().map_err(|_| {
                    self.err(n, format!("{}: {kw} {tok:?} is not a number", e.name))
                })?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(self.err(n, format!("{}: {kw} {tok} is not finite", e.name)))
                }
            })
            .collect()
    }

    /// A line inside the open entry `e`.
    fn attribute(&self, n: usize, e: &mut Entry, kw: &str, rest: &str) -> Result<()> {
        let first = || words(rest).into_iter().next();
        match kw {
            "LANGNAME" => e.long_name = first(),
            "DISPLAYNAME" => e.display_name = first(),
            "FUNKTION" => e.functions.extend(words(rest)),
            // `EINHEIT` alone (synarius' writer) can only be the values' unit: the axes'
            // have their own keywords.
            "EINHEIT_W" | "EINHEIT" => e.unit = first(),
            "EINHEIT_X" => e.unit_x = first(),
            "EINHEIT_Y" => e.unit_y = first(),
            "WERT" => e.values.extend(self.numbers(n, e, kw, rest)?),
            "TEXT" => e.texts.extend(words(rest)),
            "ST/X" => e.x.extend(self.numbers(n, e, kw, rest)?),
            "ST/Y" => e.y.extend(self.numbers(n, e, kw, rest)?),
            "ST_TX/X" => e.x_texts.extend(words(rest)),
            "ST_TX/Y" => e.y_texts.extend(words(rest)),
            "SSTX" => e.x_distribution = first(),
            "SSTY" => e.y_distribution = first(),
            "VAR" if rest.contains('=') => e.variants.push(rest.to_string()),
            // `VAR NAME` without a criterion (synarius writes the label's name there) selects
            // no variant: kept as an attribute, so the entry's key stays its name.
            "VAR" => e.attributes.push((kw.to_string(), rest.to_string())),
            // A file-level keyword cannot be an entry's attribute (found by the `dcm_read`
            // fuzz target: a file pasted into an entry had its `KONSERVIERUNG_FORMAT` kept).
            _ if EntryKind::of(kw).is_some() || FILE_KEYWORDS.contains(&kw) => {
                return Err(self.err(
                    n,
                    format!(
                        "`{kw}` inside `{}` (opened at line {}): missing END",
                        e.name, e.line
                    ),
                ));
            }
            other if is_keyword(other) => e.attributes.push((other.to_string(), rest.to_string())),
            other => {
                return Err(self.err(
                    n,
                    format!("{}: `{other}` is not a keyword of the format", e.name),
                ));
            }
        }
        Ok(())
    }

    /// An entry's `END`: its counts against its declared size.
    fn close(&mut self, mut e: Entry, end: usize) -> Result<()> {
        let (nx, ny) = e.size;
        let head = header_line(&e);
        let count = |what: &str, want: usize, got: usize| {
            (want != got).then(|| format!("{head} declares {want} {what} but has {got}"))
        };
        let text = !e.texts.is_empty();
        let problem = match e.kind {
            EntryKind::Festwert if text => count("text(s)", 1, e.texts.len()),
            EntryKind::Festwert => count("value(s)", 1, e.values.len()),
            EntryKind::Textstring => count("text(s)", 1, e.texts.len()),
            EntryKind::Festwerteblock if text => count("text(s)", nx * ny, e.texts.len()),
            EntryKind::Festwerteblock => count("value(s)", nx * ny, e.values.len()),
            EntryKind::Stuetzstellenverteilung => count("axis point(s)", nx, e.x.len()),
            _ => {
                let values = if text { e.texts.len() } else { e.values.len() };
                count("value(s)", nx * ny, values).or_else(|| {
                    let fixed_x = e.kind == EntryKind::Festkennlinie
                        || e.kind == EntryKind::Festkennfeld
                        || e.x_distribution.is_some();
                    let xs = e.x.len().max(e.x_texts.len());
                    let ys = e.y.len().max(e.y_texts.len());
                    (!fixed_x || xs > 0)
                        .then(|| count("x axis point(s)", nx, xs))
                        .flatten()
                        .or_else(|| {
                            (e.kind.is_map() && (ys > 0 || e.y_distribution.is_none()))
                                .then(|| count("y axis point(s)", ny, ys))
                                .flatten()
                        })
                })
            }
        };
        if let Some(mut p) = problem {
            // `VAR NAME` is kept as an attribute too, but it is the format's keyword.
            let unknown: Vec<String> = e
                .attributes
                .iter()
                .filter(|(k, _)| k != "VAR")
                .map(|(k, _)| format!("`{k}`"))
                .collect();
            if !unknown.is_empty() {
                let _ = write!(
                    p,
                    " (keywords the format does not have: {})",
                    unknown.join(", ")
                );
            }
            return Err(self.err(e.line, p));
        }
        if !self.names.insert(e.key()) {
            return Err(self.err(e.line, format!("entry `{}` appears twice", e.key())));
        }
        e.span.end = end;
        self.dcm.entries.push(e);
        Ok(())
    }
}

/// Parses DCM text. `origin` names the file in errors.
pub fn parse_dcm(text: &str, origin: &str) -> Result<Dcm> {
    let mut r = Reader {
        origin,
        dcm: Dcm::default(),
        names: HashSet::new(),
        open: None,
        block: None,
    };
    let mut at = 0;
    for (i, raw) in text.split_inclusive('\n').enumerate() {
        let (n, start) = (i + 1, at);
        at += raw.len();
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(c) = ['*', '!', '.'].iter().find_map(|p| line.strip_prefix(*p)) {
            r.dcm.comments.push(c.to_string());
            continue;
        }
        let (kw, rest) = line
            .split_once(char::is_whitespace)
            .map_or((line, ""), |(k, rest)| (k, rest.trim()));
        if let Some(block) = r.block {
            if kw == "END" {
                r.block = None;
            } else if block == "FUNKTIONEN" && kw == "FKT" {
                let w = words(rest);
                let get = |k: usize| w.get(k).cloned().unwrap_or_default();
                r.dcm.functions.push(Function {
                    name: get(0),
                    version: get(1),
                    description: get(2),
                });
            } else if block == "FUNKTIONEN" {
                return Err(r.err(n, format!("FUNKTIONEN: `{kw}` is not an FKT line")));
            } else {
                r.dcm.variant_coding.push(line.to_string());
            }
            continue;
        }
        match r.open.take() {
            None => r.top(n, kw, rest, start)?,
            Some(e) if kw == "END" => r.close(e, at)?,
            Some(mut e) => {
                r.attribute(n, &mut e, kw, rest)?;
                r.open = Some(e);
            }
        }
    }
    if let Some(e) = &r.open {
        return Err(r.err(e.line, format!("`{}` has no END", e.name)));
    }
    if let Some(b) = r.block {
        return Err(r.err(1, format!("the {b} block has no END")));
    }
    if r.dcm.format.is_empty() {
        return Err(r.err(1, "no `KONSERVIERUNG_FORMAT` line: not a DCM file".into()));
    }
    Ok(r.dcm)
}

/// The keywords of the file outside its entries (the ones `Reader::top` reads).
const FILE_KEYWORDS: [&str; 4] = [
    "KONSERVIERUNG_FORMAT",
    "FUNKTIONEN",
    "VARIANTENKODIERUNG",
    "MODULKOPF",
];

/// An attribute keyword another writer may use: capitals, digits, `_` and `/`, starting
/// with a capital (`LANGNAME_X`); anything else inside an entry (`[META_ONLY]`, `_m`, a
/// number) is a broken line, refused.
fn is_keyword(s: &str) -> bool {
    s.starts_with(|c: char| c.is_ascii_uppercase())
        && s.chars()
            .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_' || c == '/')
}

/// A name as a bare word where it is one, else quoted: a name read from a quote with
/// spaces in it keeps them (found by the `dcm_read` fuzz target).
fn word(s: &str) -> String {
    if s.is_empty() || s.contains(|c: char| c.is_whitespace() || c == '"') {
        quote(s)
    } else {
        s.to_string()
    }
}

/// A text quoted for DCM (`"` doubled).
fn quote(s: &str) -> String {
    format!("\"{}\"", s.replace('"', "\"\""))
}

/// Numbers on lines of at most `per` each, after `kw` padded as the tools write it.
fn number_lines(out: &mut String, kw: &str, v: &[f64], per: usize) {
    for chunk in v.chunks(per.max(1)) {
        let line: Vec<String> = chunk.iter().map(|x| format!("{x:?}")).collect();
        let _ = writeln!(out, "   {kw:<14}{}", line.join(" "));
    }
}

fn text_line(out: &mut String, kw: &str, v: &[String]) {
    if !v.is_empty() {
        let line: Vec<String> = v.iter().map(|s| quote(s)).collect();
        let _ = writeln!(out, "   {kw:<14}{}", line.join(" "));
    }
}

/// The keyword line of an entry.
fn header_line(e: &Entry) -> String {
    let (nx, ny) = e.size;
    let kw = e.kind.keyword();
    match e.kind {
        EntryKind::Festwert | EntryKind::Textstring => format!("{kw} {}", e.name),
        EntryKind::Festwerteblock if ny > 1 => format!("{kw} {} {nx} @ {ny}", e.name),
        k if k.is_map() => format!("{kw} {} {nx} {ny}", e.name),
        _ => format!("{kw} {} {nx}", e.name),
    }
}

/// One entry as DCM text, `END` line included.
pub fn write_entry(e: &Entry) -> String {
    let mut out = header_line(e) + "\n";
    let opt = |out: &mut String, kw: &str, v: &Option<String>| {
        if let Some(v) = v {
            let _ = writeln!(out, "   {kw:<14}{}", quote(v));
        }
    };
    opt(&mut out, "LANGNAME", &e.long_name);
    if let Some(d) = &e.display_name {
        let _ = writeln!(out, "   {:<14}{}", "DISPLAYNAME", word(d));
    }
    text_line(&mut out, "FUNKTION", &e.functions);
    opt(&mut out, "EINHEIT_X", &e.unit_x);
    opt(&mut out, "EINHEIT_Y", &e.unit_y);
    opt(&mut out, "EINHEIT_W", &e.unit);
    for (kw, v) in [("SSTX", &e.x_distribution), ("SSTY", &e.y_distribution)] {
        if let Some(v) = v {
            let _ = writeln!(out, "   {kw:<14}{}", word(v));
        }
    }
    number_lines(&mut out, "ST/X", &e.x, 6);
    text_line(&mut out, "ST_TX/X", &e.x_texts);
    let (nx, _) = e.size;
    if e.kind.is_map() && (!e.y.is_empty() || !e.y_texts.is_empty()) {
        // A map is written row by row: each row's y axis point, then its values.
        for row in 0..e.size.1 {
            if let Some(y) = e.y.get(row) {
                let _ = writeln!(out, "   {:<14}{y:?}", "ST/Y");
            }
            if let Some(t) = e.y_texts.get(row) {
                let _ = writeln!(out, "   {:<14}{}", "ST_TX/Y", quote(t));
            }
            let from = (row * nx).min(e.values.len());
            let to = ((row + 1) * nx).min(e.values.len());
            number_lines(&mut out, "WERT", &e.values[from..to], 6);
            let (from, to) = (
                (row * nx).min(e.texts.len()),
                ((row + 1) * nx).min(e.texts.len()),
            );
            text_line(&mut out, "TEXT", &e.texts[from..to]);
        }
    } else {
        // An axis a non-map entry carries anyway (a distribution with `ST/Y`, found by the
        // `dcm_read` fuzz target) is written back as read.
        number_lines(&mut out, "ST/Y", &e.y, 6);
        text_line(&mut out, "ST_TX/Y", &e.y_texts);
        let per = if e.kind == EntryKind::Festwerteblock {
            nx
        } else {
            6
        };
        number_lines(&mut out, "WERT", &e.values, per);
        text_line(&mut out, "TEXT", &e.texts);
    }
    for v in &e.variants {
        let _ = writeln!(out, "   {:<14}{v}", "VAR");
    }
    // Another writer's keyword may be longer than the column: a space after it always
    // (found by the `dcm_read` fuzz target; the same columns as the others' below 14).
    for (kw, rest) in &e.attributes {
        let _ = writeln!(out, "   {kw:<13} {rest}");
    }
    out + "END\n"
}

/// A whole file as DCM text: the comments, the format line, the functions, the variant
/// coding and every entry, so that [`parse_dcm`] of it gives the same entries (but their
/// lines and spans).
pub fn write_dcm(dcm: &Dcm) -> String {
    let mut out = String::new();
    for c in &dcm.comments {
        let _ = writeln!(out, "*{c}");
    }
    let format = if dcm.format.is_empty() {
        "2.0"
    } else {
        &dcm.format
    };
    let _ = writeln!(out, "\nKONSERVIERUNG_FORMAT {format}\n");
    if !dcm.functions.is_empty() {
        out += "FUNKTIONEN\n";
        for f in &dcm.functions {
            let _ = writeln!(
                out,
                "   FKT {} {} {}",
                f.name,
                quote(&f.version),
                quote(&f.description)
            );
        }
        out += "END\n\n";
    }
    if !dcm.variant_coding.is_empty() {
        out += "VARIANTENKODIERUNG\n";
        for l in &dcm.variant_coding {
            let _ = writeln!(out, "   {l}");
        }
        out += "END\n\n";
    }
    for e in &dcm.entries {
        out += &write_entry(e);
        out += "\n";
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Quoted words keep their spaces and a doubled quote; bare words split at spaces.
    #[test]
    fn words_of_an_attribute_line() {
        assert_eq!(
            words(r#""a b" c "say ""hi""" d"#),
            ["a b", "c", r#"say "hi""#, "d"]
        );
        assert_eq!(words(""), Vec::<String>::new());
    }
}
