//! CDFX (ASAM CDF 2.0) calibration files: the written file is pinned, write → read → write is
//! the identity, the values equal the DCM's, a hand-written INCA-style file with comments and
//! other labels reads, and every file of `fixtures/cdfx-malformed/` is refused with the line
//! and the message its first comment names.

mod common;

use common::{dir, read};
use sandvib_calib::{
    Calibration, EntryKind, Provenance, diff, from_cdfx, from_dcm, parse_cdfx, parse_dcm, to_cdfx,
    to_dcm,
};
use std::collections::BTreeMap;

/// The shipped EV's calibration, with a provenance that needs XML escaping.
fn shipped() -> Calibration {
    common::shipped(Provenance {
        tool: "sandvib test".into(),
        source: "ev-csuv.toml + dry-sand.toml <nonlinear> & \"quoted\"".into(),
        logs: BTreeMap::from([("ev-off-150".to_string(), "00ff".to_string())]),
        fit_quality: BTreeMap::from([("ev-off-150/motor_speed".to_string(), 97.5)]),
        labels: BTreeMap::new(),
    })
}

#[test]
fn cdfx_output_is_pinned() {
    insta::assert_snapshot!(to_cdfx(&shipped()));
}

#[test]
fn write_read_write_is_the_identity_and_the_values_are_the_dcms() {
    let c = shipped();
    let text = to_cdfx(&c);
    let back = from_cdfx(&text, "roundtrip.cdfx").unwrap();
    assert_eq!(back, c);
    assert_eq!(to_cdfx(&back), text);
    // Label by label, the CDFX holds exactly the DCM's values (diff across formats is empty).
    let (a, b) = (
        parse_dcm(&to_dcm(&c), "c.dcm").unwrap(),
        parse_cdfx(&text, "c.cdfx").unwrap(),
    );
    assert_eq!(a.entries.len(), b.entries.len());
    assert!(diff(&a, &b).is_empty(), "{:?}", diff(&a, &b));
    for e in &b.entries {
        assert_eq!(a.get(&e.name).unwrap().kind, e.kind, "{}", e.name);
    }
}

#[test]
fn hand_written_cdfx_reads_beside_other_labels() {
    let text = read("tests/fixtures/hand-written.cdfx");
    let c = from_cdfx(&text, "hand-written.cdfx").unwrap();
    let d = from_dcm(&read("tests/fixtures/hand-written.dcm"), "hand-written.dcm").unwrap();
    // The same calibration as the hand-written DCM, provenance included.
    assert_eq!(c, d);
    assert_eq!(c.provenance.tool, "INCA export");
    let labels = parse_cdfx(&text, "hand-written.cdfx").unwrap();
    // The boolean of another function is a label too; its curve and text value are skipped.
    assert!(labels.get("VIBCTL_ENABLE").is_some());
    // Another function's labels are read too: a curve with its axis, a text.
    let curve = labels.get("TQ_LIMIT_CUR").unwrap();
    assert_eq!(
        (curve.kind, &curve.x[..], &curve.values[..]),
        (EntryKind::Kennlinie, &[0.0, 100.0][..], &[250.0, 180.0][..])
    );
    let text = labels.get("ECU_VARIANT").unwrap();
    assert_eq!(
        (text.kind, &text.texts[..]),
        (EntryKind::Textstring, &["EV-CSUV".to_string()][..])
    );
    let k = labels.get("VIBCTL_K").unwrap();
    assert_eq!(k.unit.as_deref(), Some("-"));
    assert_eq!(k.values, [1.0]);
}

/// Each malformed file says on its second line `<!-- expect: line N: MESSAGE -->`.
#[test]
fn malformed_cdfx_files_are_refused_with_their_line() {
    let mut n = 0;
    for entry in std::fs::read_dir(dir("tests/fixtures/cdfx-malformed")).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let expect = text
            .lines()
            .nth(1)
            .and_then(|l| l.strip_prefix("<!-- expect: line "))
            .and_then(|l| l.strip_suffix(" -->"))
            .unwrap_or_else(|| panic!("{}: no expect comment", path.display()));
        let (line, needle) = expect.split_once(": ").unwrap();
        let msg = match from_cdfx(&text, "bad.cdfx") {
            Ok(_) => panic!("{}: accepted", path.display()),
            Err(e) => e.to_string(),
        };
        assert!(
            msg.starts_with(&format!("bad.cdfx:{line}:")),
            "{}: wrong line in: {msg}",
            path.display()
        );
        assert!(
            msg.contains(needle),
            "{}: `{needle}` not in: {msg}",
            path.display()
        );
        n += 1;
    }
    assert!(n >= 7, "only {n} malformed files");
    // A well-formed file that lacks a label names it.
    let text = read("tests/fixtures/hand-written.cdfx").replace("VIBCTL_K<", "VIBCTL_GAIN<");
    let msg = from_cdfx(&text, "partial.cdfx").unwrap_err().to_string();
    assert!(
        msg.contains("partial.cdfx") && msg.contains("no entry `VIBCTL_K`"),
        "{msg}"
    );
}

/// A CDFX that declares ISO-8859-1 (as the ASAM CDF 2.0 demo does) and has Latin-1 bytes
/// (a ° in a long name) reads through `text::decode` to the same values as the UTF-8 file.
#[test]
fn a_latin1_cdfx_reads_like_the_utf8_one() {
    let utf8 = to_cdfx(&shipped()).replace(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>",
        "<?xml version=\"1.0\" encoding=\"ISO-8859-1\"?>",
    );
    assert!(
        utf8.contains("encoding=\"ISO-8859-1\""),
        "the declaration is replaced"
    );
    let with_degree = utf8.replacen("<LONG-NAME>", "<LONG-NAME>° ", 1);
    let latin1: Vec<u8> = with_degree
        .chars()
        .map(|c| u8::try_from(u32::from(c)).unwrap())
        .collect();
    let d = sandvib_calib::text::decode(&latin1);
    assert!(!d.assumed && d.text.contains("° "), "{:?}", d.encoding);
    let a = parse_cdfx(&d.text, "latin1.cdfx").unwrap();
    let b = parse_cdfx(&to_cdfx(&shipped()), "utf8.cdfx").unwrap();
    assert!(diff(&a, &b).is_empty());
}

/// A CDFX as sandvib wrote it before its provenance moved out of `ADMIN-DATA` (which CDF 2.0
/// does not allow under `MSRSW`) still reads, provenance included.
#[test]
fn a_cdfx_with_the_provenance_in_admin_data_still_reads() {
    let text = read("tests/fixtures/cdfx-admin-data.cdfx");
    assert!(text.contains("<ADMIN-DATA>"));
    let c = from_cdfx(&text, "cdfx-admin-data.cdfx").unwrap();
    assert_eq!(c.provenance.tool, "sandvib 0.1.0");
    assert!(!c.provenance.logs.is_empty());
    // What is written now has it in the MSRSW's own SDGS, after SW-SYSTEMS.
    let now = to_cdfx(&c);
    assert!(!now.contains("ADMIN-DATA"));
    let (systems, sdgs) = (
        now.find("</SW-SYSTEMS>").unwrap(),
        now.find("<SDGS>").unwrap(),
    );
    assert!(systems < sdgs);
    assert_eq!(
        from_cdfx(&now, "now.cdfx").unwrap().provenance,
        c.provenance
    );
}
