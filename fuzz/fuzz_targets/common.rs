// Shared by the ingest targets: the sample pipeline's channel maps, and a scratch file in
// memory-backed /dev/shm (ingest reads paths: it memory-maps MCAP files).

use sandvib_ingest::ChannelMap;
use std::path::PathBuf;

// Not every target reads the sample pipeline's maps (`mdf_ingest` has its own).
#[allow(dead_code)]
static SAMPLE: &str = include_str!("../../pipelines/sample.toml");

#[allow(dead_code)]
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

/// libfuzzer-sys aborts on every panic, before any `catch_unwind` sees it. The ingest crate
/// is designed to catch panics raised inside the mcap crate (upstream bugs on inconsistent
/// chunk sizes) and inside prost-reflect (malformed descriptor sets) and turn them into
/// errors, so this hook lets exactly those unwind to their boundary, reports each new
/// location once, and keeps aborting on every other panic: a panic in our own code, in the
/// standard library or in any other dependency is still a crash.
#[allow(dead_code)]
pub fn let_caught_dependency_panics_unwind() {
    use std::collections::HashSet;
    use std::sync::{Mutex, Once};
    static ONCE: Once = Once::new();
    static SEEN: Mutex<Option<HashSet<String>>> = Mutex::new(None);
    ONCE.call_once(|| {
        let aborting = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let location = info
                .location()
                .map(|l| format!("{}:{}", l.file(), l.line()))
                .unwrap_or_default();
            if location.contains("/mcap-") || location.contains("/prost-reflect-") {
                let mut seen = SEEN.lock().unwrap_or_else(|e| e.into_inner());
                if seen
                    .get_or_insert_with(HashSet::new)
                    .insert(location.clone())
                {
                    eprintln!("dependency panic caught at the ingest boundary: {info}");
                }
            } else {
                aborting(info);
            }
        }));
    });
}
