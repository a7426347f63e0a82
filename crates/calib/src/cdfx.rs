//! ASAM CDF 2.0 (`.cdfx`), the XML calibration exchange format INCA and MATLAB read and write.
//!
//! Written: one `MSRSW` with one `SW-SYSTEM` and the provenance in the `MSRSW`'s own `SDGS`
//! (valid against the `cdf_v2.0.0.sl.dtd` it declares, `.ci/cdfx-valid.py`; files with it in
//! `ADMIN-DATA`, as sandvib wrote them before, still read), the `SW-SYSTEM`'s
//! `SW-INSTANCE-TREE` holding one `SW-INSTANCE` per label, `VALUE` for scalars and `VAL_BLK`
//! for the coefficient arrays, physical values with their units. Read: any CDF 2.0 file with
//! `VALUE`, `BOOLEAN` and `VAL_BLK` instances (others are skipped, so a file with more labels
//! than ours reads), into the same [`Dcm`] entries as a DCM file, so that `diff` and
//! [`crate::from_entries`] work across formats. XML comments are ignored. A malformed file
//! is refused with the line of the fault.
//!
//! The XML is parsed by `roxmltree` (read-only tree, positions of every node, no
//! dependencies); the writer is hand-written because the document is small and fixed.

use crate::dcm::{Dcm, Entry, EntryKind};
use crate::{CalibError, Calibration, FILTERS, Result, SCALARS};
use std::fmt::Write as _;

/// The DOCTYPE the ASAM schema names; INCA expects it.
const DOCTYPE: &str = "<!DOCTYPE MSRSW PUBLIC \"-//ASAM//DTD CALIBRATION DATA FORMAT:V2.0.0:LAI:IAI:XML:CDF200.XSD//EN\" \"cdf_v2.0.0.sl.dtd\">";

/// The `SDG` that carries sandvib's provenance.
const PROVENANCE_GID: &str = "sandvib-provenance";

fn xml(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => o += "&lt;",
            '>' => o += "&gt;",
            '&' => o += "&amp;",
            '"' => o += "&quot;",
            '\'' => o += "&apos;",
            _ => o.push(c),
        }
    }
    o
}

/// One `SW-INSTANCE`: a `VALUE` (one value) or a `VAL_BLK` (an array of them).
fn instance(
    s: &mut String,
    kind: EntryKind,
    name: &str,
    long: &str,
    unit: &str,
    values: &[String],
) {
    let block = kind == EntryKind::Festwerteblock;
    let _ = write!(
        s,
        "          <SW-INSTANCE>\n            <SHORT-NAME>{}</SHORT-NAME>\n            <LONG-NAME>{}</LONG-NAME>\n            <CATEGORY>{}</CATEGORY>\n            <SW-VALUE-CONT>\n              <UNIT-DISPLAY-NAME xml:space=\"preserve\">{}</UNIT-DISPLAY-NAME>\n",
        xml(name),
        xml(long),
        if block { "VAL_BLK" } else { "VALUE" },
        xml(unit)
    );
    if block {
        let _ = writeln!(
            s,
            "              <SW-ARRAYSIZE>\n                <V>{}</V>\n              </SW-ARRAYSIZE>",
            values.len()
        );
    }
    s.push_str("              <SW-VALUES-PHYS>\n");
    for v in values {
        let _ = writeln!(s, "                <V>{v}</V>");
    }
    s.push_str(
        "              </SW-VALUES-PHYS>\n            </SW-VALUE-CONT>\n          </SW-INSTANCE>\n",
    );
}

