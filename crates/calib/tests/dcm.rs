//! DCM and JSON calibration files: the written file is pinned, round trips are exact, the
//! usual hand-written variants read, and malformed files fail with a line number.

mod common;

use common::read;
use sandvib_calib::{
    Calibration, Provenance, diff, from_dcm, from_json, parse_dcm, to_dcm, to_json, write_dcm,
};
use sandvib_model::sim::Grid;
use sandvib_model::{Params, Sand, Vehicle};
use std::collections::BTreeMap;

/// The calibration of the shipped EV in the non-linear region, with a fixed provenance.
fn shipped() -> Calibration {
    common::shipped(Provenance {
        tool: "sandvib test".into(),
        source: "data-samples/vehicles/ev-csuv.toml + data-samples/sand/dry-sand.toml".into(),
        logs: BTreeMap::from([("ev-off-150".to_string(), "00ff".to_string())]),
        fit_quality: BTreeMap::from([("motor_speed".to_string(), 97.5)]),
        labels: BTreeMap::new(),
    })
}

#[test]
fn dcm_output_is_pinned() {
    insta::assert_snapshot!(to_dcm(&shipped()));
}

#[test]
fn write_read_write_is_the_identity() {
    let c = shipped();
    let text = to_dcm(&c);
    let back = from_dcm(&text, "roundtrip.dcm").unwrap();
    assert_eq!(back, c);
    assert_eq!(to_dcm(&back), text);
    let json = to_json(&c);
    assert_eq!(from_json(&json, "roundtrip.json").unwrap(), c);
}

#[test]
fn hand_written_dcm_reads() {
    let c = from_dcm(&read("tests/fixtures/hand-written.dcm"), "hand-written.dcm").unwrap();
    assert_eq!(c.omega_p1, 17.874389);
    assert_eq!(c.k, 1.0);
    assert_eq!(
        c.coefficients.feedforward.b,
        [0.9882685f32, -1.964567, 0.9766123]
    );
    assert_eq!(
        c.coefficients.band_pass.b,
        [0.01755959f32, 0.0, -0.01755959]
    );
    assert_eq!(c.provenance.tool, "INCA export");
}

/// Checks that `text` fails to parse at `line` with a message containing `needle`.
fn check_malformed(text: &str, line: usize, needle: &str) {
    let msg = match parse_dcm(text, "bad.dcm") {
        Ok(_) => panic!("accepted: {text}"),
        Err(e) => e.to_string(),
    };
    assert!(
        msg.starts_with(&format!("bad.dcm:{line}:")),
        "wrong line in: {msg}"
    );
    assert!(msg.contains(needle), "`{needle}` not in: {msg}");
}

#[test]
fn malformed_dcm_files_give_line_numbers() {
    let head = "KONSERVIERUNG_FORMAT 2.0\n";
    check_malformed(
        &format!("{head}FESTWERTEBLOCK X 3\n WERT 1 2\nEND\n"),
        2,
        "declares 3 value(s) but has 2",
    );
    check_malformed(
        &format!("{head}FESTWERT X\n WERT one\nEND\n"),
        3,
        "not a number",
    );
    check_malformed(&format!("{head}FESTWERT X\n WERT 1\n"), 2, "no END");
    check_malformed(&format!("{head}WERT 1\n"), 2, "outside an entry");
    check_malformed(&format!("{head}KENNBAUM X 3\nEND\n"), 2, "outside an entry");
    // The kinds of the whole format are read, and their counts checked.
    check_malformed(
        &format!("{head}KENNLINIE X 3\nEND\n"),
        2,
        "KENNLINIE X 3 declares 3 value(s) but has 0",
    );
    check_malformed(
        &format!("{head}KENNLINIE X 2\n ST/X 1 2 3\n WERT 5 6\nEND\n"),
        2,
        "declares 2 x axis point(s) but has 3",
    );
    check_malformed(
        &format!("{head}FESTWERTEBLOCK X 2 @ 2\n WERT 1 2 3\nEND\n"),
        2,
        "FESTWERTEBLOCK X 2 @ 2 declares 4 value(s) but has 3",
    );
    check_malformed(
        &format!("{head}FESTWERT X\n WERT 1\nFESTWERT Y\n"),
        4,
        "missing END",
    );
    // A file-level keyword inside an entry: a file pasted into it, not an attribute.
    check_malformed(
        &format!("{head}FESTWERT X\n WERT 1\nKONSERVIERUNG_FORMAT 2.0\nEND\n"),
        4,
        "`KONSERVIERUNG_FORMAT` inside `X` (opened at line 2): missing END",
    );
    check_malformed("FESTWERT X\n WERT 1\nEND\n", 1, "not a DCM file");
    // Another writer's attribute keyword is kept; a misspelt value keyword is kept too, and
    // the counts then refuse the entry naming it (synarius' invalid example has `WERTE`);
    // a line that is no keyword at all is refused where it is (its mutated file's
    // `[META_ONLY]`).
    check_malformed(
        &format!("{head}KENNLINIE X 3\n ST/X 0 1 2\n WERTE 1 2 3\nEND\n"),
        2,
        "declares 3 value(s) but has 0 (keywords the format does not have: `WERTE`)",
    );
    check_malformed(
        &format!("{head}FESTWERT X\n LANGNAME \"x\" \n [META_ONLY]\n WERT 1\nEND\n"),
        4,
        "X: `[META_ONLY]` is not a keyword of the format",
    );
    check_malformed(
        &format!("{head}FESTWERT X\n WERT 1\nEND\nFESTWERT X\n WERT 2\nEND\n"),
        5,
        "twice",
    );
    // A well-formed file that lacks an entry names it.
    let msg = from_dcm(
        &format!("{head}FESTWERT VIBCTL_K\n WERT 1\nEND\n"),
        "partial.dcm",
    )
    .unwrap_err()
    .to_string();
    assert!(
        msg.contains("partial.dcm") && msg.contains("VIBCTL_OMEGA_P1"),
        "{msg}"
    );
}

