//! The check against the ECU's description (ASAM MCD-2 MC, `.a2l`): a calibration is only
//! usable when every label it writes is a `CHARACTERISTIC` of the ECU with the right kind and
//! size, and every value lies inside the characteristic's `LOWER_LIMIT … UPPER_LIMIT`.
//! Without this check the user finds out in INCA, after the fact.
//!
//! The A2L is parsed by `a2lfile` (maintained, reads the 1.71 standard including the A2ML and
//! `IF_DATA` blocks real ECU descriptions carry, keeps each object's line). The labels
//! checked are the ones [`crate::to_dcm`] writes, after the name map of the provenance, with
//! the values exactly as written (f32 coefficients included), so that what is checked is
//! what is flashed.

use crate::dcm::EntryKind;
use crate::{CalibError, Calibration, Result};
use a2lfile::{A2lObject, A2lObjectName, CharacteristicType};
use std::collections::BTreeMap;

/// What the check needs of one `CHARACTERISTIC`.
#[derive(Debug, Clone, PartialEq)]
pub struct Characteristic {
    /// The A2L type: `VALUE`, `VAL_BLK`, `CURVE`, …
    pub kind: String,
    /// The number of values (1 for `VALUE`; `NUMBER` or the product of `MATRIX_DIM` for
    /// `VAL_BLK`).
    pub values: usize,
    pub lower: f64,
    pub upper: f64,
    /// The line of its `/begin CHARACTERISTIC`.
    pub line: u32,
}

/// The characteristics of an A2L file, by name.
#[derive(Debug, Clone, PartialEq)]
pub struct A2l {
    /// The file, for messages.
    pub origin: String,
    pub characteristics: BTreeMap<String, Characteristic>,
}

fn kind_name(t: &CharacteristicType) -> &'static str {
    match t {
        CharacteristicType::Ascii => "ASCII",
        CharacteristicType::Curve => "CURVE",
        CharacteristicType::Map => "MAP",
        CharacteristicType::Cuboid => "CUBOID",
        CharacteristicType::Cube4 => "CUBE_4",
        CharacteristicType::Cube5 => "CUBE_5",
        CharacteristicType::ValBlk => "VAL_BLK",
        CharacteristicType::Value => "VALUE",
    }
}

/// Parses A2L text. `origin` names the file in errors; a syntax error gives a2lfile's
/// message, which names the line.
pub fn parse_a2l(text: &str, origin: &str) -> Result<A2l> {
    let (file, _warnings) =
        a2lfile::load_from_string(text, None, false).map_err(|e| CalibError::Content {
            origin: origin.to_string(),
            message: format!("not a readable A2L file: {e}"),
        })?;
    Ok(from_a2l_file(&file, origin))
}

/// The characteristics of a loaded A2L (`a2lfile::load` reads a file with its `/include`s,
/// relative to the including file, in the encoding it was written in): its
/// `CHARACTERISTIC`s, and those its A2L 1.7 `INSTANCE`s make (`Instance`).
pub fn from_a2l_file(file: &a2lfile::A2lFile, origin: &str) -> A2l {
    let mut characteristics = BTreeMap::new();
    for module in file.project.module.iter() {
        for c in module.characteristic.iter() {
            let values = count(
                &c.characteristic_type,
                c.matrix_dim.as_ref(),
                c.number.as_ref(),
            );
            characteristics.insert(
                c.get_name().to_string(),
                Characteristic {
                    kind: kind_name(&c.characteristic_type).into(),
                    values,
                    lower: c.lower_limit,
                    upper: c.upper_limit,
                    line: c.get_line(),
                },
            );
        }
        for i in module.instance.iter() {
            let at = Instance {
                module,
                line: i.get_line(),
            };
            for index in indices(i.matrix_dim.as_ref()) {
                let name = format!("{}{index}", i.get_name());
                at.add(&name, &i.type_ref, 0, &mut characteristics);
            }
        }
    }
    A2l {
        origin: origin.to_string(),
        characteristics,
    }
}

/// The number of values of a characteristic of `kind` with `matrix_dim` or `number`.
fn count(
    kind: &CharacteristicType,
    matrix_dim: Option<&a2lfile::MatrixDim>,
    number: Option<&a2lfile::Number>,
) -> usize {
    match kind {
        CharacteristicType::Value => 1,
        _ => match (matrix_dim, number) {
            (Some(m), _) => m.dim_list.iter().map(|&d| usize::from(d)).product(),
            (None, Some(n)) => usize::from(n.number),
            (None, None) => 0,
        },
    }
}

/// How deep structures may nest in an instance: deeper is taken for a cycle.
const MAX_NESTING: usize = 16;

/// The most elements an array instance or component is unfolded into: a larger one
/// (XCPlite's point cloud has `MATRIX_DIM 1000` of a measurement structure) is not a
/// calibration label's, and unfolding it would only cost.
const MAX_ELEMENTS: usize = 4096;

/// The index suffixes of an array of `matrix_dim` (`[0]`, … or `[i][j]`, row-major, as
/// INCA and CANape name the elements); `[""]` for no array, none for one too large.
fn indices(matrix_dim: Option<&a2lfile::MatrixDim>) -> Vec<String> {
    let Some(m) = matrix_dim else {
        return vec![String::new()];
    };
    let dims: Vec<usize> = m.dim_list.iter().map(|&d| usize::from(d)).collect();
    if dims.iter().product::<usize>() > MAX_ELEMENTS {
        return Vec::new();
    }
    dims.iter().fold(vec![String::new()], |acc, &d| {
        acc.iter()
            .flat_map(|p| (0..d).map(move |i| format!("{p}[{i}]")))
            .collect()
    })
}

