//! CDFX files in `data-samples/ecu-files/cdfx/`: every file is read; read → written
//! (`write_cdfx`) → read gives the same entries (values, texts, axes, categories, variants,
//! trees); `diff` of a file with itself says nothing; and the constructs each hand-written
//! file has (from the ETAS CDF 2.0 demo and the ASAM CDF 2.1 demo, which cannot be
//! committed) are read as the format means them. A new file is a new case.

use sandvib_calib::{Dcm, Entry, EntryKind, diff, parse_cdfx, write_cdfx};
use std::path::PathBuf;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data-samples/ecu-files/cdfx")
}

fn read(name: &str) -> Dcm {
    let bytes = std::fs::read(dir().join(name)).unwrap();
    parse_cdfx(&sandvib_calib::text::decode(&bytes).text, name).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_cdfx_reads_and_round_trips() {
    let mut files: Vec<String> = std::fs::read_dir(dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".cdfx"))
        .collect();
    files.sort();
    assert!(files.len() >= 3, "{files:?}");
    for name in &files {
        let a = read(name);
        assert!(!a.entries.is_empty(), "{name}: no entry");
        assert!(diff(&a, &a).is_empty(), "{name}");
        let written = write_cdfx(&a, "written");
        let b =
            parse_cdfx(&written, "written").unwrap_or_else(|e| panic!("{name}: {e}\n{written}"));
        assert_eq!(
            a.placeless(),
            b.placeless(),
            "{name}: written back:\n{written}"
        );
        assert_eq!(a.functions, b.functions, "{name}");
        assert!(diff(&a, &b).is_empty(), "{name}");
        // Each entry's span is its SW-INSTANCE element.
        let text = sandvib_calib::text::decode(&std::fs::read(dir().join(name)).unwrap()).text;
        for e in &a.entries {
            let s = &text[e.span.clone()];
            assert!(
                s.starts_with("<SW-INSTANCE>") && s.ends_with("</SW-INSTANCE>"),
                "{name}: `{}` spans {s:?}",
                e.name
            );
        }
    }
}

/// The ETAS CDF 2.0 demo's constructs: values inside variants, one entry per variant with
/// its criterion, text values kept as written, value groups, every axis kind.
#[test]
fn the_cdf20_layout_as_inca_writes_it() {
    let d = read("own-cdf20-layout.cdfx");
    let get = |key: &str| {
        d.entries
            .iter()
            .find(|e| e.key() == key)
            .unwrap_or_else(|| panic!("no {key}"))
    };
    let manual = get("OWN.scalar.TQ_MAX [VAR Gearbox=Manual]");
    assert_eq!(
        (manual.values[0], manual.unit.as_deref()),
        (310.5, Some("N·m"))
    );
    assert_eq!(
        manual.long_name.as_deref(),
        Some("Maximales Moment für den Fahrer")
    );
    assert_eq!(
        get("OWN.scalar.TQ_MAX [VAR Gearbox=Automatic]").values,
        [295.25]
    );
    assert_eq!(get("OWN.BOOLEAN.ENABLE").texts, ["true"]);
    let ascii = get("OWN.ASCII.NAME");
    assert_eq!(
        (ascii.kind, ascii.texts[0].as_str()),
        (EntryKind::Textstring, "Dünen-Abstimmung      ")
    );
    assert_eq!(get("OWN.Dependent.Ref_1").values, [85.0]);
    let m = get("OWN.MATRIX_DIM.N34");
    assert_eq!(
        (m.kind, m.size, m.values.len()),
        (EntryKind::Festwerteblock, (3, 4), 12)
    );
    assert_eq!(
        (m.values[3], m.values[11]),
        (0.4028443250831629, -1.19632557145909e-3)
    );
    let fix = get("OWN.curve.FKL_xFIX");
    assert_eq!(
        (fix.kind, &fix.x[..], fix.unit_x.as_deref()),
        (
            EntryKind::Festkennlinie,
            &[-49.0, -48.0, -47.0, -46.0][..],
            Some("°C")
        )
    );
    assert_eq!(get("OWN.curve.KL_xSTD").kind, EntryKind::Kennlinie);
    let com = get("OWN.curve.GKL_xCOM");
    assert_eq!(
        (com.kind, com.x_distribution.as_deref()),
        (EntryKind::Gruppenkennlinie, Some("OWN.axis.X_AXIS"))
    );
    let axis = get("OWN.axis.X_AXIS");
    assert_eq!(
        (axis.kind, &axis.x[..]),
        (EntryKind::Stuetzstellenverteilung, &[2.0, 5.0, 14.0][..])
    );
    assert_eq!(
        get("OWN.axis.X_RE_AXIS").x,
        [10.0, 2.0, 18.0, 3.0, 33.0, 4.0]
    );
    let map = get("OWN.map.KF_xCUR_yCUR");
    assert_eq!((map.kind, map.size), (EntryKind::Gruppenkennfeld, (3, 2)));
    assert_eq!(map.y_distribution.as_deref(), Some("OWN.axis.Y_CU_AXIS"));
    assert_eq!(map.values, [0.1, 0.2, 0.3, 0.8, 0.9, 1.0]);
    let curve_axis = get("OWN.axis.X_CU_AXIS");
    assert_eq!(
        (curve_axis.category.as_deref(), &curve_axis.x[..]),
        (Some("CURVE_AXIS"), &[206.0, 238.0, 318.0][..])
    );
    assert_eq!(
        d.functions
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>(),
        ["Own_Scalar", "Own_Curve"]
    );
    assert_eq!(
        d.entries
            .iter()
            .filter(|e| e.group.as_deref() == Some("ETAS\\Own_V1\\Own\\Own_1"))
            .count(),
        14
    );
}

