//! `merge`: the controller into an ECU's own calibration. Only the controller's labels
//! differ afterwards (`diff`), every other byte is the ECU file's (encoding and line breaks
//! included), and a label the ECU file or its A2L refuses is named with its line, with
//! nothing merged.

mod common;

use common::{dir, read};
use sandvib_calib::merge::{Base, Format, merge};
use sandvib_calib::{
    CalibError, Calibration, Dcm, Entry, Provenance, diff, parse_a2l, parse_cdfx, parse_dcm, text,
    to_dcm, write_dcm,
};

fn shipped() -> Calibration {
    common::shipped(Provenance::default())
}

/// An ECU calibration as INCA exports it: thousands of labels of every kind (the
/// dcmReader sample's entries, renamed), the controller's labels among them with the ECU's
/// own attributes and older values, `°` in units, in Windows-1252 with CRLF line breaks.
fn ecu_dcm(copies: usize) -> Vec<u8> {
    let sample = text::decode(
        &std::fs::read(dir("../../data-samples/ecu-files/dcm/dcmreader-sample.dcm")).unwrap(),
    )
    .text;
    let sample = parse_dcm(&sample, "sample").unwrap();
    let mut ecu = Dcm {
        format: "2.0".into(),
        comments: vec![" INCA export, ECU calibration (generated for sandvib's tests)".into()],
        functions: sample.functions.clone(),
        ..Dcm::default()
    };
    let ours = parse_dcm(&to_dcm(&shipped()), "ours").unwrap();
    for i in 0..copies {
        for e in &sample.entries {
            ecu.entries.push(Entry {
                name: format!("{}_{i}", e.name),
                ..e.clone()
            });
        }
        if i == copies / 2 {
            for e in &ours.entries {
                ecu.entries.push(Entry {
                    values: e.values.iter().map(|v| v * 0.9).collect(),
                    long_name: Some(format!("ECU: {} (°)", e.name)),
                    functions: vec!["VIBCTL_Fkt".into()],
                    ..e.clone()
                });
            }
        }
    }
    let text = write_dcm(&ecu).replace('\n', "\r\n");
    text.chars()
        .map(|c| u8::try_from(u32::from(c)).unwrap())
        .collect()
}

/// `text` with the byte ranges of `spans` cut out.
fn without(text: &str, mut spans: Vec<std::ops::Range<usize>>) -> String {
    spans.sort_by_key(|s| s.start);
    let (mut out, mut at) = (String::new(), 0);
    for s in spans {
        out += &text[at..s.start];
        at = s.end;
    }
    out + &text[at..]
}

#[test]
fn into_an_ecu_dcm_only_the_controllers_labels_change() {
    let bytes = ecu_dcm(300);
    let base = Base {
        bytes: &bytes,
        origin: "ecu.dcm",
        format: Format::Dcm,
    };
    let m = merge(&base, &shipped(), None).unwrap();
    assert_eq!(
        (m.replaced.len(), m.added.len(), m.encoding),
        (15, 0, "windows-1252")
    );
    let (a, b) = (text::decode(&bytes), text::decode(&m.bytes));
    assert!(!b.replaced && b.encoding == "windows-1252");
    let (da, db) = (
        parse_dcm(&a.text, "a").unwrap(),
        parse_dcm(&b.text, "b").unwrap(),
    );
    assert!(da.entries.len() > 3_000, "{} labels", da.entries.len());
    let changed: std::collections::BTreeSet<String> =
        diff(&da, &db).into_iter().map(|c| c.name).collect();
    let ours: std::collections::BTreeSet<String> = m.replaced.iter().cloned().collect();
    assert_eq!(changed, ours);
    // The new values are the controller's, the ECU's attributes stay.
    let k = db.get("VIBCTL_K").unwrap();
    assert_eq!(
        (k.values[0], k.long_name.as_deref()),
        (1.0, Some("ECU: VIBCTL_K (°)"))
    );
    // Outside the replaced entries, the bytes are the ECU file's; CRLF inside them too.
    let spans = |d: &Dcm| {
        d.entries
            .iter()
            .filter(|e| ours.contains(&e.name))
            .map(|e| e.span.clone())
            .collect()
    };
    assert!(
        without(&a.text, spans(&da)) == without(&b.text, spans(&db)),
        "outside the replaced entries the file changed"
    );
    assert!(!b.text.replace("\r\n", "").contains('\n'));
}

