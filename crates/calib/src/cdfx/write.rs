//! The CDF 2.0 writer: any entries ([`write_cdfx`]: an ECU's calibration read from a DCM or
//! a CDFX, merged) and sandvib's own calibration ([`to_cdfx`]), one layout for both, valid
//! against the `cdf_v2.0.0.sl.dtd` it declares (`.ci/cdfx-valid.py`).
//!
//! Each entry is an `SW-INSTANCE` with its `CATEGORY` as read (or the one its kind has), its
//! values in an `SW-VALUE-CONT` (value groups `VG` per row of a map or a two-dimensional
//! block; texts as `VT`), its axes in `SW-AXIS-CONTS` (inline points, or an
//! `SW-INSTANCE-REF` to a shared axis); the variants of a variant-coded label go into one
//! instance's `SW-INSTANCE-PROPS-VARIANTS`. Numbers are the shortest decimal that reads back
//! to the same f64.

use super::read::PROVENANCE_GID;
use crate::dcm::{Dcm, Entry, EntryKind};
use crate::{Calibration, FILTERS, SCALARS};
use std::fmt::Write as _;

/// The DOCTYPE the ASAM schema names; INCA expects it.
const DOCTYPE: &str = "<!DOCTYPE MSRSW PUBLIC \"-//ASAM//DTD CALIBRATION DATA FORMAT:V2.0.0:LAI:IAI:XML:CDF200.XSD//EN\" \"cdf_v2.0.0.sl.dtd\">";

/// Text escaped for XML content and attributes.
pub(crate) fn xml(s: &str) -> String {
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

/// The category an entry is written with: as read, else its kind's.
fn category(e: &Entry) -> &str {
    e.category.as_deref().unwrap_or(e.kind.cdf_category())
}

/// An axis's category: as read, else what the entry's kind says of it.
fn axis_category<'a>(e: &Entry, read: &'a Option<String>, shared: bool) -> &'a str {
    match read {
        Some(c) => c,
        None if shared
            || matches!(
                e.kind,
                EntryKind::Gruppenkennlinie | EntryKind::Gruppenkennfeld
            ) =>
        {
            "COM_AXIS"
        }
        None if matches!(e.kind, EntryKind::Festkennlinie | EntryKind::Festkennfeld) => "FIX_AXIS",
        None => "STD_AXIS",
    }
}

/// Numbers (or texts) at `pad`, one per line, grouped in rows of `row` when there are
/// several rows.
fn leaves(s: &mut String, pad: &str, numbers: &[f64], texts: &[String], row: usize, rows: usize) {
    let leaf = |s: &mut String, pad: &str, i: usize| {
        if let Some(v) = numbers.get(i) {
            let _ = writeln!(s, "{pad}<V>{v:?}</V>");
        } else if let Some(t) = texts.get(i) {
            let _ = writeln!(s, "{pad}<VT>{}</VT>", xml(t));
        }
    };
    let count = numbers.len().max(texts.len());
    if rows > 1 && row * rows == count {
        for r in 0..rows {
            let _ = writeln!(s, "{pad}<VG>");
            for i in r * row..(r + 1) * row {
                leaf(s, &format!("{pad}  "), i);
            }
            let _ = writeln!(s, "{pad}</VG>");
        }
    } else {
        for i in 0..count {
            leaf(s, pad, i);
        }
    }
}

/// An entry's `SW-VALUE-CONT` and `SW-AXIS-CONTS` at `pad`.
fn conts(s: &mut String, pad: &str, e: &Entry) {
    let axis_only = e.kind == EntryKind::Stuetzstellenverteilung;
    let (values, texts) = if axis_only {
        (&e.x, &e.x_texts)
    } else {
        (&e.values, &e.texts)
    };
    let _ = writeln!(s, "{pad}<SW-VALUE-CONT>");
    if let Some(u) = &e.unit {
        let _ = writeln!(
            s,
            "{pad}  <UNIT-DISPLAY-NAME xml:space=\"preserve\">{}</UNIT-DISPLAY-NAME>",
            xml(u)
        );
    }
    let (nx, ny) = e.size;
    if e.kind == EntryKind::Festwerteblock {
        let _ = write!(s, "{pad}  <SW-ARRAYSIZE>\n{pad}    <V>{nx}</V>\n");
        if ny > 1 {
            let _ = writeln!(s, "{pad}    <V>{ny}</V>");
        }
        let _ = writeln!(s, "{pad}  </SW-ARRAYSIZE>");
    }
    let _ = writeln!(s, "{pad}  <SW-VALUES-PHYS>");
    leaves(s, &format!("{pad}    "), values, texts, nx, ny);
    let _ = write!(s, "{pad}  </SW-VALUES-PHYS>\n{pad}</SW-VALUE-CONT>\n");
    axis_conts(s, pad, e);
}

