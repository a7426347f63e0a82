//! The A2L check: every file of `fixtures/a2l/` says on its first line what the check of the
//! shipped EV's calibration against it gives (`/* expect: accept */` or the text the refusal
//! must contain) and, optionally on its second, a name map (`/* labels: OURS=ECU, … */`).
//! A refused calibration names the label, the A2L line and the limit or size.

mod common;

use common::{dir, read};
use sandvib_calib::{
    Calibration, Provenance, check_a2l, from_cdfx, from_dcm, parse_a2l, to_cdfx, to_dcm,
};
use std::collections::BTreeMap;

/// The shipped EV's calibration (as data-samples/calibration), with a label map.
fn shipped(labels: BTreeMap<String, String>) -> Calibration {
    common::shipped(Provenance {
        labels,
        ..Provenance::default()
    })
}

fn header<'a>(text: &'a str, line: usize, key: &str) -> Option<&'a str> {
    text.lines()
        .nth(line)?
        .strip_prefix(&format!("/* {key}: "))?
        .strip_suffix(" */")
}

#[test]
fn every_a2l_fixture_gives_its_expected_verdict() {
    let mut n = 0;
    for entry in std::fs::read_dir(dir("tests/fixtures/a2l")).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let expect = header(&text, 0, "expect")
            .unwrap_or_else(|| panic!("{}: no expect line", path.display()));
        let labels: BTreeMap<String, String> = header(&text, 1, "labels")
            .into_iter()
            .flat_map(|l| l.split(", "))
            .map(|kv| {
                let (a, b) = kv.split_once('=').unwrap();
                (a.to_string(), b.to_string())
            })
            .collect();
        let a2l = parse_a2l(&text, "a2l").unwrap();
        let res = check_a2l(&a2l, &shipped(labels));
        match (expect, res) {
            ("accept", Ok(())) => {}
            ("accept", Err(e)) => panic!("{}: refused: {e}", path.display()),
            (needle, Ok(())) => panic!("{}: accepted, expected `{needle}`", path.display()),
            (needle, Err(e)) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(needle),
                    "{}: `{needle}` not in: {msg}",
                    path.display()
                );
                assert!(
                    msg.starts_with("a2l: the calibration does not fit"),
                    "{msg}"
                );
            }
        }
        n += 1;
    }
    assert!(n >= 8, "only {n} fixtures");
}

/// The sample A2L holds the shipped calibration, and refuses one whose f_p1 is outside the
/// ECU's 1–10 Hz, naming the label, the line and the limit.
#[test]
fn the_sample_ecu_description_accepts_the_sample_calibration() {
    let text = read("../../data-samples/ecu/ev-vibctl.a2l");
    let a2l = parse_a2l(&text, "ev-vibctl.a2l").unwrap();
    assert_eq!(a2l.characteristics.len(), 15);
    let cal = from_dcm(
        &read("../../data-samples/calibration/calibration.dcm"),
        "calibration.dcm",
    )
    .unwrap();
    check_a2l(&a2l, &cal).unwrap();
    let mut fast = cal.clone();
    fast.omega_p1 = 2.0 * std::f64::consts::PI * 12.0;
    let msg = check_a2l(&a2l, &fast).unwrap_err().to_string();
    assert!(
        msg.contains("label `VIBCTL_OMEGA_P1` = 7.5398")
            && msg.contains("UPPER_LIMIT 6.2832e1 (ev-vibctl.a2l line 18)"),
        "{msg}"
    );
}

/// With a name map, DCM and CDFX are written with the ECU's labels and carry the map, so that
/// they read back to the same calibration.
#[test]
fn a_name_map_writes_the_ecus_labels_and_reads_back() {
    let labels = BTreeMap::from([("VIBCTL_K".to_string(), "MCU_VibCtl_Gain".to_string())]);
    let c = shipped(labels);
    let dcm = to_dcm(&c);
    assert!(dcm.contains("FESTWERT MCU_VibCtl_Gain\n") && !dcm.contains("FESTWERT VIBCTL_K\n"));
    assert_eq!(from_dcm(&dcm, "mapped.dcm").unwrap(), c);
    let cdfx = to_cdfx(&c);
    assert!(cdfx.contains("<SHORT-NAME>MCU_VibCtl_Gain</SHORT-NAME>"));
    assert_eq!(from_cdfx(&cdfx, "mapped.cdfx").unwrap(), c);
}

#[test]
fn an_unreadable_a2l_is_refused_with_its_name() {
    let msg = parse_a2l(
        "ASAP2_VERSION 1 71\n/begin PROJECT p \"\"\n/begin MODULE m \"\"\n",
        "broken.a2l",
    )
    .unwrap_err()
    .to_string();
    assert!(
        msg.starts_with("broken.a2l: not a readable A2L file"),
        "{msg}"
    );
}

/// An A2L that starts with a UTF-8 byte-order mark (as some tools write it) reads once the
/// mark is dropped by `text::decode`; without it the parser refuses the first token.
#[test]
fn an_a2l_with_a_byte_order_mark_reads() {
    let text = std::fs::read_to_string(dir("../../data-samples/ecu/ev-vibctl.a2l")).unwrap();
    let mut bytes = vec![0xEF, 0xBB, 0xBF];
    bytes.extend(text.as_bytes());
    let d = sandvib_calib::text::decode(&bytes);
    let a2l = parse_a2l(&d.text, "bom.a2l").unwrap();
    assert!(!a2l.characteristics.is_empty());
    assert!(parse_a2l(&String::from_utf8(bytes).unwrap(), "raw.a2l").is_err());
}

/// An array INSTANCE of a TYPEDEF_CHARACTERISTIC makes one characteristic per element,
/// row-major (`x[0][0]` … `x[1][2]`), each with the typedef's kind and limits; an array too
/// large to be a calibration label's (5 000 elements) makes none.
#[test]
fn array_instances_are_unfolded_per_element() {
    let a2l = |dims: &str| {
        parse_a2l(
            &format!(
                "ASAP2_VERSION 1 71\n/begin PROJECT p \"\"\n/begin MODULE m \"\"\n\
                 /begin RECORD_LAYOUT RL FNC_VALUES 1 FLOAT32_IEEE ROW_DIR DIRECT /end RECORD_LAYOUT\n\
                 /begin TYPEDEF_CHARACTERISTIC T \"\" VALUE RL 0 NO_COMPU_METHOD -1 2 /end TYPEDEF_CHARACTERISTIC\n\
                 /begin INSTANCE x \"\" T 0x1000 MATRIX_DIM {dims} /end INSTANCE\n\
                 /end MODULE\n/end PROJECT\n"
            ),
            "arrays.a2l",
        )
        .unwrap()
    };
    let small = a2l("2 3");
    let names: Vec<&str> = small.characteristics.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "x[0][0]", "x[0][1]", "x[0][2]", "x[1][0]", "x[1][1]", "x[1][2]"
        ]
    );
    let c = &small.characteristics["x[1][2]"];
    assert_eq!(
        (c.kind.as_str(), c.lower, c.upper, c.line),
        ("VALUE", -1.0, 2.0, 6)
    );
    assert!(a2l("5000").characteristics.is_empty());
}
