//! ECU calibration files: the vibration controller as DCM (`KONSERVIERUNG_FORMAT 2.0`, read
//! by INCA, CANape and similar tools), as ASAM CDF 2.0 (`.cdfx`, [`to_cdfx`], [`from_cdfx`])
//! and as JSON, with provenance (SPEC §8).
//!
//! [`Calibration`] is what sandvib ships: the eq (13) plant values, the band-pass gain, the
//! control period and the four `f32` biquads. [`to_dcm`] and [`from_dcm`] write and read it;
//! [`parse_dcm`] reads any DCM file of other tools (every entry kind, axes, texts,
//! attributes) into entries with line numbers and byte spans, [`write_dcm`] writes one back,
//! [`text::decode`] reads the encodings the tools write, [`diff`] lists what changed
//! between two files, and [`merge::merge`] puts the controller into the ECU's own
//! calibration. This crate does no IO: bytes or text in, text out.

mod a2l;
mod cdfx;
mod dcm;
pub mod merge;
/// Text as ECU tools write it (shared with the CSV reader, so it lives in `sandvib-model`).
pub use sandvib_model::text;

pub use a2l::{A2l, Characteristic, check_a2l, from_a2l_file, own_labels, parse_a2l};
/// The A2L parser, for callers that read an A2L with its includes (`a2lfile::load`).
pub use a2lfile;
pub use cdfx::{from_cdfx, parse_cdfx, to_cdfx, write_cdfx};
pub use dcm::{Axis, Dcm, Entry, EntryKind, Function, parse_dcm, write_dcm, write_entry};

use sandvib_model::control::{BiquadF32, Coefficients, Design};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Everything that can go wrong with a calibration file.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("{origin}:{line}: {message}")]
    Syntax {
        origin: String,
        line: usize,
        message: String,
    },
    #[error("{origin}: {message}")]
    Content { origin: String, message: String },
    /// The ECU description refuses the calibration; one line per problem.
    #[error("{origin}: the calibration does not fit the ECU description:\n  {}", problems.join("\n  "))]
    Refused {
        origin: String,
        problems: Vec<String>,
    },
}

pub type Result<T, E = CalibError> = std::result::Result<T, E>;

/// Where a calibration came from.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Provenance {
    /// `sandvib <version>`.
    pub tool: String,
    /// The pipeline file, or the vehicle and sand files for `synthesize`.
    pub source: String,
    /// Every input log with its SHA-256.
    pub logs: BTreeMap<String, String>,
    /// Fit quality figures (fit percent per channel), by name.
    pub fit_quality: BTreeMap<String, f64>,
    /// The ECU's label for each of sandvib's own (`[calibration.labels]`); the files are
    /// written with the ECU's names, and read back through this map, which they carry.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub labels: BTreeMap<String, String>,
}

impl Provenance {
    /// The label written for sandvib's `name`.
    pub fn label<'a>(&'a self, name: &'a str) -> &'a str {
        self.labels.get(name).map_or(name, String::as_str)
    }
}

/// The vibration controller's calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub omega_p1: f64,
    pub zeta_p1: f64,
    pub omega_z1: f64,
    pub zeta_z1: f64,
    pub m_p1: f64,
    pub k: f64,
    pub ts: f64,
    pub coefficients: Coefficients,
    pub provenance: Provenance,
}

impl Calibration {
    pub fn from_design(d: &Design, provenance: Provenance) -> Calibration {
        Calibration {
            omega_p1: d.gp1.pole.omega,
            zeta_p1: d.gp1.pole.zeta,
            omega_z1: d.gp1.zero.omega,
            zeta_z1: d.gp1.zero.zeta,
            m_p1: d.gp1.m_p1,
            k: d.k,
            ts: d.ts,
            coefficients: d.coefficients(),
            provenance,
        }
    }
}

/// The scalar entries: DCM name, unit, long name, accessor.
type ScalarField = (
    &'static str,
    &'static str,
    &'static str,
    fn(&Calibration) -> f64,
    fn(&mut Calibration, f64),
);

