//! Fixtures for the ingest tests: generated testrig logs, the sample pipeline's channel
//! maps, and a small MCAP builder for hand-made bad files.

#![allow(dead_code)]

use sandvib_ingest::generate::Recording;
use sandvib_ingest::{ChannelMap, IngestOptions};
use sandvib_model::{Params, Plant, Sand, Simulator, Surface, SurfaceSpec, Trajectory, Vehicle};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh directory for one test's files under cargo's scratch directory for integration
/// tests (`target/tmp`), emptied when a test asks for it again: one per tag and not per
/// process, so runs no longer pile up under /tmp (1 268 such directories had), and what a
/// failed test wrote is still there to look at.
pub fn tempdir(tag: &str) -> PathBuf {
    // The examples that share this module get no CARGO_TARGET_TMPDIR from cargo.
    let scratch = option_env!("CARGO_TARGET_TMPDIR").map_or_else(std::env::temp_dir, PathBuf::from);
    let d = scratch.join(format!("sandvib-ingest-{tag}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A channel map of the sample pipeline by name (`testrig`, `testrig_csv`).
pub fn sample_map(name: &str) -> ChannelMap {
    let text = std::fs::read_to_string(root().join("pipelines/sample.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let map = table["channels"][name].as_table().unwrap().clone();
    ChannelMap::try_from(map).unwrap()
}

/// The channel map of the MDF 4 sample runs (`mcu_logger` of data-samples/mdf/mdf.toml).
pub fn mdf_map() -> ChannelMap {
    let text = std::fs::read_to_string(root().join("data-samples/mdf/mdf.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    ChannelMap::try_from(table["channels"]["mcu_logger"].as_table().unwrap().clone()).unwrap()
}

pub fn ev() -> Params {
    let read = |p: &str| std::fs::read_to_string(root().join("data-samples").join(p)).unwrap();
    let (v, _) = Vehicle::from_toml(&read("vehicles/ev-csuv.toml"), "ev").unwrap();
    let (s, _) = Sand::from_toml(&read("sand/dry-sand.toml"), "sand").unwrap();
    Params::new(v, s)
}

/// A 6 s EV run: 60 Nm, then 180 Nm from 1 s, on a 5 mm surface, 1 kHz truth.
pub fn ev_truth() -> Trajectory {
    let p = ev();
    let plant = Plant::new(&p);
    let surface = Surface::new(&SurfaceSpec {
        rms: 0.005,
        wavelength_min: 0.2,
        wavelength_max: 1.0,
        seed: 3,
        length: 1000.0,
        // Equal amplitudes: the short-wavelength texture these tests were written for.
        waviness: 1.0,
        ..SurfaceSpec::band(0.0, 1.0, 1.0, 0)
    })
    .unwrap();
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let torque = |t: f64| if t < 1.0 { 60.0 } else { 180.0 };
    let x0 = plant.rolling_state(3.0, 60.0, surface.eval(0.0).0);
    sim.simulate(&torque, x0, 0.0, 1e-3, 6001).unwrap()
}

pub fn recording<'a>(truth: &'a Trajectory, request: &'a [f64], seed: u64) -> Recording<'a> {
    Recording {
        truth,
        torque_request: request,
        vib_control: false,
        tire_radius: 0.338,
        seed,
        metadata: BTreeMap::from([("run".to_string(), "test".to_string())]),
        attachments: vec![(
            "calibration.json".into(),
            "application/json".into(),
            b"{\"k\": 1}".to_vec(),
        )],
        start_ns: sandvib_ingest::generate::BASE_NS,
    }
}

pub fn opts() -> IngestOptions {
    IngestOptions::default()
}

/// A JSON-channel MCAP file: `topics` are (topic, messages as (log time ns, JSON text)).
/// `chunked = false` writes no chunks, summary or index (the streaming path).
pub fn json_mcap(path: &Path, topics: &[(&str, Vec<(u64, String)>)], chunked: bool) {
    let opts = if chunked {
        mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(4096))
    } else {
        mcap::WriteOptions::new()
            .use_chunks(false)
            .emit_summary_records(false)
            .emit_summary_offsets(false)
            .emit_statistics(false)
            .emit_message_indexes(false)
            .emit_chunk_indexes(false)
    };
    json_mcap_with(path, topics, opts);
}

/// [`json_mcap`] with the writer's options given.
pub fn json_mcap_with(
    path: &Path,
    topics: &[(&str, Vec<(u64, String)>)],
    opts: mcap::WriteOptions,
) {
    let mut w = opts
        .create(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
    let mut ids = Vec::new();
    for (topic, _) in topics {
        let schema = w.add_schema("msg", "jsonschema", b"{}").unwrap();
        ids.push(
            w.add_channel(schema, topic, "json", &BTreeMap::new())
                .unwrap(),
        );
    }
    // Interleave in the order given per topic, topic by topic per message index.
    let longest = topics.iter().map(|t| t.1.len()).max().unwrap_or(0);
    for k in 0..longest {
        for (i, (_, msgs)) in topics.iter().enumerate() {
            if let Some((t, data)) = msgs.get(k) {
                let header = mcap::records::MessageHeader {
                    channel_id: ids[i],
                    sequence: k as u32,
                    log_time: *t,
                    publish_time: *t,
                };
                w.write_to_known_channel(&header, data.as_bytes()).unwrap();
            }
        }
    }
    w.finish().unwrap();
}

/// A clean 4 s run on two topics at 100 Hz: `/pt` {tq, wm, ww} and `/gps` {v}.
pub fn simple_topics() -> Vec<(&'static str, Vec<(u64, String)>)> {
    let n = 400;
    let pt = (0..n)
        .map(|k| {
            let t = k as f64 * 0.01;
            (
                k as u64 * 10_000_000,
                format!(
                    "{{\"tq\": {}, \"wm\": {}, \"ww\": {}}}",
                    100.0 + t,
                    80.0 + t,
                    8.8 + 0.1 * t
                ),
            )
        })
        .collect();
    let gps = (0..n)
        .map(|k| {
            (
                k as u64 * 10_000_000,
                format!("{{\"v\": {}}}", 3.0 + 0.01 * k as f64),
            )
        })
        .collect();
    vec![("/pt", pt), ("/gps", gps)]
}

/// The channel map of [`simple_topics`].
pub fn simple_map() -> ChannelMap {
    let text = r#"
        [motor_torque]
        topic = "/pt"
        field = "tq"
        unit = "Nm"
        [motor_speed]
        topic = "/pt"
        field = "wm"
        unit = "rad/s"
        [wheel_speed]
        topic = "/pt"
        field = "ww"
        unit = "rad/s"
        [vehicle_speed]
        topic = "/gps"
        field = "v"
        unit = "m/s"
    "#;
    ChannelMap::try_from(text.parse::<toml::Table>().unwrap()).unwrap()
}