/// An entry's `SW-AXIS-CONTS` at `pad`, where it has axes.
fn axis_conts(s: &mut String, pad: &str, e: &Entry) {
    let axis_only = e.kind == EntryKind::Stuetzstellenverteilung;
    // An axis is written where the entry has one: points, texts, a reference, a category or
    // a unit (a curve read without SW-AXIS-CONTS gets none back: the `cdfx_read` fuzz target).
    let present =
        |p: &[f64], t: &[String], r: &Option<String>, c: &Option<String>, u: &Option<String>| {
            !p.is_empty() || !t.is_empty() || r.is_some() || c.is_some() || u.is_some()
        };
    let x = present(
        &e.x,
        &e.x_texts,
        &e.x_distribution,
        &e.x_category,
        &e.unit_x,
    );
    let y = present(
        &e.y,
        &e.y_texts,
        &e.y_distribution,
        &e.y_category,
        &e.unit_y,
    );
    if !(x || y || !e.more_axes.is_empty()) || (axis_only && e.more_axes.is_empty()) {
        return;
    }
    let _ = writeln!(s, "{pad}<SW-AXIS-CONTS>");
    let mut axis = |cat: &Option<String>,
                    unit: &Option<String>,
                    shared: &Option<String>,
                    x: &[f64],
                    t: &[String]| {
        let _ = writeln!(s, "{pad}  <SW-AXIS-CONT>");
        // An axis read without a category keeps none; one of a DCM's entry gets its kind's.
        if cat.is_some() || e.category.is_none() {
            let _ = writeln!(
                s,
                "{pad}    <CATEGORY>{}</CATEGORY>",
                xml(axis_category(e, cat, shared.is_some()))
            );
        }
        if let Some(u) = unit {
            let _ = writeln!(
                s,
                "{pad}    <UNIT-DISPLAY-NAME xml:space=\"preserve\">{}</UNIT-DISPLAY-NAME>",
                xml(u)
            );
        }
        if let Some(r) = shared {
            let _ = writeln!(s, "{pad}    <SW-INSTANCE-REF>{}</SW-INSTANCE-REF>", xml(r));
        }
        if !x.is_empty() || !t.is_empty() {
            let _ = writeln!(s, "{pad}    <SW-VALUES-PHYS>");
            leaves(s, &format!("{pad}      "), x, t, 0, 1);
            let _ = writeln!(s, "{pad}    </SW-VALUES-PHYS>");
        }
        let _ = writeln!(s, "{pad}  </SW-AXIS-CONT>");
    };
    // A shared axis's own points are its values: only its further axes go here.
    if !axis_only {
        axis(
            &e.x_category,
            &e.unit_x,
            &e.x_distribution,
            &e.x,
            &e.x_texts,
        );
    }
    if !axis_only && (e.kind.is_map() || !e.more_axes.is_empty() || y) {
        axis(
            &e.y_category,
            &e.unit_y,
            &e.y_distribution,
            &e.y,
            &e.y_texts,
        );
    }
    for a in &e.more_axes {
        axis(&a.category, &a.unit, &a.reference, &a.points, &a.texts);
    }
    let _ = writeln!(s, "{pad}</SW-AXIS-CONTS>");
}

/// One `SW-INSTANCE` for a label: `variants` are its entries (one unless it is
/// variant-coded), all of one name.
fn instance(s: &mut String, variants: &[&Entry]) {
    let e = variants[0];
    let _ = writeln!(
        s,
        "          <SW-INSTANCE>\n            <SHORT-NAME>{}</SHORT-NAME>",
        xml(&e.name)
    );
    for (tag, v) in [
        ("LONG-NAME", &e.long_name),
        ("DISPLAY-NAME", &e.display_name),
    ] {
        if let Some(v) = v {
            let _ = writeln!(s, "            <{tag}>{}</{tag}>", xml(v));
        }
    }
    let _ = writeln!(s, "            <CATEGORY>{}</CATEGORY>", xml(category(e)));
    if let Some(f) = e.functions.first() {
        let _ = writeln!(s, "            <SW-FEATURE-REF>{}</SW-FEATURE-REF>", xml(f));
    }
    if variants.len() == 1 && e.variants.is_empty() {
        conts(s, "            ", e);
    } else {
        s.push_str("            <SW-INSTANCE-PROPS-VARIANTS>\n");
        for v in variants {
            s.push_str("              <SW-INSTANCE-PROPS-VARIANT>\n");
            if !v.variants.is_empty() {
                s.push_str("                <SW-VCD-CRITERION-VALUES>\n");
                for c in &v.variants {
                    let (r, t) = c.split_once('=').unwrap_or((c, ""));
                    let _ = writeln!(
                        s,
                        "                  <SW-VCD-CRITERION-VALUE>\n                    <SW-VCD-CRITERION-REF>{}</SW-VCD-CRITERION-REF>\n                    <VT>{}</VT>\n                  </SW-VCD-CRITERION-VALUE>",
                        xml(r.trim()),
                        xml(t.trim())
                    );
                }
                s.push_str("                </SW-VCD-CRITERION-VALUES>\n");
            }
            conts(s, "                ", v);
            s.push_str("              </SW-INSTANCE-PROPS-VARIANT>\n");
        }
        s.push_str("            </SW-INSTANCE-PROPS-VARIANTS>\n");
    }
    s.push_str("          </SW-INSTANCE>\n");
}