const SCALARS: [ScalarField; 7] = [
    (
        "VIBCTL_OMEGA_P1",
        "rad/s",
        "Natural frequency of the low-frequency plant pole pair (eq 13)",
        |c| c.omega_p1,
        |c, v| c.omega_p1 = v,
    ),
    (
        "VIBCTL_ZETA_P1",
        "-",
        "Damping ratio of the low-frequency plant pole pair (eq 13)",
        |c| c.zeta_p1,
        |c, v| c.zeta_p1 = v,
    ),
    (
        "VIBCTL_OMEGA_Z1",
        "rad/s",
        "Natural frequency of the low-frequency plant zero pair (eq 13)",
        |c| c.omega_z1,
        |c, v| c.omega_z1 = v,
    ),
    (
        "VIBCTL_ZETA_Z1",
        "-",
        "Damping ratio of the low-frequency plant zero pair (eq 13)",
        |c| c.zeta_z1,
        |c, v| c.zeta_z1 = v,
    ),
    (
        "VIBCTL_M_P1",
        "rad/(N m s)",
        "Gain M_p1 of the low-frequency plant (eq 13)",
        |c| c.m_p1,
        |c, v| c.m_p1 = v,
    ),
    (
        "VIBCTL_K",
        "-",
        "Band-pass gain k (eq 16); 1 = perfect zeroing",
        |c| c.k,
        |c, v| c.k = v,
    ),
    (
        "VIBCTL_TS",
        "s",
        "Control period T_s",
        |c| c.ts,
        |c, v| c.ts = v,
    ),
];

/// The coefficient blocks: DCM name stem, long name, filter accessor.
type FilterField = (
    &'static str,
    &'static str,
    fn(&Coefficients) -> &BiquadF32,
    fn(&mut Coefficients) -> &mut BiquadF32,
);

const FILTERS: [FilterField; 4] = [
    (
        "VIBCTL_FF",
        "Feedforward G_r1/G_p1 (eq 15)",
        |c| &c.feedforward,
        |c| &mut c.feedforward,
    ),
    (
        "VIBCTL_BP",
        "Band-pass H (eq 16), on the previous torque command",
        |c| &c.band_pass,
        |c| &mut c.band_pass,
    ),
    (
        "VIBCTL_OBS1",
        "Observer H/G_p1 section 1, on the motor speed",
        |c| &c.observer[0],
        |c| &mut c.observer[0],
    ),
    (
        "VIBCTL_OBS2",
        "Observer H/G_p1 section 2",
        |c| &c.observer[1],
        |c| &mut c.observer[1],
    ),
];

fn quote(s: &str) -> String {
    s.replace('"', "'")
}

/// Writes a calibration as DCM. Scalars print the shortest decimal that reads back to the
/// same f64, coefficients the shortest that reads back to the same f32, so that
/// write → read → write is the identity.
pub fn to_dcm(c: &Calibration) -> String {
    let p = &c.provenance;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "* sandvib vibration-controller calibration (SPEC §5, §8)"
    );
    let _ = writeln!(s, "* tool: {}", p.tool);
    let _ = writeln!(s, "* source: {}", p.source);
    for (name, hash) in &p.logs {
        let _ = writeln!(s, "* log: {name} sha256={hash}");
    }
    for (name, v) in &p.fit_quality {
        let _ = writeln!(s, "* fit: {name} = {v:?}");
    }
    for (name, ecu) in &p.labels {
        let _ = writeln!(s, "* label: {name} = {ecu}");
    }
    s += "*\n* Filters are direct form II transposed biquads, y = (B0 + B1 z^-1 + B2 z^-2) / (1 + A1 z^-1 + A2 z^-2) x,\n";
    s += "* f32, run at VIBCTL_TS: T_m = FF(T_req) - (OBS2(OBS1(omega_m)) - BP(T_m previous)).\n\n";
    s += "KONSERVIERUNG_FORMAT 2.0\n\n";
    for (name, unit, long, get, _) in SCALARS {
        let name = p.label(name);
        let _ = writeln!(
            s,
            "FESTWERT {name}\n  LANGNAME \"{}\"\n  EINHEIT_W \"{unit}\"\n  WERT {:?}\nEND\n",
            quote(long),
            get(c)
        );
    }
    for (stem, long, get, _) in FILTERS {
        let f = get(&c.coefficients);
        let (b_name, a_name) = (format!("{stem}_B"), format!("{stem}_A"));
        let _ = writeln!(
            s,
            "FESTWERTEBLOCK {} 3\n  LANGNAME \"{} numerator B0 B1 B2\"\n  EINHEIT_W \"-\"\n  WERT {:?} {:?} {:?}\nEND\n",
            p.label(&b_name),
            quote(long),
            f.b[0],
            f.b[1],
            f.b[2]
        );
        let _ = writeln!(
            s,
            "FESTWERTEBLOCK {} 2\n  LANGNAME \"{} denominator A1 A2\"\n  EINHEIT_W \"-\"\n  WERT {:?} {:?}\nEND\n",
            p.label(&a_name),
            quote(long),
            f.a[0],
            f.a[1]
        );
    }
    s
}

