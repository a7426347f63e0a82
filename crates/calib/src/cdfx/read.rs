//! The CDF 2.0 reader: every `SW-INSTANCE` of every `SW-INSTANCE-TREE` into [`Entry`]s, the
//! same value model a DCM is read into.
//!
//! Where the values are: in the instance's own `SW-VALUE-CONT` / `SW-AXIS-CONTS`, or once per
//! variant in `SW-INSTANCE-PROPS-VARIANTS / SW-INSTANCE-PROPS-VARIANT` (INCA's and the ASAM
//! demo's layout), each variant an entry with its `SW-VCD-CRITERION-VALUES` as its
//! `variants` (`CRITERION=VALUE`, as a DCM's `VAR` line says it). Categories: `VALUE`,
//! `DEPENDENT_VALUE` (and the demo's `DEPEDNDENT_VALUE`), `BOOLEAN` → a `FESTWERT`; `ASCII`
//! → a `TEXTSTRING`; `VAL_BLK`, `VALUE_ARRAY` → a `FESTWERTEBLOCK` (`n @ m` from
//! `SW-ARRAYSIZE` or the value groups); `CURVE`, `CURVE_AXIS` → a curve and `MAP` → a map,
//! fixed (`FIX_AXIS`), grouped (an axis that is an `SW-INSTANCE-REF`: `COM_AXIS`,
//! `CURVE_AXIS`, `RES_AXIS`) or with their own axes (`STD_AXIS`); `COM_AXIS`, `RES_AXIS` → a
//! `STUETZSTELLENVERTEILUNG`. Any other category with values (`CUBOID`, a category a tool
//! made up) is kept as a block with its category and all its axes (a cuboid's third in
//! `more_axes`), so that it is written back as read. Text
//! values (`VT`) are kept as texts, exactly as written (no trimming: an `ASCII` label's
//! trailing spaces are its value). A `STRUCTURE`'s member instances (nested `SW-INSTANCE`,
//! named or `SW-ARRAY-INDEX`ed) are entries named `PARENT.MEMBER` / `PARENT[i]`.
//!
//! Refused, with the line: XML that is not well formed, a root that is not `MSRSW`, an
//! instance without a name, a number that is not one, numbers and texts mixed in one
//! value, a count that disagrees with `SW-ARRAYSIZE` or with an axis given inline, a label
//! (or one variant of it) twice.

use crate::dcm::{Axis, Dcm, Entry, EntryKind, Function};
use crate::{CalibError, Result};
use roxmltree::Node;
use std::collections::HashSet;

/// The `SDG` that carries sandvib's provenance.
pub(crate) const PROVENANCE_GID: &str = "sandvib-provenance";

/// The first child element named `name`.
fn child<'a, 'i>(n: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name(name))
}

/// An element's text, trimmed (names, numbers, units).
fn text_of(n: Node) -> String {
    raw_text(n).trim().to_string()
}

/// An element's text as written (a `VT`).
fn raw_text(n: Node) -> String {
    n.descendants()
        .filter(|d| d.is_text())
        .filter_map(|d| d.text())
        .collect()
}

/// The numbers or texts of one `SW-VALUES-PHYS`, and the leaf count of each top-level `VG`.
#[derive(Default)]
struct Values {
    numbers: Vec<f64>,
    texts: Vec<String>,
    rows: Vec<usize>,
}

/// The document and the file's name, for lines and messages.
struct Reader<'a> {
    /// The byte offset of each line's start.
    line_starts: Vec<usize>,
    origin: &'a str,
    dcm: Dcm,
    keys: HashSet<String>,
}

