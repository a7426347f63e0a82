//! Text as a pipeline file: parsed and checked, with every channel map it holds.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = sandvib_pipeline::Pipeline::parse(text, "fuzz.toml");
});