/// The instances of `entries`, the variants of one label together, in file order.
pub(crate) fn instances(s: &mut String, entries: &[&Entry]) {
    let mut at = 0;
    while at < entries.len() {
        let end = at
            + entries[at..]
                .iter()
                .take_while(|e| e.name == entries[at].name)
                .count();
        instance(s, &entries[at..end]);
        at = end;
    }
}

/// The document around the trees: `trees` are (name, category, instances' text).
fn document(name: &str, trees: &[(String, &str, String)], sdgs: &str) -> String {
    let mut s = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{DOCTYPE}\n<MSRSW>\n  <SHORT-NAME>{}</SHORT-NAME>\n  <CATEGORY>CDF20</CATEGORY>\n  <SW-SYSTEMS>\n",
        xml(name)
    );
    for (tree, category, body) in trees {
        let _ = write!(
            s,
            "    <SW-SYSTEM>\n      <SHORT-NAME>{0}</SHORT-NAME>\n      <SW-INSTANCE-SPEC>\n        <SW-INSTANCE-TREE>\n          <SHORT-NAME>{0}</SHORT-NAME>\n          <CATEGORY>{category}</CATEGORY>\n{body}        </SW-INSTANCE-TREE>\n      </SW-INSTANCE-SPEC>\n    </SW-SYSTEM>\n",
            xml(tree)
        );
    }
    s.push_str("  </SW-SYSTEMS>\n");
    s.push_str(sdgs);
    s.push_str("</MSRSW>\n");
    s
}

/// Writes any entries as CDFX: one `SW-SYSTEM` per tree they were read from (`group`; those
/// of a DCM in one named `name`), so that [`super::parse_cdfx`] of it gives the same
/// entries, axes, texts and variants (but their lines and spans). The functions of the
/// `FUNKTIONEN` block are the first tree's `SW-CS-COLLECTIONS`.
pub fn write_cdfx(dcm: &Dcm, name: &str) -> String {
    let mut trees: Vec<(String, Vec<&Entry>)> = Vec::new();
    for e in &dcm.entries {
        let g = e.group.as_deref().unwrap_or(name);
        match trees.iter_mut().find(|(t, _)| t == g) {
            Some((_, v)) => v.push(e),
            None => trees.push((g.to_string(), vec![e])),
        }
    }
    let mut out = Vec::new();
    for (i, (tree, entries)) in trees.into_iter().enumerate() {
        let mut body = String::new();
        if i == 0 && !dcm.functions.is_empty() {
            body.push_str("          <SW-CS-COLLECTIONS>\n");
            for f in &dcm.functions {
                let _ = writeln!(
                    body,
                    "            <SW-CS-COLLECTION>\n              <CATEGORY>FEATURE</CATEGORY>\n              <SW-FEATURE-REF>{}</SW-FEATURE-REF>",
                    xml(&f.name)
                );
                if !f.version.is_empty() {
                    let _ = writeln!(
                        body,
                        "              <REVISION>{}</REVISION>",
                        xml(&f.version)
                    );
                }
                body.push_str("            </SW-CS-COLLECTION>\n");
            }
            body.push_str("          </SW-CS-COLLECTIONS>\n");
        }
        let vcd = entries.iter().any(|e| !e.variants.is_empty());
        instances(&mut body, &entries);
        out.push((tree, if vcd { "VCD" } else { "NO_VCD" }, body));
    }
    document(name, &out, "")
}

/// Writes a calibration as CDFX with the same values as [`crate::to_dcm`]: scalars as the
/// shortest decimal that reads back to the same f64, coefficients to the same f32; the
/// provenance in the `MSRSW`'s own `SDGS` (CDF 2.0 allows no `ADMIN-DATA` there).
pub fn to_cdfx(c: &Calibration) -> String {
    let p = &c.provenance;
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
    let entry = |e: Entry, long: String, unit: &str| Entry {
        long_name: Some(long),
        unit: Some(unit.to_string()),
        ..e
    };
    let mut entries = Vec::new();
    for (name, unit, long, get, _) in SCALARS {
        entries.push(entry(
            Entry::scalar(p.label(name), get(c)),
            long.into(),
            unit,
        ));
    }
    for (stem, long, get, _) in FILTERS {
        let f = get(&c.coefficients);
        // The f64 nearest the f32's shortest decimal, so that it prints as that decimal.
        let wide = |v: &f32| format!("{v:?}").parse::<f64>().expect("an f32's decimal");
        let b = f.b.iter().map(wide).collect();
        let a = f.a.iter().map(wide).collect();
        let b_name = p.label(&format!("{stem}_B")).to_string();
        let a_name = p.label(&format!("{stem}_A")).to_string();
        entries.push(entry(
            Entry::block(b_name, b),
            format!("{long} numerator B0 B1 B2"),
            "-",
        ));
        entries.push(entry(
            Entry::block(a_name, a),
            format!("{long} denominator A1 A2"),
            "-",
        ));
    }
    let mut body = String::new();
    instances(&mut body, &entries.iter().collect::<Vec<_>>());
    document("VIBCTL", &[("VIBCTL".into(), "NO_VCD", body)], &sdgs)
}
