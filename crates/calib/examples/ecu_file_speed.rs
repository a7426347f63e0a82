//! How long the readers take on ECU-sized files, generated in memory: a DCM and a CDFX of
//! 50 000 labels (a third scalars, a third 16-value blocks, a third 8-point curves; the
//! CDFX is the DCM written by `write_cdfx`) and an A2L of about 200 000 lines (characteristics
//! and measurements with their record layouts and conversions). Each is read five times;
//! the fastest and the median are printed, and for the DCM the time `diff` takes on it
//! against itself. A benchmark, not a test (BENCHMARKS.md):
//!
//!     cargo run --release -p sandvib-calib --example ecu_file_speed [dcm|cdfx|a2l]
//!
//! With one format named only that one is generated and read (for its memory, measured
//! from outside with `/usr/bin/time -v`).

use std::fmt::Write as _;

fn dcm_text() -> String {
    let mut text = String::from("KONSERVIERUNG_FORMAT 2.0\n\n");
    for i in 0..50_000 {
        let _ = match i % 3 {
            0 => writeln!(
                text,
                "FESTWERT S{i}\n   LANGNAME \"scalar {i}\"\n   WERT {i}.25\nEND\n"
            ),
            1 => writeln!(
                text,
                "FESTWERTEBLOCK B{i} 16\n   WERT {}\nEND\n",
                (0..16)
                    .map(|k| format!("{k}.5"))
                    .collect::<Vec<_>>()
                    .join(" ")
            ),
            _ => writeln!(
                text,
                "KENNLINIE C{i} 8\n   EINHEIT_X \"rpm\"\n   ST/X 0 1000 2000 3000 4000 5000 6000 7000\n   WERT 0 1 2 3 4 5 6 7\nEND\n"
            ),
        };
    }
    text
}

/// An A2L of `n` characteristics and as many measurements, ~10 lines each.
fn a2l_text(n: usize) -> String {
    let mut t = String::from(
        "ASAP2_VERSION 1 71\n/begin PROJECT P \"\"\n/begin MODULE M \"\"\n\
         /begin RECORD_LAYOUT RL_F32\n  FNC_VALUES 1 FLOAT32_IEEE COLUMN_DIR DIRECT\n/end RECORD_LAYOUT\n\
         /begin COMPU_METHOD CM_ID \"\"\n  IDENTICAL \"%8.4\" \"-\"\n/end COMPU_METHOD\n",
    );
    for i in 0..n {
        let _ = write!(
            t,
            "/begin CHARACTERISTIC C{i} \"characteristic {i}\"\n  VALUE\n  0x{:08X}\n  RL_F32\n  0\n  CM_ID\n  -1000\n  1000\n  FORMAT \"%8.4\"\n/end CHARACTERISTIC\n\
             /begin MEASUREMENT M{i} \"measurement {i}\"\n  FLOAT32_IEEE\n  CM_ID\n  0\n  0\n  -1e6\n  1e6\n  ECU_ADDRESS 0x{:08X}\n/end MEASUREMENT\n",
            0x1000_0000 + 4 * i,
            0x2000_0000 + 4 * i
        );
    }
    t + "/end MODULE\n/end PROJECT\n"
}

/// The fastest and the median of five calls of `f`.
fn time(mut f: impl FnMut()) -> (f64, f64) {
    let mut times: Vec<f64> = (0..5)
        .map(|_| {
            let t = std::time::Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (times[0], times[2])
}

fn main() {
    let only = std::env::args().nth(1);
    let wants = |f: &str| only.as_deref().is_none_or(|o| o == f);
    let dcm = dcm_text();
    if wants("dcm") {
        let (fast, median) = time(|| {
            let d = sandvib_calib::parse_dcm(&dcm, "generated.dcm").expect("reads");
            assert_eq!(d.entries.len(), 50_000);
        });
        println!(
            "DCM, 50 000 labels, {:.1} MB: fastest {fast:.3} s, median {median:.3} s",
            dcm.len() as f64 / 1e6
        );
        let d = sandvib_calib::parse_dcm(&dcm, "generated.dcm").expect("reads");
        let t = std::time::Instant::now();
        assert!(sandvib_calib::diff(&d, &d).is_empty());
        println!(
            "diff of the DCM with itself: {:.3} s",
            t.elapsed().as_secs_f64()
        );
    }
    if wants("cdfx") {
        let d = sandvib_calib::parse_dcm(&dcm, "generated.dcm").expect("reads");
        let cdfx = sandvib_calib::write_cdfx(&d, "generated");
        drop(d);
        let (fast, median) = time(|| {
            let c = sandvib_calib::parse_cdfx(&cdfx, "generated.cdfx").expect("reads");
            assert_eq!(c.entries.len(), 50_000);
        });
        println!(
            "CDFX, 50 000 labels, {:.1} MB: fastest {fast:.3} s, median {median:.3} s",
            cdfx.len() as f64 / 1e6
        );
    }
    if wants("a2l") {
        let a2l = a2l_text(10_600);
        let lines = a2l.lines().count();
        let (fast, median) = time(|| {
            let a = sandvib_calib::parse_a2l(&a2l, "generated.a2l").expect("reads");
            assert_eq!(a.characteristics.len(), 10_600);
        });
        println!(
            "A2L, {lines} lines, {:.1} MB: fastest {fast:.3} s, median {median:.3} s",
            a2l.len() as f64 / 1e6
        );
    }
}
