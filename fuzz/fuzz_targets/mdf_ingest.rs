//! Bytes as an MDF 4 log through the whole ingest path (falcon_mdf, the channel lookup by
//! name and group, unit checks, master time, alignment), then `inspect`: an aligned run or an
//! error, never a panic, hang or runaway allocation.
#![no_main]

#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;
use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use std::sync::OnceLock;

static MAP: OnceLock<ChannelMap> = OnceLock::new();
static MDF_PIPELINE: &str = include_str!("../../data-samples/mdf/mdf.toml");

fuzz_target!(|data: &[u8]| {
    let map = MAP.get_or_init(|| {
        let table: toml::Table = MDF_PIPELINE.parse().expect("the MDF pipeline parses");
        ChannelMap::try_from(table["channels"]["mcu_logger"].as_table().expect("a map").clone())
            .expect("the MDF map is valid")
    });
    let path = common::scratch("mf4", data);
    let _ = ingest("fuzz", &path, "mcu_logger", map, &IngestOptions::default());
    let _ = sandvib_ingest::mdf_read::inspect(&path);
});