#[test]
fn into_an_ecu_cdfx_labels_are_replaced_and_added() {
    let path = dir("../../data-samples/ecu-files/cdfx/own-cdf20-layout.cdfx");
    let bytes = std::fs::read(&path).unwrap();
    let a2l = parse_a2l(
        &read("../../data-samples/ecu/ev-vibctl.a2l"),
        "ev-vibctl.a2l",
    )
    .unwrap();
    let base = Base {
        bytes: &bytes,
        origin: "own-cdf20-layout.cdfx",
        format: Format::Cdfx,
    };
    let once = merge(&base, &shipped(), Some(&a2l)).unwrap();
    assert_eq!((once.replaced.len(), once.added.len()), (0, 15));
    // Merged again, the labels are there and are replaced in place.
    let again = Base {
        bytes: &once.bytes,
        ..base
    };
    let twice = merge(&again, &shipped(), Some(&a2l)).unwrap();
    assert_eq!((twice.replaced.len(), twice.added.len()), (15, 0));
    assert_eq!(
        twice.bytes, once.bytes,
        "the same values written the same way"
    );
    let (a, b) = (text::decode(&bytes), text::decode(&once.bytes));
    assert_eq!(b.encoding, "windows-1252");
    let (da, db) = (
        parse_cdfx(&a.text, "a").unwrap(),
        parse_cdfx(&b.text, "b").unwrap(),
    );
    let changed: std::collections::BTreeSet<String> =
        diff(&da, &db).into_iter().map(|c| c.name).collect();
    assert_eq!(changed.len(), 15);
    assert!(changed.iter().all(|n| n.starts_with("VIBCTL_")));
    // The ECU's own entries are where and as they were: the added block is all that is new.
    let added: Vec<_> = db
        .entries
        .iter()
        .filter(|e| e.name.starts_with("VIBCTL_"))
        .map(|e| e.span.clone())
        .collect();
    let start = b.text[..added[0].start].rfind('\n').unwrap() + 1;
    let block = start..added.last().unwrap().end + 1;
    assert!(
        without(&b.text, vec![block]) == a.text,
        "outside the added block the file changed"
    );
    let c = sandvib_calib::from_cdfx(&b.text, "merged.cdfx").unwrap();
    assert_eq!(c.coefficients, shipped().coefficients);
}

/// A block of another size in the ECU file, a label it lacks without an A2L, and a value
/// beyond the A2L's limit: each refused with the label and the line, nothing merged.
#[test]
fn what_the_ecu_file_or_its_a2l_refuses_is_named() {
    let ecu = "KONSERVIERUNG_FORMAT 2.0\n\nFESTWERTEBLOCK VIBCTL_FF_B 4\n   WERT 1 2 3 4\nEND\n\nFESTWERT VIBCTL_K\n   TEXT \"on\"\nEND\n";
    let base = Base {
        bytes: ecu.as_bytes(),
        origin: "ecu.dcm",
        format: Format::Dcm,
    };
    let Err(CalibError::Refused { problems, .. }) = merge(&base, &shipped(), None) else {
        panic!("accepted");
    };
    let all = problems.join("\n");
    assert!(all.contains("label `VIBCTL_FF_B`: ecu.dcm line 3 has a FESTWERTEBLOCK of 4 value(s), the controller writes a FESTWERTEBLOCK of 3 value(s)"), "{all}");
    assert!(
        all.contains("label `VIBCTL_K`: ecu.dcm line 7 has a FESTWERT of 1 value(s)"),
        "{all}"
    );
    assert!(
        all.contains("label(s) `VIBCTL_OMEGA_P1`, `VIBCTL_ZETA_P1`"),
        "{all}"
    );
    assert!(
        all.contains("`VIBCTL_TS`, `VIBCTL_FF_A`")
            && all.contains("not in ecu.dcm; give the ECU's A2L"),
        "{all}"
    );
    let a2l_text = read("tests/fixtures/a2l/out-of-limit.a2l");
    let a2l = parse_a2l(&a2l_text, "ecu.a2l").unwrap();
    let own = to_dcm(&shipped());
    let base = Base {
        bytes: own.as_bytes(),
        origin: "own.dcm",
        format: Format::Dcm,
    };
    let msg = merge(&base, &shipped(), Some(&a2l))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("is outside LOWER_LIMIT") && msg.contains("ecu.a2l line"),
        "{msg}"
    );
}

/// A character the ECU file's encoding cannot hold, and bytes that are not valid in it,
/// are refused: the file could not be written back as it was.
#[test]
fn a_file_that_cannot_be_written_back_as_it_was_is_refused() {
    let mut bytes = b"\xEF\xBB\xBFKONSERVIERUNG_FORMAT 2.0\n".to_vec();
    bytes.extend(b"FESTWERT X\n   WERT 1\nEND\n\xFF\n");
    let base = Base {
        bytes: &bytes,
        origin: "broken.dcm",
        format: Format::Dcm,
    };
    let msg = merge(&base, &shipped(), None).unwrap_err().to_string();
    assert!(
        msg.contains("broken.dcm") && msg.contains("not valid UTF-8"),
        "{msg}"
    );
}