/// Reads a calibration from DCM text. `origin` names the file in errors.
pub fn from_dcm(text: &str, origin: &str) -> Result<Calibration> {
    let dcm = parse_dcm(text, origin)?;
    from_entries(&dcm, origin)
}

pub(crate) fn from_entries(dcm: &Dcm, origin: &str) -> Result<Calibration> {
    let missing = |name: &str| CalibError::Content {
        origin: origin.to_string(),
        message: format!("no entry `{name}`"),
    };
    let mut c = Calibration {
        omega_p1: 0.0,
        zeta_p1: 0.0,
        omega_z1: 0.0,
        zeta_z1: 0.0,
        m_p1: 0.0,
        k: 0.0,
        ts: 0.0,
        coefficients: Coefficients {
            feedforward: BiquadF32 {
                b: [0.0; 3],
                a: [0.0; 2],
            },
            band_pass: BiquadF32 {
                b: [0.0; 3],
                a: [0.0; 2],
            },
            observer: [BiquadF32 {
                b: [0.0; 3],
                a: [0.0; 2],
            }; 2],
        },
        provenance: dcm.provenance(),
    };
    // Entries are looked up by the name the file was written with (the ECU's, when the
    // provenance maps it), and reported by that name.
    let labels = c.provenance.clone();
    for (name, _, _, _, set) in SCALARS {
        let name = labels.label(name);
        let e = dcm.get(name).ok_or_else(|| missing(name))?;
        if !e.texts.is_empty() {
            return Err(CalibError::Syntax {
                origin: origin.into(),
                line: e.line,
                message: format!(
                    "`{name}` is a text value (VT or TEXT `{}`) where a number is expected",
                    e.texts[0]
                ),
            });
        }
        if e.kind != EntryKind::Festwert || e.values.len() != 1 {
            return Err(CalibError::Content {
                origin: origin.into(),
                message: format!(
                    "`{name}` (line {}) must be a FESTWERT with one value",
                    e.line
                ),
            });
        }
        set(&mut c, e.values[0]);
    }
    for (stem, _, _, get_mut) in FILTERS {
        for (suffix, n) in [("_B", 3usize), ("_A", 2)] {
            let own = format!("{stem}{suffix}");
            let name = labels.label(&own).to_string();
            let e = dcm.get(&name).ok_or_else(|| missing(&name))?;
            if e.kind != EntryKind::Festwerteblock || e.values.len() != n {
                return Err(CalibError::Content {
                    origin: origin.into(),
                    message: format!(
                        "`{name}` (line {}) must be a FESTWERTEBLOCK of {n} values, found {}",
                        e.line,
                        e.values.len()
                    ),
                });
            }
            let f = get_mut(&mut c.coefficients);
            for (i, v) in e.values.iter().enumerate() {
                // A finite f64 beyond f32's range would become an infinite coefficient in the
                // ECU (found by the `dcm_read` fuzz target), so it is refused here.
                let v32 = *v as f32;
                if !v32.is_finite() {
                    return Err(CalibError::Content {
                        origin: origin.into(),
                        message: format!(
                            "`{name}` (line {}) value {} is {v:e}, outside the range of an f32 coefficient",
                            e.line,
                            i + 1
                        ),
                    });
                }
                if suffix == "_B" {
                    f.b[i] = v32;
                } else {
                    f.a[i] = v32;
                }
            }
        }
    }
    Ok(c)
}

/// The same content as JSON.
pub fn to_json(c: &Calibration) -> String {
    let filt = |f: &BiquadF32| serde_json::json!({"b": f.b, "a": f.a});
    let mut scalars = serde_json::Map::new();
    for (name, unit, long, get, _) in SCALARS {
        scalars.insert(
            name.into(),
            serde_json::json!({"value": get(c), "unit": unit, "long_name": long}),
        );
    }
    let v = serde_json::json!({
        "format": "sandvib-calibration-1",
        "provenance": c.provenance,
        "scalars": scalars,
        "filters": {
            "VIBCTL_FF": filt(&c.coefficients.feedforward),
            "VIBCTL_BP": filt(&c.coefficients.band_pass),
            "VIBCTL_OBS1": filt(&c.coefficients.observer[0]),
            "VIBCTL_OBS2": filt(&c.coefficients.observer[1]),
        },
    });
    serde_json::to_string_pretty(&v).expect("JSON of plain numbers and strings") + "\n"
}