/// The ASAM CDF 2.1 demo's constructs: structures' members by name and index, a cuboid's
/// three axes, text axis points, two systems.
#[test]
fn structures_cuboids_and_systems() {
    let d = read("own-cdf21-structures.cdfx");
    let get = |n: &str| d.get(n).unwrap_or_else(|| panic!("no {n}"));
    assert_eq!(get("OWN21_STRUCTURE_1.A").values, [16.0]);
    assert_eq!(get("OWN21_STRUCTURE_1.B[1]").values, [17.0]);
    let c = get("OWN.CUBOID.xyz");
    assert_eq!(
        (c.category.as_deref(), c.size, c.values.len()),
        (Some("CUBOID"), (6, 2), 12)
    );
    assert_eq!(
        (&c.x[..], &c.y[..]),
        (&[-10.0, 40.0][..], &[1000.0, 2000.0, 4000.0][..])
    );
    assert_eq!(c.more_axes[0].points, [900.0, 1013.25]);
    assert_eq!(c.more_axes[0].unit.as_deref(), Some("mbar"));
    let map = get("OWN.MAP.KF_xSTD_ySTD");
    assert_eq!(
        (map.size, &map.x_texts[..]),
        ((2, 3), &["low".to_string(), "high".to_string()][..])
    );
    assert_eq!(get("OWN.ASCII.UTF8").texts, ["String with € and ü"]);
    assert_eq!(get("OWN.SCALAR.FW_VTAB").texts, ["two "]);
    assert_eq!(get("OWN.ARRAY.ELEMENT[0]").unit.as_deref(), Some(""));
    assert_eq!(
        get("SECOND.VAL_BLK").group.as_deref(),
        Some("Second_ECU_Tree")
    );
    assert_eq!(get("SECOND.VAL_BLK").values, [1e-3, 200.0, -0.0, 7.0]);
}

/// A DCM's entries written as CDFX read back to the same values, texts and axes, so that a
/// calibration moves between the formats without loss.
#[test]
fn a_dcm_written_as_cdfx_has_its_values() {
    let path = dir().join("../dcm/dcmreader-sample.dcm");
    let text = sandvib_calib::text::decode(&std::fs::read(path).unwrap()).text;
    let dcm = sandvib_calib::parse_dcm(&text, "sample.dcm").unwrap();
    let cdfx = parse_cdfx(&write_cdfx(&dcm, "from-dcm"), "from-dcm.cdfx").unwrap();
    assert_eq!(dcm.entries.len(), cdfx.entries.len());
    assert!(diff(&dcm, &cdfx).is_empty(), "{:?}", diff(&dcm, &cdfx));
    for (a, b) in dcm.entries.iter().zip(&cdfx.entries) {
        assert_eq!(
            (a.key(), a.kind, a.size),
            (b.key(), b.kind, b.size),
            "{}",
            a.name
        );
    }
}

