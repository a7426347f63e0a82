//! Text as a DCM file: parsed, read as a calibration, and a calibration that reads must
//! write back to a file that reads to the same calibration.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sandvib_calib::{from_dcm, parse_dcm, to_dcm};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = parse_dcm(text, "fuzz.dcm");
    if let Ok(c) = from_dcm(text, "fuzz.dcm") {
        let again = from_dcm(&to_dcm(&c), "rewritten.dcm").expect("what the writer writes reads");
        assert_eq!(again.coefficients, c.coefficients);
    }
});