/// The same ECU calibration of thousands of labels as a CDFX (its DCM written by
/// `write_cdfx`): the controller's 15 labels replaced in place, nothing else differs, and
/// outside their elements the file is as it was.
#[test]
fn into_an_ecu_cdfx_of_thousands_of_labels() {
    let dcm = text::decode(&ecu_dcm(300)).text;
    let dcm = parse_dcm(&dcm, "ecu.dcm").unwrap();
    let cdfx = sandvib_calib::write_cdfx(&dcm, "ECU");
    let base = Base {
        bytes: cdfx.as_bytes(),
        origin: "ecu.cdfx",
        format: Format::Cdfx,
    };
    let m = merge(&base, &shipped(), None).unwrap();
    assert_eq!(
        (m.replaced.len(), m.added.len(), m.encoding),
        (15, 0, "UTF-8")
    );
    let (a, b) = (parse_cdfx(&cdfx, "a").unwrap(), {
        let t = String::from_utf8(m.bytes.clone()).unwrap();
        parse_cdfx(&t, "b").unwrap()
    });
    assert!(a.entries.len() > 3_000, "{} labels", a.entries.len());
    let changed: std::collections::BTreeSet<String> =
        diff(&a, &b).into_iter().map(|c| c.name).collect();
    assert_eq!(changed, m.replaced.iter().cloned().collect());
    let text_b = String::from_utf8(m.bytes).unwrap();
    let spans = |d: &Dcm| {
        d.entries
            .iter()
            .filter(|e| changed.contains(&e.name))
            .map(|e| e.span.clone())
            .collect()
    };
    assert!(
        without(&cdfx, spans(&a)) == without(&text_b, spans(&b)),
        "outside the replaced elements the file changed"
    );
}

/// synarius-core's 10 000-label DCM and CDFX (`data-samples/ecu-files/`, another writer's
/// dialect): the controller's 15 labels added where the sample A2L has them, and replaced
/// in place when merged again; `diff` lists only them, the file outside the added block is
/// byte for byte the ECU's, and a value beyond an A2L limit is refused with the label, the
/// A2L line and the limit.
#[test]
fn into_a_real_ecu_file_of_ten_thousand_labels() {
    let a2l = parse_a2l(
        &read("../../data-samples/ecu/ev-vibctl.a2l"),
        "ev-vibctl.a2l",
    )
    .unwrap();
    let strict = parse_a2l(&read("tests/fixtures/a2l/out-of-limit.a2l"), "ecu.a2l").unwrap();
    for (file, format) in [
        ("dcm/synarius-10000.dcm", Format::Dcm),
        ("cdfx/synarius-10000.cdfx", Format::Cdfx),
    ] {
        let bytes = std::fs::read(dir(&format!("../../data-samples/ecu-files/{file}"))).unwrap();
        let parse = |t: &str| match format {
            Format::Dcm => parse_dcm(t, file).unwrap(),
            Format::Cdfx => parse_cdfx(t, file).unwrap(),
        };
        let base = Base {
            bytes: &bytes,
            origin: file,
            format,
        };
        let once = merge(&base, &shipped(), Some(&a2l)).unwrap();
        assert_eq!((once.replaced.len(), once.added.len()), (0, 15), "{file}");
        let (a, b) = (text::decode(&bytes).text, text::decode(&once.bytes).text);
        let (da, db) = (parse(&a), parse(&b));
        assert_eq!(da.entries.len(), 10_000, "{file}");
        assert_eq!(db.entries.len(), 10_015, "{file}");
        let changed: std::collections::BTreeSet<String> =
            diff(&da, &db).into_iter().map(|c| c.name).collect();
        let added: std::collections::BTreeSet<String> = once.added.iter().cloned().collect();
        assert_eq!(changed, added, "{file}");
        // The added entries are one block (after a blank line in a DCM, one entry per line
        // in a CDFX); outside it the file is the ECU's.
        let spans: Vec<_> = db
            .entries
            .iter()
            .filter(|e| added.contains(&e.name))
            .map(|e| e.span.clone())
            .collect();
        let mut start = b[..spans[0].start].rfind('\n').unwrap() + 1;
        if b[..start].ends_with("\n\n") {
            start -= 1;
        }
        let mut end = spans.last().unwrap().end;
        if b[end..].starts_with('\n') {
            end += 1;
        }
        let block = start..end;
        assert!(
            without(&b, vec![block]) == a,
            "{file}: outside the added block the file changed"
        );
        let again = Base {
            bytes: &once.bytes,
            ..base
        };
        let twice = merge(&again, &shipped(), Some(&a2l)).unwrap();
        assert_eq!((twice.replaced.len(), twice.added.len()), (15, 0), "{file}");
        assert_eq!(
            twice.bytes, once.bytes,
            "{file}: merged again, the same bytes"
        );
        let msg = merge(&base, &shipped(), Some(&strict))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("is outside LOWER_LIMIT") && msg.contains("ecu.a2l line"),
            "{file}: {msg}"
        );
    }
}
