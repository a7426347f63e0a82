//! Speed of MCAP ingest on a large log: a generated file of about 240 MB with 40 topics,
//! 6 of them mapped (the testrig powertrain, wheel, GNSS and IMU channels), the other 34
//! carrying incompressible 1 kB payloads at 100 Hz as camera or lidar topics would.
//!
//! Run with `cargo bench -p sandvib-ingest --bench ingest`. The file is generated once into
//! the system temp directory and reused.

use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn main() {
    divan::main();
}

const SECONDS: u64 = 70;
const UNMAPPED: usize = 34;

fn big_file() -> PathBuf {
    let path = std::env::temp_dir().join(format!("sandvib-bench-{SECONDS}s-{UNMAPPED}.mcap"));
    if path.exists() {
        return path;
    }
    let tmp = path.with_extension("partial");
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(4 << 20))
        .create(std::io::BufWriter::new(
            std::fs::File::create(&tmp).unwrap(),
        ))
        .unwrap();
    let json = w.add_schema("msg", "jsonschema", b"{}").unwrap();
    let mapped: Vec<(&str, u64)> = vec![
        ("/pt/state", 100),
        ("/pt/torque", 100),
        ("/chassis/wheels", 100),
        ("/gnss/vel", 10),
        ("/imu/body", 500),
        ("/imu/tire", 500),
    ];
    let ids: Vec<u16> = mapped
        .iter()
        .map(|(t, _)| w.add_channel(json, t, "json", &BTreeMap::new()).unwrap())
        .collect();
    let raw = w.add_schema("blob", "", b"").unwrap();
    let blobs: Vec<u16> = (0..UNMAPPED)
        .map(|i| {
            w.add_channel(raw, &format!("/sensor/{i:02}"), "raw", &BTreeMap::new())
                .unwrap()
        })
        .collect();
    let mut state = 0x1234_5678_9abc_def0u64;
    let mut noise = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut blob = vec![0u8; 1024];
    // Interleaved in time, as a logger writes: every chunk holds mapped and unmapped messages.
    for ms in 0..SECONDS * 1000 {
        let t = 1_700_000_000_000_000_000 + ms * 1_000_000;
        let seq = ms as u32;
        for (k, (_, rate)) in mapped.iter().enumerate() {
            if ms % (1000 / rate) == 0 {
                let x = ms as f64 * 1e-3;
                let body = match k {
                    0 => format!(
                        "{{\"motor_speed_rpm\": {}, \"vib_control\": false}}",
                        800.0 + x
                    ),
                    1 => format!("{{\"motor_torque_nm\": {}}}", 100.0 + x),
                    2 => format!("{{\"fl_rad_s\": {}, \"fr_rad_s\": {}}}", 9.0 + x, 9.0 + x),
                    3 => format!("{{\"speed_kmh\": {}}}", 10.0 + x),
                    _ => format!("{{\"z\": {}}}", 1.0 + 0.01 * (x * 20.0).sin()),
                };
                let h = mcap::records::MessageHeader {
                    channel_id: ids[k],
                    sequence: seq,
                    log_time: t,
                    publish_time: t,
                };
                w.write_to_known_channel(&h, body.as_bytes()).unwrap();
            }
        }
        if ms % 10 == 0 {
            for &id in &blobs {
                for b in blob.chunks_mut(8) {
                    b.copy_from_slice(&noise().to_le_bytes());
                }
                let h = mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: seq,
                    log_time: t,
                    publish_time: t,
                };
                w.write_to_known_channel(&h, &blob).unwrap();
            }
        }
    }
    w.finish().unwrap();
    drop(w);
    std::fs::rename(&tmp, &path).unwrap();
    path
}

fn map() -> ChannelMap {
    let text = r#"
        [motor_speed]
        topic = "/pt/state"
        field = "motor_speed_rpm"
        unit = "rpm"
        [vib_control]
        topic = "/pt/state"
        field = "vib_control"
        unit = "1"
        [motor_torque]
        topic = "/pt/torque"
        field = "motor_torque_nm"
        unit = "Nm"
        [wheel_speed]
        topic = "/chassis/wheels"
        fields = ["fl_rad_s", "fr_rad_s"]
        unit = "rad/s"
        [vehicle_speed]
        topic = "/gnss/vel"
        field = "speed_kmh"
        unit = "km/h"
        [accel_body]
        topic = "/imu/body"
        field = "z"
        unit = "g"
        gravity = "included"
        [accel_tire]
        topic = "/imu/tire"
        field = "z"
        unit = "g"
        gravity = "included"
    "#;
    ChannelMap::try_from(text.parse::<toml::Table>().unwrap()).unwrap()
}

#[divan::bench(sample_count = 5)]
fn mcap_240mb_6_of_40_topics(bencher: divan::Bencher) {
    let path = big_file();
    let bytes = std::fs::metadata(&path).unwrap().len();
    let map = map();
    let opts = IngestOptions {
        max_gap: 1.0,
        ..IngestOptions::default()
    };
    bencher
        .counter(divan::counter::BytesCount::new(bytes))
        .bench_local(|| ingest("big", &path, "bench", &map, &opts).unwrap());
}
