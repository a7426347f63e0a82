//! Bytes as an A2L file: decoded as the tools write text, parsed by `a2lfile` into the
//! characteristics the check reads, and the shipped calibration checked against what
//! parses (a refusal is fine, a panic is not).
#![no_main]

use libfuzzer_sys::fuzz_target;
use sandvib_calib::{check_a2l, from_dcm, parse_a2l, text};

fuzz_target!(|data: &[u8]| {
    let text = text::decode(data).text;
    let Ok(a2l) = parse_a2l(&text, "fuzz.a2l") else {
        return;
    };
    let shipped = include_str!("../../data-samples/calibration/calibration.dcm");
    let c = from_dcm(shipped, "calibration.dcm").expect("the shipped calibration reads");
    let _ = check_a2l(&a2l, &c);
});
