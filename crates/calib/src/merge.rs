//! The controller into the ECU's own calibration: the user's real job with an ECU file. The
//! ECU's calibration (a DCM or CDFX exported from INCA or CANape, thousands of labels) gets
//! the controller's labels, replaced where it has them, added where the A2L has them, and
//! every other byte stays as it was: the file is decoded ([`crate::text::decode`]), only the
//! replaced entries' spans are rewritten (the `FESTWERT … END` of a DCM, the
//! `<SW-INSTANCE>` element of a CDFX), and the text is encoded back in the encoding, byte-
//! order mark and line breaks it was read in. So `diff` of the ECU's file and the merged one
//! lists the controller's labels and nothing else, and a flash tool sees the rest of its
//! calibration untouched.
//!
//! A replaced entry keeps what the ECU's file says of it (long name, function, unit, CDFX
//! category and tree) and takes the controller's values. Refused, with every problem named
//! and nothing merged: a label whose entry in the ECU's file has another kind or size, or
//! is variant-coded or a text (sandvib writes one number or one block); a label the ECU's
//! file lacks when no A2L says the ECU has it; any label the A2L refuses (kind, size,
//! limits: [`crate::check_a2l`]); a file whose bytes are not valid in their encoding (they
//! could not be written back as they were).

use crate::dcm::{Dcm, Entry, EntryKind};
use crate::{A2l, CalibError, Calibration, Result};

/// The formats of an ECU's calibration file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Dcm,
    Cdfx,
}

/// The ECU's calibration file, as read from disk.
#[derive(Debug, Clone, Copy)]
pub struct Base<'a> {
    pub bytes: &'a [u8],
    /// The file, for messages.
    pub origin: &'a str,
    pub format: Format,
}

/// A merged calibration: the new file's bytes, and which labels were replaced and added.
#[derive(Debug, Clone, PartialEq)]
pub struct Merged {
    pub bytes: Vec<u8>,
    pub replaced: Vec<String>,
    pub added: Vec<String>,
    /// The encoding the file was read and written in.
    pub encoding: &'static str,
}

impl Merged {
    /// What was done, for the user: `base` is the ECU's file.
    pub fn summary(&self, base: &str) -> String {
        let added = if self.added.is_empty() {
            String::new()
        } else {
            format!(" ({})", self.added.join(", "))
        };
        format!(
            "{} label(s) replaced, {} added{added}; every other entry of {base} as it was ({})",
            self.replaced.len(),
            self.added.len(),
            self.encoding
        )
    }
}

/// One rewrite of the base text: the byte range and what goes there.
struct Edit {
    range: std::ops::Range<usize>,
    text: String,
}

/// An entry as the format writes it, with the file's line breaks.
fn entry_text(e: &Entry, format: Format, crlf: bool) -> String {
    let t = match format {
        Format::Dcm => crate::dcm::write_entry(e),
        Format::Cdfx => {
            let mut s = String::new();
            crate::cdfx::write::instances(&mut s, &[e]);
            s
        }
    };
    if crlf { t.replace('\n', "\r\n") } else { t }
}

/// Where a new entry goes: after the last entry of a DCM (or at its end), before the line
/// of the first `</SW-INSTANCE-TREE>` of a CDFX.
fn insertion_point(text: &str, base: &Dcm, format: Format) -> Option<usize> {
    match format {
        Format::Dcm => Some(
            base.entries
                .iter()
                .map(|e| e.span.end)
                .max()
                .unwrap_or(text.len()),
        ),
        Format::Cdfx => {
            let close = text.find("</SW-INSTANCE-TREE>")?;
            Some(text[..close].rfind('\n').map_or(close, |i| i + 1))
        }
    }
}

/// Why the ECU's entry `b` cannot take the controller's `e`, if it cannot.
fn mismatch(b: &Entry, e: &Entry, origin: &str) -> Option<String> {
    let what = |x: &Entry| {
        format!(
            "a {} of {} value(s)",
            x.kind.keyword(),
            x.values.len().max(x.texts.len())
        )
    };
    if !b.variants.is_empty() {
        Some(format!(
            "label `{}` is variant-coded in {origin} (line {}, {}); the controller has one value",
            e.name,
            b.line,
            b.variants.join(", ")
        ))
    } else if b.kind != e.kind || b.values.len() != e.values.len() || !b.texts.is_empty() {
        Some(format!(
            "label `{}`: {origin} line {} has {}, the controller writes {}",
            e.name,
            b.line,
            what(b),
            what(e)
        ))
    } else {
        None
    }
}

