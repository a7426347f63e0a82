//! DCM files other tools wrote (and sandvib's own files of the constructs they lack), in
//! `data-samples/ecu-files/dcm/`: every file is read; read → written → read gives the same
//! entries; where an independent reader's values are beside a file (`FILE.values.json`, PyPI
//! `dcmReader`, `expected.py`), every entry's values, axes and texts equal them. A new file
//! is a new case.

use sandvib_calib::{EntryKind, parse_dcm, write_dcm};
use std::path::PathBuf;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data-samples/ecu-files/dcm")
}

/// A file's text as the tools wrote it (any encoding, `sandvib_calib::text`).
fn text_of(f: &std::path::Path) -> String {
    sandvib_calib::text::decode(&std::fs::read(f).unwrap()).text
}

fn files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "dcm"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_dcm_reads_and_round_trips() {
    let files = files();
    assert!(
        files.len() >= 2,
        "{} DCM files in {}",
        files.len(),
        dir().display()
    );
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let text = text_of(f);
        let a = parse_dcm(&text, &name).unwrap_or_else(|e| panic!("{e}"));
        assert!(!a.entries.is_empty(), "{name}: no entry");
        let written = write_dcm(&a);
        let b = parse_dcm(&written, "written").unwrap_or_else(|e| panic!("{name}: {e}\n{written}"));
        assert_eq!(
            a.placeless(),
            b.placeless(),
            "{name}: written back:\n{written}"
        );
        assert_eq!(
            (&a.functions, &a.variant_coding),
            (&b.functions, &b.variant_coding),
            "{name}"
        );
        // Each entry's span is its own text: from its keyword to its END.
        for e in &a.entries {
            let s = &text[e.span.clone()];
            assert!(
                s.trim_start().starts_with(e.kind.keyword()) && s.trim_end().ends_with("END"),
                "{name}: `{}` spans {s:?}",
                e.name
            );
        }
    }
}

#[test]
fn values_equal_an_independent_readers() {
    let mut compared = 0;
    for f in files() {
        let json = f.with_file_name(format!(
            "{}.values.json",
            f.file_name().unwrap().to_string_lossy()
        ));
        let Ok(expected) = std::fs::read_to_string(&json) else {
            continue;
        };
        let expected: serde_json::Value = serde_json::from_str(&expected).unwrap();
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let d = parse_dcm(&text_of(&f), &name).unwrap();
        let want = expected.as_object().unwrap();
        assert_eq!(want.len(), d.entries.len(), "{name}: entry count");
        for (label, w) in want {
            let e = d
                .get(label)
                .unwrap_or_else(|| panic!("{name}: no `{label}`"));
            let nums = |key: &str| -> Vec<f64> {
                w.get(key)
                    .and_then(|v| v.as_array())
                    .map(|a| a.iter().map(|x| x.as_f64().unwrap()).collect())
                    .unwrap_or_default()
            };
            let texts: Vec<String> = w
                .get("texts")
                .and_then(|v| v.as_array())
                .map(|a| a.iter().map(|x| x.as_str().unwrap().to_string()).collect())
                .unwrap_or_default();
            // A distribution's points are its axis; everything else has values.
            if e.kind == EntryKind::Stuetzstellenverteilung {
                assert_eq!(e.x, nums("x"), "{name}: {label} axis");
            } else {
                assert_eq!(e.values, nums("values"), "{name}: {label} values");
                assert_eq!(e.texts, texts, "{name}: {label} texts");
                if w.get("x").is_some() && !e.x.is_empty() {
                    assert_eq!(e.x, nums("x"), "{name}: {label} x axis");
                }
                if w.get("y").is_some() && !e.y.is_empty() {
                    assert_eq!(e.y, nums("y"), "{name}: {label} y axis");
                }
            }
            compared += 1;
        }
    }
    assert!(compared >= 11, "{compared} entries compared");
}

