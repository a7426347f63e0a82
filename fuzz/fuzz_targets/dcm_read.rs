//! Bytes as a DCM file of any tool: decoded as the tools write text, parsed whole; what
//! parses must write back (`write_dcm`) to a file that parses to the same entries, `diff` of
//! it with itself must be empty, and a calibration that reads must write back to a file
//! that reads to the same calibration.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sandvib_calib::{diff, from_dcm, parse_dcm, text, to_dcm, write_dcm};


fuzz_target!(|data: &[u8]| {
    let text = text::decode(data).text;
    if let Ok(d) = parse_dcm(&text, "fuzz.dcm") {
        assert!(diff(&d, &d).is_empty());
        for e in &d.entries {
            assert!(
                text.get(e.span.clone()).is_some(),
                "span of `{}` inside the text",
                e.name
            );
        }
        let again =
            parse_dcm(&write_dcm(&d), "rewritten.dcm").expect("what write_dcm writes reads");
        assert_eq!(again.placeless(), d.placeless());
    }
    if let Ok(c) = from_dcm(&text, "fuzz.dcm") {
        let again = from_dcm(&to_dcm(&c), "rewritten.dcm").expect("what the writer writes reads");
        assert_eq!(again.coefficients, c.coefficients);
    }
});