/// The ECU's entry `b` with the controller's values (`e`'s), as the edit of its span.
fn replacement(b: &Entry, e: &Entry, format: Format, crlf: bool) -> Edit {
    let merged = Entry {
        values: e.values.clone(),
        ..b.clone()
    };
    let mut text = entry_text(&merged, format, crlf);
    if format == Format::Cdfx {
        // The element only: its indentation and line break stay the file's.
        text = text.trim().to_string();
    }
    Edit {
        range: b.span.clone(),
        text,
    }
}

/// `text` with each edit's range replaced by its text (the ranges do not overlap).
fn splice(text: &str, mut edits: Vec<Edit>) -> String {
    edits.sort_by_key(|e| e.range.start);
    let mut out = String::with_capacity(text.len() + 4096);
    let mut at = 0;
    for e in &edits {
        out += &text[at..e.range.start];
        out += &e.text;
        at = e.range.end;
    }
    out + &text[at..]
}

/// Merges the controller's calibration `c` into the ECU's file `base`, checked against
/// `a2l` when given (see the module docs).
pub fn merge(base: &Base, c: &Calibration, a2l: Option<&A2l>) -> Result<Merged> {
    let origin = base.origin;
    let decoded = crate::text::decode(base.bytes);
    if decoded.replaced {
        return Err(CalibError::Content {
            origin: origin.into(),
            message: format!(
                "bytes that are not valid {}: the file could not be written back as it was",
                decoded.encoding
            ),
        });
    }
    let text = &decoded.text;
    let parsed = match base.format {
        Format::Dcm => crate::parse_dcm(text, origin)?,
        Format::Cdfx => crate::parse_cdfx(text, origin)?,
    };
    if let Some(a2l) = a2l {
        crate::check_a2l(a2l, c)?;
    }
    let ours = crate::parse_dcm(&crate::to_dcm(c), "controller")?;
    let crlf = text.contains("\r\n");
    let (mut edits, mut problems) = (Vec::new(), Vec::new());
    let (mut replaced, mut added) = (Vec::new(), Vec::new());
    let (mut appended, mut missing) = (String::new(), Vec::new());
    for e in &ours.entries {
        let mut of_name = parsed.entries.iter().filter(|b| b.name == e.name);
        match of_name.next() {
            Some(b) => {
                if let Some(p) = mismatch(b, e, origin) {
                    problems.push(p);
                    continue;
                }
                edits.push(replacement(b, e, base.format, crlf));
                replaced.push(e.name.clone());
            }
            None if a2l.is_some() => {
                let new = Entry {
                    category: (base.format == Format::Cdfx).then(|| {
                        if e.kind == EntryKind::Festwert {
                            "VALUE"
                        } else {
                            "VAL_BLK"
                        }
                        .to_string()
                    }),
                    group: parsed.entries.first().and_then(|b| b.group.clone()),
                    ..e.clone()
                };
                appended += &entry_text(&new, base.format, crlf);
                added.push(e.name.clone());
            }
            None => missing.push(format!("`{}`", e.name)),
        }
    }
    if !missing.is_empty() {
        problems.push(format!(
            "label(s) {} not in {origin}; give the ECU's A2L (--a2l, [calibration] a2l) to add them, or map them to the ECU's names ([calibration.labels])",
            missing.join(", ")
        ));
    }
    if !problems.is_empty() {
        return Err(CalibError::Refused {
            origin: origin.into(),
            problems,
        });
    }
    if !appended.is_empty() {
        let at =
            insertion_point(text, &parsed, base.format).ok_or_else(|| CalibError::Content {
                origin: origin.into(),
                message: "no </SW-INSTANCE-TREE> to add the controller's labels to".into(),
            })?;
        if base.format == Format::Dcm {
            let nl = if crlf { "\r\n" } else { "\n" };
            appended = format!("{nl}{appended}");
        }
        edits.push(Edit {
            range: at..at,
            text: appended,
        });
    }
    let out = splice(text, edits);
    let bytes = crate::text::encode(&out, &decoded).map_err(|ch| CalibError::Content {
        origin: origin.into(),
        message: format!(
            "the controller's labels have `{ch}`, which {} cannot hold",
            decoded.encoding
        ),
    })?;
    Ok(Merged {
        bytes,
        replaced,
        added,
        encoding: decoded.encoding,
    })
}
