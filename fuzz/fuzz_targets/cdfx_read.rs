//! Bytes as a CDFX file of any tool: decoded (the XML's declared encoding), parsed whole;
//! what parses must write back (`write_cdfx`) to a file that parses to the same entries,
//! and each entry's span must be inside the text.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sandvib_calib::{diff, parse_cdfx, text, write_cdfx};


fuzz_target!(|data: &[u8]| {
    let text = text::decode(data).text;
    let Ok(d) = parse_cdfx(&text, "fuzz.cdfx") else {
        return;
    };
    assert!(diff(&d, &d).is_empty());
    for e in &d.entries {
        assert!(
            text.get(e.span.clone()).is_some(),
            "span of `{}` inside the text",
            e.name
        );
    }
    let again = parse_cdfx(&write_cdfx(&d, "fuzz"), "rewritten.cdfx")
        .expect("what write_cdfx writes reads");
    assert_eq!(again.placeless(), d.placeless());
});
