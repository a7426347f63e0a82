//! Reads calibration files of any tool (DCM or CDFX, any encoding) and prints each entry: a
//! check by eye on files of other tools, and, with `--cdfx DIR`, each file written back as
//! CDFX into DIR (for `.ci/cdfx-valid.py`).
//!
//! `cargo run -p sandvib-calib --example read_any -- [--cdfx DIR] FILE...`
use std::path::Path;

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let out = match args.iter().position(|a| a == "--cdfx") {
        Some(i) if i + 1 < args.len() => {
            let dir = args.remove(i + 1);
            args.remove(i);
            Some(dir)
        }
        _ => None,
    };
    let mut failed = false;
    for f in &args {
        let bytes = match std::fs::read(f) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("{f}: {e}");
                failed = true;
                continue;
            }
        };
        let d = sandvib_calib::text::decode(&bytes);
        let parsed = if f.to_ascii_lowercase().ends_with(".dcm") {
            sandvib_calib::parse_dcm(&d.text, f)
        } else {
            sandvib_calib::parse_cdfx(&d.text, f)
        };
        let dcm = match parsed {
            Ok(dcm) => dcm,
            Err(e) => {
                eprintln!("{e}");
                failed = true;
                continue;
            }
        };
        println!(
            "{f}: {} entries (read as {})",
            dcm.entries.len(),
            d.encoding
        );
        for e in &dcm.entries {
            println!(
                "  {} {:?} {:?} size {:?} values {:?} texts {:?} x {:?} y {:?}",
                e.key(),
                e.kind,
                e.category,
                e.size,
                e.values,
                e.texts,
                e.x,
                e.y
            );
        }
        if let Some(dir) = &out {
            let name = Path::new(f)
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy();
            let path = Path::new(dir).join(format!("{name}.cdfx"));
            std::fs::write(&path, sandvib_calib::write_cdfx(&dcm, &name)).expect("writable");
        }
    }
    std::process::exit(i32::from(failed));
}