/// Reads the JSON form back.
pub fn from_json(text: &str, origin: &str) -> Result<Calibration> {
    let err = |message: String| CalibError::Content {
        origin: origin.to_string(),
        message,
    };
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| err(format!("not valid JSON: {e}")))?;
    let mut dcm = Dcm::default();
    for (name, _, _, _, _) in SCALARS {
        let x = v["scalars"][name]["value"]
            .as_f64()
            .ok_or_else(|| err(format!("no scalar `{name}`")))?;
        dcm.entries.push(Entry::scalar(name, x));
    }
    for (stem, _, _, _) in FILTERS {
        for (key, suffix) in [("b", "_B"), ("a", "_A")] {
            let arr = v["filters"][stem][key]
                .as_array()
                .ok_or_else(|| err(format!("no filter `{stem}.{key}`")))?;
            let values = arr
                .iter()
                .map(|x| {
                    x.as_f64()
                        .ok_or_else(|| err(format!("`{stem}.{key}` has a non-number")))
                })
                .collect::<Result<Vec<_>>>()?;
            dcm.entries
                .push(Entry::block(format!("{stem}{suffix}"), values));
        }
    }
    let mut c = from_entries(&dcm, origin)?;
    c.provenance = serde_json::from_value(v["provenance"].clone())
        .map_err(|e| err(format!("provenance: {e}")))?;
    Ok(c)
}

/// A value of an entry: a number, or a text (`TEXT`, `VT`).
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Number(f64),
    Text(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Number(x) => write!(f, "{x:e}"),
            Value::Text(t) => write!(f, "{t:?}"),
        }
    }
}

/// One changed value between two calibration files.
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    /// The entry's key ([`Entry::key`]: its name, and its variant for a variant-coded
    /// label), with `/x`, `/y` for an axis.
    pub name: String,
    pub index: Option<usize>,
    pub old: Option<Value>,
    pub new: Option<Value>,
}

/// The values of one part of an entry (its values, or an axis), numbers then texts.
fn part(e: Option<&Entry>, which: usize) -> Vec<Value> {
    let Some(e) = e else { return Vec::new() };
    let (numbers, texts) = match which {
        0 => (&e.values, &e.texts),
        1 => (&e.x, &e.x_texts),
        _ => (&e.y, &e.y_texts),
    };
    let numbers = numbers.iter().map(|&x| Value::Number(x));
    numbers
        .chain(texts.iter().cloned().map(Value::Text))
        .collect()
}

/// Every value that differs between two parsed files (DCM or CDFX), in key order: the
/// values and texts, and the axis points of curves, maps and distributions (named
/// `NAME/x`, `NAME/y`); the variants of a variant-coded label compare one by one. Each
/// file's entries are indexed once, so two files of tens of thousands of labels compare in
/// linear time.
pub fn diff(a: &Dcm, b: &Dcm) -> Vec<Change> {
    fn index(d: &Dcm) -> BTreeMap<String, &Entry> {
        d.entries.iter().map(|e| (e.key(), e)).collect()
    }
    let (ia, ib) = (index(a), index(b));
    let keys: std::collections::BTreeSet<&String> = ia.keys().chain(ib.keys()).collect();
    let mut out = Vec::new();
    for key in keys {
        let (ea, eb) = (ia.get(key).copied(), ib.get(key).copied());
        for (which, suffix) in ["", "/x", "/y"].into_iter().enumerate() {
            let (va, vb) = (part(ea, which), part(eb, which));
            let n = va.len().max(vb.len());
            for i in 0..n {
                let (x, y) = (va.get(i).cloned(), vb.get(i).cloned());
                if x != y {
                    let block = n > 1
                        || !suffix.is_empty()
                        || ea.is_some_and(|e| e.kind == EntryKind::Festwerteblock);
                    out.push(Change {
                        name: format!("{key}{suffix}"),
                        index: block.then_some(i),
                        old: x,
                        new: y,
                    });
                }
            }
        }
    }
    out
}
