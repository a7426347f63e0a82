//! Bytes as an MCAP log through the whole ingest path: an aligned run or an error, never a
//! panic, hang or runaway allocation.
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;
use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use std::sync::OnceLock;

static MAP: OnceLock<ChannelMap> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    common::let_caught_dependency_panics_unwind();
    let map = MAP.get_or_init(|| common::channel_map("testrig"));
    let path = common::scratch("mcap", data);
    let _ = ingest("fuzz", &path, "testrig", map, &IngestOptions::default());
    let _ = sandvib_ingest::mcap_read::inspect(&path);
});