/// synarius' dialect: `EINHEIT` for the values' unit, `LANGNAME_X`, and `VAR NAME` without
/// a criterion, kept and written back; the key stays the name.
#[test]
fn another_writers_attributes_are_kept() {
    let text = "KONSERVIERUNG_FORMAT 2.0\nKENNLINIE L 2\n LANGNAME \"a curve\"\n EINHEIT Nm\n \
                LANGNAME_X \"Wheel speed\"\n VAR L\n ST/X 0 1\n WERT 5 6\nEND\n";
    let d = parse_dcm(text, "synarius.dcm").unwrap();
    let e = d.get("L").unwrap();
    assert_eq!((e.key().as_str(), e.unit.as_deref()), ("L", Some("Nm")));
    let kept = [
        ("LANGNAME_X".to_string(), "\"Wheel speed\"".to_string()),
        ("VAR".to_string(), "L".to_string()),
    ];
    assert_eq!(e.attributes, kept);
    let back = parse_dcm(&write_dcm(&d), "written").unwrap();
    assert_eq!(back.placeless(), d.placeless());
}

#[test]
fn diff_lists_changed_values() {
    let a = shipped();
    let mut b = a.clone();
    b.k = 0.8;
    b.coefficients.band_pass.b[0] *= 0.8;
    let (da, db) = (
        parse_dcm(&to_dcm(&a), "a").unwrap(),
        parse_dcm(&to_dcm(&b), "b").unwrap(),
    );
    let changes = diff(&da, &db);
    let names: Vec<(&str, Option<usize>)> =
        changes.iter().map(|c| (c.name.as_str(), c.index)).collect();
    assert_eq!(names, vec![("VIBCTL_BP_B", Some(0)), ("VIBCTL_K", None)]);
    assert!(diff(&da, &da).is_empty());
}

#[test]
fn closed_loop_from_the_dcm_file_equals_the_in_memory_calibration() {
    use sandvib_model::control::{Controller, closed_loop};
    use sandvib_model::{Plant, Simulator, Surface, SurfaceSpec};
    let (v, _) =
        Vehicle::from_toml(&read("../../data-samples/vehicles/ev-csuv.toml"), "ev").unwrap();
    let (s, _) = Sand::from_toml(&read("../../data-samples/sand/dry-sand.toml"), "sand").unwrap();
    let p = Params::new(v, s);
    let in_memory = shipped();
    let from_file = from_dcm(&to_dcm(&in_memory), "calibration.dcm").unwrap();
    let plant = Plant::new(&p);
    let surface = Surface::new(&SurfaceSpec {
        rms: 0.005,
        wavelength_min: 0.2,
        wavelength_max: 1.0,
        seed: 2,
        length: 1000.0,
        // Equal amplitudes: the short-wavelength texture these tests were written for.
        waviness: 1.0,
        ..SurfaceSpec::band(0.0, 1.0, 1.0, 0)
    })
    .unwrap();
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let x0 = plant.initial_state(80.0, 8.8, 3.0, 200.0, surface.eval(0.0).0);
    let run = |c: &Calibration| {
        let mut ctl = Controller::new(c.coefficients, 200.0, x0[0]);
        closed_loop(
            &sim,
            &|_t: f64| 200.0,
            Some(&mut ctl),
            x0,
            Grid {
                t0: 0.0,
                dt: c.ts,
                n: 3001,
            },
        )
        .unwrap()
    };
    let (a, b) = (run(&in_memory), run(&from_file));
    assert_eq!(a.0, b.0);
    // And the controller acts: the torque differs from the constant request.
    assert!(a.0.aux.iter().any(|x| (x.t_m - 200.0).abs() > 1.0));
}

/// The corpus file `data-samples/bad/block-length.dcm`: a block that declares three values
/// and holds two, refused with its line.
#[test]
fn corpus_block_length_mismatch() {
    let text = read("../../data-samples/bad/block-length.dcm");
    let err = sandvib_calib::from_dcm(&text, "data-samples/bad/block-length.dcm").unwrap_err();
    assert_eq!(
        err.to_string(),
        "data-samples/bad/block-length.dcm:52: FESTWERTEBLOCK VIBCTL_FF_B 3 declares 3 value(s) but has 2"
    );
}

/// Found by the `dcm_read` fuzz target (`fuzz/README.md`): a coefficient of -1.1e88 is a
/// finite number in the file but infinite as the f32 the ECU runs; it used to be accepted.
#[test]
fn fuzz_regression_coefficient_beyond_f32_is_refused() {
    let text = read("tests/fuzz-regressions/coefficient-beyond-f32.dcm");
    let err = from_dcm(&text, "coefficient-beyond-f32.dcm").unwrap_err();
    assert_eq!(
        err.to_string(),
        "coefficient-beyond-f32.dcm: `VIBCTL_OBS1_A` (line 82) value 1 is -1.1111111111111112e88, outside the range of an f32 coefficient"
    );
}
