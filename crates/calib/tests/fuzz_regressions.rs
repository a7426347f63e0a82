//! Inputs the fuzz targets found (`tests/fuzz-regressions/`), each kept as a case: a DCM
//! or CDFX that reads must write back (`write_dcm`, `write_cdfx`) to one that reads to the
//! same entries, as the `dcm_read` and `cdfx_read` targets require. A new finding is a new
//! file.

use sandvib_calib::{parse_cdfx, parse_dcm, text, write_cdfx, write_dcm};

#[test]
fn every_finding_reads_back_as_it_was_written() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let text = text::decode(&std::fs::read(&path).unwrap()).text;
        let (a, b) = match path.extension().and_then(|x| x.to_str()) {
            Some("dcm") => {
                let a = parse_dcm(&text, &name).unwrap_or_else(|e| panic!("{e}"));
                let b =
                    parse_dcm(&write_dcm(&a), "written").unwrap_or_else(|e| panic!("{name}: {e}"));
                (a, b)
            }
            Some("cdfx") => {
                let a = parse_cdfx(&text, &name).unwrap_or_else(|e| panic!("{e}"));
                let b = parse_cdfx(&write_cdfx(&a, "w"), "written")
                    .unwrap_or_else(|e| panic!("{name}: {e}"));
                (a, b)
            }
            _ => continue,
        };
        assert_eq!(a.placeless(), b.placeless(), "{name}");
        n += 1;
    }
    assert!(n >= 3, "{n} findings");
}
