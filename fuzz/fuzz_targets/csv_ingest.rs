//! Bytes as a CSV log (the sample's `;`, decimal-comma export) through the whole ingest path.
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;
use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use std::sync::OnceLock;

static MAP: OnceLock<ChannelMap> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let map = MAP.get_or_init(|| common::channel_map("testrig_csv"));
    let path = common::scratch("csv", data);
    let _ = ingest("fuzz", &path, "testrig_csv", map, &IngestOptions::default());
});