impl Reader<'_> {
    /// The 1-based line of a node: a binary search in the line starts (roxmltree's
    /// `text_pos_at` counts from the start of the text on every call, which made a
    /// 50 000-label file take minutes).
    fn line(&self, n: Node) -> usize {
        self.line_starts.partition_point(|&s| s <= n.range().start)
    }

    fn err(&self, n: Node, message: String) -> CalibError {
        CalibError::Syntax {
            origin: self.origin.to_string(),
            line: self.line(n),
            message,
        }
    }

    /// The leaves of a `SW-VALUES-PHYS` (or of a `VG` in it), in document order.
    fn leaves(&self, n: Node, name: &str, out: &mut Values, top: bool) -> Result<()> {
        for v in n.children().filter(Node::is_element) {
            match v.tag_name().name() {
                "V" => {
                    let t = text_of(v);
                    let x: f64 = t.parse().map_err(|_| {
                        self.err(v, format!("`{name}`: value `{t}` is not a number"))
                    })?;
                    if !x.is_finite() {
                        return Err(self.err(v, format!("`{name}`: value `{t}` is not finite")));
                    }
                    out.numbers.push(x);
                }
                "VT" => out.texts.push(raw_text(v)),
                "VG" => {
                    let before = out.numbers.len() + out.texts.len();
                    self.leaves(v, name, out, false)?;
                    if top {
                        out.rows.push(out.numbers.len() + out.texts.len() - before);
                    }
                }
                // A VG's LABEL names its row; it is not a value.
                _ => {}
            }
        }
        if !out.numbers.is_empty() && !out.texts.is_empty() {
            return Err(self.err(
                n,
                format!("`{name}`: numbers (V) and texts (VT) mixed in one value"),
            ));
        }
        Ok(())
    }

    fn values(&self, phys: Option<Node>, name: &str) -> Result<Values> {
        let mut v = Values::default();
        if let Some(p) = phys {
            self.leaves(p, name, &mut v, true)?;
        }
        Ok(v)
    }

    /// The counts of an `SW-ARRAYSIZE`.
    fn array_size(&self, size: Node, name: &str) -> Result<Vec<usize>> {
        size.children()
            .filter(|c| c.has_tag_name("V"))
            .map(|c| text_of(c).parse::<usize>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| self.err(size, format!("`{name}`: SW-ARRAYSIZE is not a count")))
    }

    /// `e`'s values and size from the `SW-VALUE-CONT` of `holder` (an instance or a variant).
    fn value_cont(&self, holder: Node, e: &mut Entry) -> Result<()> {
        let Some(cont) = child(holder, "SW-VALUE-CONT") else {
            // No values: the size of an empty one, as `write_cdfx` writes it back (found by
            // the `cdfx_read` fuzz target: a variant with axes but no SW-VALUE-CONT read as
            // 0 × 0, written with SW-ARRAYSIZE 0, read back as 0 × 1).
            e.size = (0, 1);
            return Ok(());
        };
        e.unit = child(cont, "UNIT-DISPLAY-NAME").map(text_of);
        let v = self.values(child(cont, "SW-VALUES-PHYS"), &e.name)?;
        let count = v.numbers.len() + v.texts.len();
        e.size = match v.rows.first() {
            Some(&n) if v.rows.iter().all(|&r| r == n) && n * v.rows.len() == count => {
                (n, v.rows.len())
            }
            _ => (count, 1),
        };
        if let Some(size) = child(cont, "SW-ARRAYSIZE") {
            let declared = self.array_size(size, &e.name)?;
            let n: usize = declared.iter().product();
            // The count is of values, or (the ASAM CDF 2.1 demo's RES_AXIS: 7 groups of an
            // axis point and its rescale value) of value groups.
            let of_groups = n == v.rows.len() && n > 0;
            if declared.is_empty() || (n != count && !of_groups) {
                return Err(self.err(
                    size,
                    format!(
                        "`{}`: SW-ARRAYSIZE says {n} values, SW-VALUES-PHYS has {count}",
                        e.name
                    ),
                ));
            }
            if !of_groups || n == count {
                e.size = (declared[0], declared[1..].iter().product());
            }
        }
        e.values = v.numbers;
        e.texts = v.texts;
        Ok(())
    }

    /// `e`'s axes from the `SW-AXIS-CONTS` of `holder`: x, then y.
    fn axis_conts(&self, holder: Node, e: &mut Entry) -> Result<()> {
        let Some(conts) = child(holder, "SW-AXIS-CONTS") else {
            return Ok(());
        };
        let axes: Vec<Node> = conts
            .children()
            .filter(|c| c.has_tag_name("SW-AXIS-CONT"))
            .collect();
        for (i, axis) in axes.into_iter().enumerate() {
            let v = self.values(child(axis, "SW-VALUES-PHYS"), &e.name)?;
            let reference = child(axis, "SW-INSTANCE-REF").map(text_of);
            let category = child(axis, "CATEGORY").map(text_of);
            let unit = child(axis, "UNIT-DISPLAY-NAME").map(text_of);
            if i == 0 {
                (e.x, e.x_texts, e.x_category, e.unit_x) = (v.numbers, v.texts, category, unit);
                e.x_distribution = reference;
            } else if i == 1 {
                (e.y, e.y_texts, e.y_category, e.unit_y) = (v.numbers, v.texts, category, unit);
                e.y_distribution = reference;
            } else {
                e.more_axes.push(Axis {
                    category,
                    unit,
                    reference,
                    points: v.numbers,
                    texts: v.texts,
                });
            }
        }
        Ok(())
    }

    /// The kind the category and axes make, and the axis counts checked against the values.
    fn kind(&self, at: Node, e: &mut Entry) -> Result<()> {
        let category = e.category.clone().unwrap_or_default();
        let fixed = [&e.x_category, &e.y_category]
            .iter()
            .any(|c| c.as_deref() == Some("FIX_AXIS"));
        let shared = |c: &Option<String>| {
            matches!(c.as_deref(), Some("COM_AXIS" | "CURVE_AXIS" | "RES_AXIS"))
        };
        let grouped = e.x_distribution.is_some()
            || e.y_distribution.is_some()
            || shared(&e.x_category)
            || shared(&e.y_category);
        e.kind = match category.as_str() {
            "VALUE" | "BOOLEAN" | "DEPENDENT_VALUE" | "DEPEDNDENT_VALUE" => EntryKind::Festwert,
            "ASCII" => EntryKind::Textstring,
            "CURVE" | "CURVE_AXIS" if grouped => EntryKind::Gruppenkennlinie,
            "CURVE" | "CURVE_AXIS" if fixed => EntryKind::Festkennlinie,
            "CURVE" | "CURVE_AXIS" => EntryKind::Kennlinie,
            "MAP" if grouped => EntryKind::Gruppenkennfeld,
            "MAP" if fixed => EntryKind::Festkennfeld,
            "MAP" => EntryKind::Kennfeld,
            "COM_AXIS" | "RES_AXIS" => EntryKind::Stuetzstellenverteilung,
            _ => EntryKind::Festwerteblock,
        };
        // An instance without a category has the one its kind implies, as it is written
        // back (found by the `cdfx_read` fuzz target).
        if e.category.is_none() {
            e.category = Some(e.kind.cdf_category().to_string());
        }
        let count = e.values.len() + e.texts.len();
        match e.kind {
            EntryKind::Festwert | EntryKind::Textstring if count != 1 => {
                let phys = child(at, "SW-VALUE-CONT").and_then(|c| child(c, "SW-VALUES-PHYS"));
                return Err(self.err(
                    phys.unwrap_or(at),
                    format!("`{}` is a {category} with {count} values, not 1", e.name),
                ));
            }
            EntryKind::Festwert | EntryKind::Textstring => e.size = (1, 1),
            // A shared axis's points are its values; axes of its own (a file may give it
            // some: found by the `cdfx_read` fuzz target) are kept after them.
            EntryKind::Stuetzstellenverteilung => {
                let own = [
                    Axis {
                        category: e.x_category.take(),
                        unit: e.unit_x.take(),
                        reference: e.x_distribution.take(),
                        points: std::mem::take(&mut e.x),
                        texts: std::mem::take(&mut e.x_texts),
                    },
                    Axis {
                        category: e.y_category.take(),
                        unit: e.unit_y.take(),
                        reference: e.y_distribution.take(),
                        points: std::mem::take(&mut e.y),
                        texts: std::mem::take(&mut e.y_texts),
                    },
                ];
                let kept: Vec<Axis> = own.into_iter().filter(|a| *a != Axis::default()).collect();
                e.more_axes.splice(0..0, kept);
                e.x = std::mem::take(&mut e.values);
                e.x_texts = std::mem::take(&mut e.texts);
                e.size = (count, 1);
            }
            k if k.is_map() => {
                // Values without value groups: the rows from the x axis given inline.
                let nx = e.x.len().max(e.x_texts.len());
                if e.size.1 == 1 && nx > 0 && count.is_multiple_of(nx) {
                    e.size = (nx, count / nx);
                }
                self.axis_counts(at, e)?;
            }
            EntryKind::Festwerteblock => {}
            _ => {
                e.size = (count, 1);
                self.axis_counts(at, e)?;
            }
        }
        Ok(())
    }

    /// An axis given inline has as many points as the values have along it.
    fn axis_counts(&self, at: Node, e: &Entry) -> Result<()> {
        let (nx, ny) = e.size;
        for (axis, points, want) in [
            ("x", e.x.len().max(e.x_texts.len()), nx),
            ("y", e.y.len().max(e.y_texts.len()), ny),
        ] {
            if points > 0 && points != want {
                return Err(self.err(
                    at,
                    format!(
                        "`{}`: its {axis} axis has {points} points, its values {want} along it",
                        e.name
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl Reader<'_> {
    /// One `SW-INSTANCE` (named `prefix` + its name when it is a structure's member): an
    /// entry per variant, then its members.
    fn instance(&mut self, inst: Node, prefix: &str, group: &str) -> Result<()> {
        let own = match (child(inst, "SHORT-NAME"), child(inst, "SW-ARRAY-INDEX")) {
            (Some(n), _) => text_of(n),
            (None, Some(i)) => format!("[{}]", text_of(i)),
            (None, None) => String::new(),
        };
        if own.is_empty() {
            return Err(self.err(inst, "SW-INSTANCE without a SHORT-NAME".into()));
        }
        let name = match (prefix.is_empty(), own.starts_with('[')) {
            (true, _) => own,
            (false, true) => format!("{prefix}{own}"),
            (false, false) => format!("{prefix}.{own}"),
        };
        let base = Entry {
            name: name.clone(),
            category: child(inst, "CATEGORY").map(text_of),
            long_name: child(inst, "LONG-NAME").map(text_of),
            display_name: child(inst, "DISPLAY-NAME").map(text_of),
            functions: child(inst, "SW-FEATURE-REF")
                .map(text_of)
                .into_iter()
                .collect(),
            group: Some(group.to_string()),
            line: self.line(inst),
            span: inst.range(),
            ..Entry::default()
        };
        let holders: Vec<Node> = match child(inst, "SW-INSTANCE-PROPS-VARIANTS") {
            Some(vs) => vs
                .children()
                .filter(|c| c.has_tag_name("SW-INSTANCE-PROPS-VARIANT"))
                .collect(),
            None if child(inst, "SW-VALUE-CONT").is_some()
                || child(inst, "SW-AXIS-CONTS").is_some() =>
            {
                vec![inst]
            }
            // A structure: its members hold the values.
            None => vec![],
        };
        for h in holders {
            let mut e = base.clone();
            e.line = self.line(h);
            e.variants = criteria(h);
            self.value_cont(h, &mut e)?;
            self.axis_conts(h, &mut e)?;
            self.kind(h, &mut e)?;
            if !self.keys.insert(e.key()) {
                return Err(self.err(h, format!("`{}` is defined twice", e.key())));
            }
            self.dcm.entries.push(e);
        }
        for member in inst.children().filter(|c| c.has_tag_name("SW-INSTANCE")) {
            self.instance(member, &name, group)?;
        }
        Ok(())
    }
}

/// A variant's `SW-VCD-CRITERION-VALUES` as `CRITERION=VALUE`.
fn criteria(variant: Node) -> Vec<String> {
    child(variant, "SW-VCD-CRITERION-VALUES")
        .into_iter()
        .flat_map(|c| {
            c.children()
                .filter(|v| v.has_tag_name("SW-VCD-CRITERION-VALUE"))
        })
        .map(|v| {
            let r = child(v, "SW-VCD-CRITERION-REF")
                .map(text_of)
                .unwrap_or_default();
            let t = child(v, "VT").map(text_of).unwrap_or_default();
            format!("{r}={t}")
        })
        .collect()
}

/// sandvib's provenance (`SDG GID="sandvib-provenance"`, in the `MSRSW`'s `SDGS` or, as
/// sandvib wrote it before, in `ADMIN-DATA`) as the comment lines `to_dcm` writes, so that
/// one reader of provenance serves both formats.
fn provenance(root: Node) -> Vec<String> {
    root.descendants()
        .filter(|n| n.has_tag_name("SDG") && n.attribute("GID") == Some(PROVENANCE_GID))
        .flat_map(|g| g.children().filter(|c| c.has_tag_name("SD")))
        .map(|sd| {
            let gid = sd.attribute("GID").unwrap_or("");
            let v = text_of(sd);
            if let Some(name) = gid.strip_prefix("log:") {
                format!(" log: {name} sha256={v}")
            } else if let Some(name) = gid.strip_prefix("fit:") {
                format!(" fit: {name} = {v}")
            } else if let Some(name) = gid.strip_prefix("label:") {
                format!(" label: {name} = {v}")
            } else {
                format!(" {gid}: {v}")
            }
        })
        .collect()
}

/// The functions a tree names (`SW-CS-COLLECTION` of category `FEATURE`, with its
/// `REVISION`).
fn functions(tree: Node) -> Vec<Function> {
    tree.descendants()
        .filter(|n| n.has_tag_name("SW-CS-COLLECTION"))
        .filter_map(|c| {
            let name = child(c, "SW-FEATURE-REF").map(text_of)?;
            Some(Function {
                name,
                version: child(c, "REVISION").map(text_of).unwrap_or_default(),
                description: String::new(),
            })
        })
        .collect()
}

/// Parses CDFX text into entries with the line of each `SW-INSTANCE` (of each variant, for
/// a variant-coded label) and the byte range of its element. `origin` names the file in
/// errors.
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
    let line_starts = std::iter::once(0)
        .chain(text.match_indices('\n').map(|(i, _)| i + 1))
        .collect();
    let mut r = Reader {
        line_starts,
        origin,
        dcm: Dcm::default(),
        keys: HashSet::new(),
    };
    let root = doc.root_element();
    if !root.has_tag_name("MSRSW") {
        return Err(r.err(
            root,
            format!(
                "the root element is <{}>, not <MSRSW>: not a CDF 2.0 file",
                root.tag_name().name()
            ),
        ));
    }
    r.dcm.comments = provenance(root);
    for tree in root
        .descendants()
        .filter(|n| n.has_tag_name("SW-INSTANCE-TREE"))
    {
        let group = child(tree, "SHORT-NAME").map(text_of).unwrap_or_default();
        r.dcm.functions.extend(functions(tree));
        for inst in tree.children().filter(|c| c.has_tag_name("SW-INSTANCE")) {
            r.instance(inst, "", &group)?;
        }
    }
    Ok(r.dcm)
}
