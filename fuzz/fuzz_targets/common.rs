// Shared by the ingest targets: the sample pipeline's channel maps, and a scratch file in
// memory-backed /dev/shm (ingest reads paths: it memory-maps MCAP files).

use sandvib_ingest::ChannelMap;
use std::path::PathBuf;

static SAMPLE: &str = include_str!("../../pipelines/sample.toml");

pub fn channel_map(name: &str) -> ChannelMap {
    let table: toml::Table = SAMPLE.parse().expect("the sample pipeline parses");
    ChannelMap::try_from(table["channels"][name].as_table().expect("a map").clone())
        .expect("the sample map is valid")
}

pub fn scratch(ext: &str, data: &[u8]) -> PathBuf {
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let path = dir.join(format!("sandvib-fuzz-{}.{ext}", std::process::id()));
    std::fs::write(&path, data).expect("scratch file");
    path
}