/// Writes a calibration as CDFX with the same values as [`crate::to_dcm`]: scalars as the
/// shortest decimal that reads back to the same f64, coefficients to the same f32.
pub fn to_cdfx(c: &Calibration) -> String {
    let p = &c.provenance;
    // The provenance goes last, in the MSRSW's own SDGS (CDF 2.0 allows no ADMIN-DATA there).
    let mut sdgs = format!("  <SDGS>\n    <SDG GID=\"{PROVENANCE_GID}\">\n");
    let mut sd = |gid: &str, v: &str| {
        let _ = writeln!(sdgs, "      <SD GID=\"{}\">{}</SD>", xml(gid), xml(v));
    };
    sd("tool", &p.tool);
    sd("source", &p.source);
    for (name, hash) in &p.logs {
        sd(&format!("log:{name}"), hash);
    }
    for (name, v) in &p.fit_quality {
        sd(&format!("fit:{name}"), &format!("{v:?}"));
    }
    for (name, ecu) in &p.labels {
        sd(&format!("label:{name}"), ecu);
    }
    sdgs.push_str("    </SDG>\n  </SDGS>\n");
    let mut s = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{DOCTYPE}\n<MSRSW>\n  <SHORT-NAME>VIBCTL</SHORT-NAME>\n  <CATEGORY>CDF20</CATEGORY>\n  <SW-SYSTEMS>\n    <SW-SYSTEM>\n      <SHORT-NAME>VIBCTL</SHORT-NAME>\n      <SW-INSTANCE-SPEC>\n        <SW-INSTANCE-TREE>\n          <SHORT-NAME>VIBCTL</SHORT-NAME>\n          <CATEGORY>NO_VCD</CATEGORY>\n"
    );
    for (name, unit, long, get, _) in SCALARS {
        instance(
            &mut s,
            EntryKind::Festwert,
            p.label(name),
            long,
            unit,
            &[format!("{:?}", get(c))],
        );
    }
    for (stem, long, get, _) in FILTERS {
        let f = get(&c.coefficients);
        let b: Vec<String> = f.b.iter().map(|v| format!("{v:?}")).collect();
        let a: Vec<String> = f.a.iter().map(|v| format!("{v:?}")).collect();
        instance(
            &mut s,
            EntryKind::Festwerteblock,
            p.label(&format!("{stem}_B")),
            &format!("{long} numerator B0 B1 B2"),
            "-",
            &b,
        );
        instance(
            &mut s,
            EntryKind::Festwerteblock,
            p.label(&format!("{stem}_A")),
            &format!("{long} denominator A1 A2"),
            "-",
            &a,
        );
    }
    s.push_str("        </SW-INSTANCE-TREE>\n      </SW-INSTANCE-SPEC>\n    </SW-SYSTEM>\n  </SW-SYSTEMS>\n");
    s.push_str(&sdgs);
    s.push_str("</MSRSW>\n");
    s
}

/// The first child element named `name`.
fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name(name))
}

fn text_of(n: roxmltree::Node) -> String {
    n.descendants()
        .filter(|d| d.is_text())
        .filter_map(|d| d.text())
        .collect::<String>()
        .trim()
        .to_string()
}