/// Linear in the file: 10 000 labels read well under three seconds even in the dev profile
/// (with roxmltree's `text_pos_at` for each instance's line, 50 000 took minutes).
#[test]
fn many_labels_read_in_linear_time() {
    let mut dcm = Dcm::default();
    for i in 0..10_000 {
        dcm.entries
            .push(Entry::block(format!("B{i}"), vec![f64::from(i), 0.5]));
    }
    let text = write_cdfx(&dcm, "many");
    let t = std::time::Instant::now();
    let d = parse_cdfx(&text, "many.cdfx").unwrap();
    let s = t.elapsed().as_secs_f64();
    assert_eq!(d.get("B9999").unwrap().values, [9999.0, 0.5]);
    assert!(s < 3.0, "10 000 labels took {s:.2} s");
}

/// A file's `FILE.values.json` (`cdfx/expected.py`, Python's xml.etree): per instance its
/// numbers and texts.
fn independent(name: &str) -> serde_json::Map<String, serde_json::Value> {
    let text = std::fs::read_to_string(dir().join(format!("{name}.values.json"))).unwrap();
    serde_json::from_str::<serde_json::Value>(&text)
        .unwrap()
        .as_object()
        .unwrap()
        .clone()
}

/// An entry's numbers in document order as the independent reader sees them: a
/// `COM_AXIS` or `RES_AXIS` is a distribution, whose values sandvib reads as its axis; none
/// of these files has an `SW-AXIS-CONTS`, so for every other entry the numbers are its values.
fn numbers_and_texts(e: &Entry) -> (Vec<f64>, Vec<String>) {
    let numbers = if e.kind == EntryKind::Stuetzstellenverteilung {
        &e.x
    } else {
        &e.values
    };
    (numbers.clone(), e.texts.clone())
}

/// synarius-core's two 10 000-label CDF 2.1 files (every category of CDF 2.1 625 times; the
/// second with a third of the labels removed and a third changed): every instance's values
/// and texts equal the independent reader's, and `diff` of the two lists exactly the labels
/// whose values differ there or that only the first has.
#[test]
fn ten_thousand_labels_equal_an_independent_readers_and_diff_finds_the_changed() {
    let mut both = Vec::new();
    for name in ["synarius-10000.cdfx", "synarius-10000-mixed.cdfx"] {
        let d = read(name);
        let want = independent(name);
        assert_eq!(want.len(), d.entries.len(), "{name}: instance count");
        for e in &d.entries {
            let w = &want[&e.name];
            let nums: Vec<f64> = w["values"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let texts: Vec<String> = w["texts"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_str().unwrap().to_string())
                .collect();
            assert_eq!(numbers_and_texts(e), (nums, texts), "{name}: {}", e.name);
        }
        both.push((d, want));
    }
    let (a, wa) = &both[0];
    let (b, wb) = &both[1];
    let expected: std::collections::BTreeSet<&String> = wa
        .iter()
        .filter(|(k, v)| wb.get(*k) != Some(*v))
        .map(|(k, _)| k)
        .chain(wb.keys().filter(|k| !wa.contains_key(*k)))
        .collect();
    // A distribution's points are an axis to `diff` (`NAME/x`).
    let changed: std::collections::BTreeSet<String> = diff(a, b)
        .into_iter()
        .map(|c| c.name.trim_end_matches("/x").to_string())
        .collect();
    let changed_ref: std::collections::BTreeSet<&String> = changed.iter().collect();
    let missed: Vec<_> = expected.difference(&changed_ref).take(5).collect();
    let extra: Vec<_> = changed_ref.difference(&expected).take(5).collect();
    assert!(
        missed.is_empty() && extra.is_empty(),
        "not in diff: {missed:?}; in diff only: {extra:?}"
    );
    assert!(
        (3_000..=7_000).contains(&changed.len()),
        "{} labels differ",
        changed.len()
    );
}