/// The constructs of sandvib's own file, read as the format's note means them.
#[test]
fn the_constructs_other_files_lack() {
    let text = std::fs::read_to_string(dir().join("own-constructs.dcm")).unwrap();
    let d = parse_dcm(&text, "own-constructs.dcm").unwrap();
    let e = |n: &str| d.get(n).unwrap_or_else(|| panic!("no {n}"));
    assert_eq!(e("VIBCTL_VARIANT").kind, EntryKind::Textstring);
    assert_eq!(e("VIBCTL_VARIANT").texts, ["sand, dry"]);
    assert_eq!(e("VIBCTL_MODE").texts, ["ACTIVE"]);
    assert!(e("VIBCTL_MODE").values.is_empty());
    assert_eq!(e("VIBCTL_SPEED_AXIS").x, [0.0, 10.0, 20.0, 40.0]);
    assert_eq!(
        e("VIBCTL_GAIN_BY_SPEED").x_distribution.as_deref(),
        Some("VIBCTL_SPEED_AXIS")
    );
    assert_eq!(e("VIBCTL_STATE_NAMES").x_texts, ["off", "ramp", "on"]);
    let map = e("VIBCTL_GAIN_MAP");
    assert_eq!(
        (map.size, map.y.as_slice()),
        ((3, 2), [100.0, 200.0].as_slice())
    );
    assert_eq!(map.values, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
    assert_eq!(map.variants, ["Gearbox=Automatic"]);
    assert_eq!(e("VIBCTL_LIMITS").size, (2, 3));
    assert_eq!(d.functions[0].description, "Vibration controller \"sand\"");
    assert_eq!(d.variant_coding, ["KRITERIUM Gearbox Manual Automatic"]);
    assert!(
        d.comments
            .iter()
            .any(|c| c.contains("comment starting with a dot"))
    );
}

/// Linear in the file: 20 000 scalars read in well under a second even in the dev profile
/// (the reader before took 6.1 s for as many: a linear search for duplicate names).
#[test]
fn many_labels_read_in_linear_time() {
    let mut text = String::from("KONSERVIERUNG_FORMAT 2.0\n");
    for i in 0..20_000 {
        text += &format!("FESTWERT L{i}\n   WERT {i}.5\nEND\n");
    }
    let t = std::time::Instant::now();
    let d = parse_dcm(&text, "many.dcm").unwrap();
    let s = t.elapsed().as_secs_f64();
    assert_eq!(d.entries.len(), 20_000);
    assert_eq!(d.get("L19999").unwrap().values, [19999.5]);
    assert!(s < 2.0, "20 000 labels took {s:.2} s");
}

/// The same file in ISO-8859-1 and in UTF-16 with a byte-order mark reads to the same
/// text values (°, µ, umlauts), and says how it was read.
#[test]
fn latin1_and_utf16_files_read_alike() {
    let mut read = Vec::new();
    for f in ["own-latin1.dcm", "own-utf16.dcm"] {
        let d = sandvib_calib::text::decode(&std::fs::read(dir().join(f)).unwrap());
        assert!(d.note().is_some() && !d.replaced, "{f}: {d:?}");
        let dcm = parse_dcm(&d.text, f).unwrap();
        let t = dcm.get("VIBCTL_T_OIL").unwrap();
        assert_eq!(t.unit.as_deref(), Some("°C"), "{f}");
        assert_eq!(
            t.long_name.as_deref(),
            Some("Öltemperatur für die Übersetzung"),
            "{f}"
        );
        assert_eq!(
            dcm.get("VIBCTL_DELAYS").unwrap().unit.as_deref(),
            Some("µs"),
            "{f}"
        );
        read.push(
            dcm.entries
                .iter()
                .map(|e| (e.name.clone(), e.values.clone()))
                .collect::<Vec<_>>(),
        );
    }
    assert_eq!(read[0], read[1]);
}

/// `diff` sees a changed value, a changed axis point and a label only one file has, and
/// nothing between a file and itself.
#[test]
fn diff_names_values_and_axis_points() {
    let text = text_of(&dir().join("dcmreader-sample.dcm"));
    let a = parse_dcm(&text, "a").unwrap();
    assert!(sandvib_calib::diff(&a, &a).is_empty());
    let mut b = a.clone();
    let line = b
        .entries
        .iter_mut()
        .find(|e| e.name == "characteristicLine")
        .unwrap();
    line.values[2] = 121.0;
    line.x[7] = 7.5;
    b.entries.retain(|e| e.name != "distrib");
    let changes: Vec<(String, Option<usize>)> = sandvib_calib::diff(&a, &b)
        .into_iter()
        .map(|c| (c.name, c.index))
        .collect();
    assert_eq!(
        changes,
        [
            ("characteristicLine".to_string(), Some(2)),
            ("characteristicLine/x".to_string(), Some(7)),
            ("distrib/x".to_string(), Some(0)),
            ("distrib/x".to_string(), Some(1)),
            ("distrib/x".to_string(), Some(2)),
        ]
    );
}

/// The A2L files of other tools (`data-samples/ecu-files/a2l/`, XCPlite's, with their
/// `/include "XCP_104.aml"`): each read by `a2lfile::load` from its own folder, with as many
/// characteristics as the file has `/begin CHARACTERISTIC` lines and its A2L 1.7
/// `INSTANCE`s make (`a2l/instances.toml`, read off the files by hand), those listed there
/// with their kind and limits.
#[test]
fn every_a2l_of_other_tools_reads() {
    let dir = dir().join("../a2l");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("a2l")))
        .collect();
    files.sort();
    assert!(
        files.len() >= 6,
        "{} A2L files in {}",
        files.len(),
        dir.display()
    );
    let expected: toml::Table = std::fs::read_to_string(dir.join("instances.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let mut characteristics = 0;
    for f in &files {
        let key = f.file_name().unwrap().to_str().unwrap();
        let Some(want) = expected.get(key) else {
            panic!("{key}: no entry in a2l/instances.toml");
        };
        let (file, _) = sandvib_calib::a2lfile::load(f, None, false)
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let a2l = sandvib_calib::from_a2l_file(&file, &f.display().to_string());
        let text = sandvib_calib::text::decode(&std::fs::read(f).unwrap()).text;
        let declared = text.matches("/begin CHARACTERISTIC").count();
        let instances = want["instances"].as_integer().unwrap() as usize;
        assert_eq!(
            a2l.characteristics.len(),
            declared + instances,
            "{}: {declared} CHARACTERISTIC lines and {instances} from INSTANCEs",
            f.display()
        );
        for l in want
            .get("labels")
            .and_then(|l| l.as_array())
            .into_iter()
            .flatten()
        {
            let name = l["name"].as_str().unwrap();
            let c = a2l
                .characteristics
                .get(name)
                .unwrap_or_else(|| panic!("{key}: no characteristic `{name}`"));
            let limit = |k: &str| l[k].as_float().unwrap();
            assert_eq!(
                (c.kind.as_str(), c.lower, c.upper),
                (l["kind"].as_str().unwrap(), limit("lower"), limit("upper")),
                "{key}: {name}"
            );
        }
        for (name, c) in &a2l.characteristics {
            assert!(
                c.line > 0 && c.lower <= c.upper,
                "{}: {name}: {c:?}",
                f.display()
            );
        }
        characteristics += a2l.characteristics.len();
    }
    assert!(
        characteristics >= 20,
        "{characteristics} characteristics in all"
    );
}

/// The files of other tools that are refused (`data-samples/ecu-files/refused/`), each with
/// the line and the reason `refused.toml` says, checked there by hand: a defect of the file
/// is named where it is, not read around.
#[test]
fn every_refused_file_is_refused_with_its_reason() {
    let dir = dir().join("../refused");
    let expected: toml::Table = std::fs::read_to_string(dir.join("refused.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let ext = path.extension().and_then(|x| x.to_str()).unwrap_or("");
        if !["dcm", "cdfx", "a2l"].contains(&ext) {
            continue;
        }
        let want = expected
            .get(&name)
            .unwrap_or_else(|| panic!("{name}: no entry in refused/refused.toml"));
        let text = text_of(&path);
        let got = match ext {
            "dcm" => parse_dcm(&text, &name).map(|_| ()),
            "cdfx" => sandvib_calib::parse_cdfx(&text, &name).map(|_| ()),
            _ => sandvib_calib::parse_a2l(&text, &name).map(|_| ()),
        };
        let Err(e) = got else {
            panic!("{name}: read, but refused.toml says it is refused")
        };
        let msg = e.to_string();
        let line = want["line"].as_integer().unwrap();
        assert!(
            msg.starts_with(&format!("{name}:"))
                && msg.contains(&format!(":{line}:"))
                && msg.contains(want["message"].as_str().unwrap()),
            "{name}: {msg}"
        );
        n += 1;
    }
    assert_eq!(
        n,
        expected.len(),
        "refused.toml lists files that are not there"
    );
}