/// Parses CDFX text into entries with the line of each `SW-INSTANCE`. `origin` names the
/// file in errors.
pub fn parse_cdfx(text: &str, origin: &str) -> Result<Dcm> {
    let opts = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..roxmltree::ParsingOptions::default()
    };
    let doc =
        roxmltree::Document::parse_with_options(text, opts).map_err(|e| CalibError::Syntax {
            origin: origin.to_string(),
            line: e.pos().row as usize,
            message: format!("not well-formed XML: {e}"),
        })?;
    let line = |n: roxmltree::Node| doc.text_pos_at(n.range().start).row as usize;
    let err = |n: roxmltree::Node, message: String| CalibError::Syntax {
        origin: origin.to_string(),
        line: line(n),
        message,
    };
    let root = doc.root_element();
    if !root.has_tag_name("MSRSW") {
        return Err(err(
            root,
            format!(
                "the root element is <{}>, not <MSRSW>: not a CDF 2.0 file",
                root.tag_name().name()
            ),
        ));
    }
    let mut dcm = Dcm::default();
    // The provenance goes into comment lines as to_dcm writes them, so one reader of
    // provenance serves both formats.
    for sd in root
        .descendants()
        .filter(|n| n.has_tag_name("SDG") && n.attribute("GID") == Some(PROVENANCE_GID))
        .flat_map(|g| g.children().filter(|c| c.has_tag_name("SD")))
    {
        let gid = sd.attribute("GID").unwrap_or("");
        let v = text_of(sd);
        let c = if let Some(name) = gid.strip_prefix("log:") {
            format!(" log: {name} sha256={v}")
        } else if let Some(name) = gid.strip_prefix("fit:") {
            format!(" fit: {name} = {v}")
        } else if let Some(name) = gid.strip_prefix("label:") {
            format!(" label: {name} = {v}")
        } else {
            format!(" {gid}: {v}")
        };
        dcm.comments.push(c);
    }
    for inst in root.descendants().filter(|n| n.has_tag_name("SW-INSTANCE")) {
        let name = child(inst, "SHORT-NAME")
            .map(text_of)
            .filter(|s| !s.is_empty())
            .ok_or_else(|| err(inst, "SW-INSTANCE without a SHORT-NAME".into()))?;
        let category = child(inst, "CATEGORY").map(text_of).unwrap_or_default();
        let kind = match category.as_str() {
            "VALUE" | "BOOLEAN" => EntryKind::Festwert,
            "VAL_BLK" => EntryKind::Festwerteblock,
            // Curves, maps, strings, ASCII: not labels sandvib writes; another tool's labels
            // in the same file are kept out of the way.
            _ => continue,
        };
        let cont = child(inst, "SW-VALUE-CONT")
            .ok_or_else(|| err(inst, format!("`{name}` has no SW-VALUE-CONT")))?;
        let phys = child(cont, "SW-VALUES-PHYS")
            .ok_or_else(|| err(cont, format!("`{name}` has no SW-VALUES-PHYS")))?;
        let mut values = Vec::new();
        for v in phys.descendants().filter(|n| n.is_element()) {
            match v.tag_name().name() {
                "V" => {
                    let t = text_of(v);
                    let x: f64 = t
                        .parse()
                        .map_err(|_| err(v, format!("`{name}`: value `{t}` is not a number")))?;
                    if !x.is_finite() {
                        return Err(err(v, format!("`{name}`: value `{t}` is not finite")));
                    }
                    values.push(x);
                }
                "VT" => {
                    return Err(err(
                        v,
                        format!("`{name}`: a text value (VT) where a number is expected"),
                    ));
                }
                // VG groups (nested arrays) hold their V children, read by descendants().
                _ => {}
            }
        }
        if kind == EntryKind::Festwert && values.len() != 1 {
            return Err(err(
                phys,
                format!(
                    "`{name}` is a {category} with {} values, not 1",
                    values.len()
                ),
            ));
        }
        if let Some(size) = child(cont, "SW-ARRAYSIZE") {
            let declared: Vec<usize> = size
                .children()
                .filter(|c| c.has_tag_name("V"))
                .map(|c| text_of(c).parse::<usize>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| err(size, format!("`{name}`: SW-ARRAYSIZE is not a count")))?;
            let n: usize = declared.iter().product();
            if declared.is_empty() || n != values.len() {
                return Err(err(
                    size,
                    format!(
                        "`{name}`: SW-ARRAYSIZE says {n} values, SW-VALUES-PHYS has {}",
                        values.len()
                    ),
                ));
            }
        }
        let unit = child(cont, "UNIT-DISPLAY-NAME").map(text_of);
        let long_name = child(inst, "LONG-NAME").map(text_of);
        if dcm.get(&name).is_some() {
            return Err(err(inst, format!("`{name}` is defined twice")));
        }
        let size = (values.len(), 1);
        dcm.entries.push(Entry {
            kind,
            name,
            values,
            size,
            unit,
            long_name,
            line: line(inst),
            ..Entry::default()
        });
    }
    Ok(dcm)
}

/// Reads a calibration from CDFX text. `origin` names the file in errors.
pub fn from_cdfx(text: &str, origin: &str) -> Result<Calibration> {
    let dcm = parse_cdfx(text, origin)?;
    crate::from_entries(&dcm, origin)
}