/// An A2L 1.7 `INSTANCE` being unfolded into the characteristics its type makes: of a
/// `TYPEDEF_CHARACTERISTIC` one named as the instance, of a `TYPEDEF_STRUCTURE` one per
/// component that is (or holds) a characteristic, named `instance.component` as INCA and
/// CANape list them. An instance or component that is an array (`MATRIX_DIM`) makes one
/// per element, `instance[i].component[j]` (a dual-motor ECU's `vibctl[1].K`), up to
/// `MAX_ELEMENTS`; measurement components make none. `line` is the instance's.
///
/// Seen in XCPlite's A2L files (`data-samples/ecu-files/a2l/`): what `hello_xcp` declares
/// as `CHARACTERISTIC params.counter_max`, `c_demo` declares as a component of `params_t`
/// with `INSTANCE params`; 42 characteristics of four files are instances' (their
/// `instances.toml`). A name a file declares twice is taken at its first.
struct Instance<'a> {
    module: &'a a2lfile::Module,
    line: u32,
}

impl Instance<'_> {
    fn add(
        &self,
        name: &str,
        type_ref: &str,
        depth: usize,
        out: &mut BTreeMap<String, Characteristic>,
    ) {
        if depth > MAX_NESTING || out.contains_key(name) {
            return;
        }
        if let Some(t) = self.module.typedef_characteristic.get(type_ref) {
            let values = count(
                &t.characteristic_type,
                t.matrix_dim.as_ref(),
                t.number.as_ref(),
            );
            out.insert(
                name.to_string(),
                Characteristic {
                    kind: kind_name(&t.characteristic_type).into(),
                    values,
                    lower: t.lower_limit,
                    upper: t.upper_limit,
                    line: self.line,
                },
            );
        } else if let Some(s) = self.module.typedef_structure.get(type_ref) {
            for c in s.structure_component.iter() {
                for index in indices(c.matrix_dim.as_ref()) {
                    let inner = format!("{name}.{}{index}", c.get_name());
                    self.add(&inner, &c.component_type, depth + 1, out);
                }
            }
        }
    }
}

/// Checks every label the calibration writes against the A2L. All problems are listed in
/// one error, each naming the label, the A2L line and the limit or size that was wrong.
pub fn check_a2l(a2l: &A2l, c: &Calibration) -> Result<()> {
    let written = crate::parse_dcm(&crate::to_dcm(c), "calibration")?;
    let mut problems = Vec::new();
    for e in &written.entries {
        let Some(ch) = a2l.characteristics.get(&e.name) else {
            problems.push(format!(
                "label `{}` is not a CHARACTERISTIC of {} (map it to the ECU's name in [calibration.labels])",
                e.name, a2l.origin
            ));
            continue;
        };
        let (want_kind, n) = match e.kind {
            EntryKind::Festwert => ("VALUE", 1),
            EntryKind::Festwerteblock => ("VAL_BLK", e.values.len()),
            other => (a2l_kind(other), e.values.len()),
        };
        if ch.kind != want_kind {
            problems.push(format!(
                "label `{}`: {} line {} declares a {}, sandvib writes a {want_kind}",
                e.name, a2l.origin, ch.line, ch.kind
            ));
            continue;
        }
        if ch.values != n {
            problems.push(format!(
                "label `{}`: {} line {} declares {} value(s), sandvib writes {n}",
                e.name, a2l.origin, ch.line, ch.values
            ));
            continue;
        }
        for (i, v) in e.values.iter().enumerate() {
            if !(ch.lower..=ch.upper).contains(v) {
                let at = if n > 1 {
                    format!(" (value {} of {n})", i + 1)
                } else {
                    String::new()
                };
                problems.push(format!(
                    "label `{}`{at} = {v:e} is outside LOWER_LIMIT {:e} … UPPER_LIMIT {:e} ({} line {})",
                    e.name, ch.lower, ch.upper, a2l.origin, ch.line
                ));
            }
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(CalibError::Refused {
            origin: a2l.origin.clone(),
            problems,
        })
    }
}

/// The A2L `CHARACTERISTIC` type of a DCM entry kind.
fn a2l_kind(k: EntryKind) -> &'static str {
    match k {
        EntryKind::Festwert => "VALUE",
        EntryKind::Festwerteblock => "VAL_BLK",
        EntryKind::Kennlinie | EntryKind::Festkennlinie | EntryKind::Gruppenkennlinie => "CURVE",
        EntryKind::Kennfeld | EntryKind::Festkennfeld | EntryKind::Gruppenkennfeld => "MAP",
        EntryKind::Stuetzstellenverteilung => "AXIS_PTS",
        EntryKind::Textstring => "ASCII",
    }
}

/// The labels sandvib writes, by its own names (for a name map's keys to be checked).
pub fn own_labels() -> Vec<String> {
    let mut v: Vec<String> = crate::SCALARS.iter().map(|s| s.0.to_string()).collect();
    for (stem, ..) in crate::FILTERS {
        v.push(format!("{stem}_B"));
        v.push(format!("{stem}_A"));
    }
    v
}
