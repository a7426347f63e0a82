//! How long the DCM reader takes on an ECU-sized file: 50 000 labels (a third scalars, a
//! third 16-value blocks, a third 8-point curves), generated in memory, read five times;
//! the fastest and the median are printed, and the time `diff` takes on it against itself. A benchmark, not a test (BENCHMARKS.md):
//!
//!     cargo run --release -p sandvib-calib --example dcm_speed

use std::fmt::Write as _;

fn main() {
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
    let mut times = Vec::new();
    for _ in 0..5 {
        let t = std::time::Instant::now();
        let d = sandvib_calib::parse_dcm(&text, "generated.dcm").expect("reads");
        times.push(t.elapsed().as_secs_f64());
        assert_eq!(d.entries.len(), 50_000);
    }
    times.sort_by(f64::total_cmp);
    let d = sandvib_calib::parse_dcm(&text, "generated.dcm").expect("reads");
    let t = std::time::Instant::now();
    let changes = sandvib_calib::diff(&d, &d);
    let diff_s = t.elapsed().as_secs_f64();
    assert!(changes.is_empty());
    println!("diff of the file with itself: {diff_s:.3} s");
    println!(
        "50 000 labels, {:.1} MB: fastest {:.3} s, median {:.3} s",
        text.len() as f64 / 1e6,
        times[0],
        times[2]
    );
}
