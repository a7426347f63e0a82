//! MCAP edge cases: no summary (streaming), messages out of log-time order, unmapped topics
//! that are never decompressed, several channels sharing one schema.

mod common;

use common::{json_mcap, simple_map, simple_topics};
use sandvib_ingest::ingest;

#[test]
fn streaming_path_reads_a_file_without_summary() {
    let dir = common::tempdir("stream");
    let (indexed, streamed) = (dir.join("indexed.mcap"), dir.join("streamed.mcap"));
    json_mcap(&indexed, &simple_topics(), true);
    json_mcap(&streamed, &simple_topics(), false);
    assert!(
        mcap::Summary::read(&std::fs::read(&streamed).unwrap())
            .unwrap()
            .is_none_or(|s| s.chunk_indexes.is_empty())
    );
    let a = ingest("a", &indexed, "t", &simple_map(), &common::opts()).unwrap();
    let b = ingest("b", &streamed, "t", &simple_map(), &common::opts()).unwrap();
    assert_eq!(a.run.signals, b.run.signals);
}

#[test]
fn messages_out_of_log_time_order_are_sorted() {
    let dir = common::tempdir("order");
    let path = dir.join("order.mcap");
    let mut topics = simple_topics();
    // Swap pairs of neighbouring messages: file order is no longer log-time order.
    for k in (0..398).step_by(7) {
        topics[0].1.swap(k, k + 1);
    }
    json_mcap(&path, &topics, true);
    let ing = ingest("o", &path, "t", &simple_map(), &common::opts()).unwrap();
    let clean = dir.join("clean.mcap");
    json_mcap(&clean, &simple_topics(), true);
    let reference = ingest("c", &clean, "t", &simple_map(), &common::opts()).unwrap();
    assert_eq!(ing.run.signals, reference.run.signals);
    assert!(ing.warnings.iter().any(
        |w| w.code == sandvib_model::WarningCode::SortedSamples && w.message.contains("sorted")
    ));
}

#[test]
fn unmapped_chunks_are_not_decompressed() {
    let dir = common::tempdir("skip");
    let path = dir.join("skip.mcap");
    // The unmapped topic first, then the mapped ones: small chunks hold one topic each.
    let mut topics = vec![(
        "/camera",
        (0..400)
            .map(|k| {
                (
                    k as u64 * 10_000_000,
                    format!("{{\"blob\": \"{}\"}}", "x".repeat(200)),
                )
            })
            .collect(),
    )];
    topics.extend(simple_topics());
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Lz4))
        .chunk_size(Some(2048))
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let mut ids = Vec::new();
    for (t, _) in &topics {
        let s = w.add_schema("m", "jsonschema", b"{}").unwrap();
        ids.push(w.add_channel(s, t, "json", &Default::default()).unwrap());
    }
    for (i, (_, msgs)) in topics.iter().enumerate() {
        for (k, (t, d)) in msgs.iter().enumerate() {
            let h = mcap::records::MessageHeader {
                channel_id: ids[i],
                sequence: k as u32,
                log_time: *t,
                publish_time: *t,
            };
            w.write_to_known_channel(&h, d.as_bytes()).unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    // Corrupt the compressed body of every chunk that holds only the camera channel.
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut corrupted = 0;
    for idx in &summary.chunk_indexes {
        if idx.message_index_offsets.keys().all(|id| *id == ids[0]) {
            let start = (idx.chunk_start_offset + idx.chunk_length - idx.compressed_size) as usize;
            for b in &mut bytes[start..start + idx.compressed_size as usize] {
                *b = 0xff;
            }
            corrupted += 1;
        }
    }
    assert!(corrupted >= 2, "test setup: {corrupted} camera-only chunks");
    std::fs::write(&path, &bytes).unwrap();
    // Indexed reading never touches them ...
    let ing = ingest("s", &path, "t", &simple_map(), &common::opts()).unwrap();
    assert_eq!(
        ing.run.signal("vehicle_speed").unwrap().len(),
        ing.run.t.len()
    );
    // ... while mapping the camera topic hits the corruption.
    let mut map = simple_map();
    let table: toml::Table = "topic = \"/camera\"\nfield = \"n\"\nunit = \"m/s^2\"\n"
        .parse()
        .unwrap();
    map.signals.insert(
        sandvib_ingest::Canonical::AccelBody,
        table.try_into().unwrap(),
    );
    assert!(ingest("s", &path, "t", &map, &common::opts()).is_err());
}

#[test]
fn several_channels_on_one_schema() {
    let dir = common::tempdir("schema");
    let path = dir.join("shared.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&path).unwrap(),
    ))
    .unwrap();
    let schema = w.add_schema("testrig.Sample", "jsonschema", b"{}").unwrap();
    let topics = simple_topics();
    let ids: Vec<u16> = topics
        .iter()
        .map(|(t, _)| {
            w.add_channel(schema, t, "json", &Default::default())
                .unwrap()
        })
        .collect();
    for k in 0..400 {
        for (i, (_, msgs)) in topics.iter().enumerate() {
            let (t, d) = &msgs[k];
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ids[i],
                    sequence: k as u32,
                    log_time: *t,
                    publish_time: *t,
                },
                d.as_bytes(),
            )
            .unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    let ing = ingest("s", &path, "t", &simple_map(), &common::opts()).unwrap();
    let v = ing.run.signal("vehicle_speed").unwrap();
    assert!(
        (v[0] - 3.0).abs() < 1e-9 && (v[v.len() - 1] - 6.99).abs() < 1e-9,
        "{} {}",
        v[0],
        v[v.len() - 1]
    );
}

#[test]
fn a_fast_channel_is_low_passed_before_decimation() {
    // A 5 kHz accelerometer with a 3 Hz body motion and a 2 kHz vibration on top. Sampled
    // onto a 1 kHz grid without an anti-alias filter, the 2 kHz tone would alias to DC and
    // shift every sample by up to its amplitude; with the filter only the 3 Hz motion stays.
    let dir = common::tempdir("alias");
    let path = dir.join("alias.mcap");
    let mut topics = simple_topics();
    let imu = (0..20_000u64)
        .map(|k| {
            let t = k as f64 / 5000.0;
            let z = 0.1 * (std::f64::consts::TAU * 3.0 * t).sin()
                + 0.5 * (std::f64::consts::TAU * 2000.0 * t + 0.3).sin();
            (k * 200_000, format!("{{\"z\": {z}}}"))
        })
        .collect();
    topics.push(("/imu", imu));
    json_mcap(&path, &topics, true);
    let mut map = simple_map();
    let table: toml::Table = "topic = \"/imu\"\nfield = \"z\"\nunit = \"m/s^2\"\n"
        .parse()
        .unwrap();
    map.signals.insert(
        sandvib_ingest::Canonical::AccelBody,
        table.try_into().unwrap(),
    );
    let ing = ingest("a", &path, "t", &map, &common::opts()).unwrap();
    let got = ing.run.signal("accel_body").unwrap();
    let t0 = (ing.run.t0_ns as f64) * 1e-9;
    let worst = ing
        .run
        .t
        .iter()
        .zip(got)
        .skip(100)
        .take(3000)
        .map(|(t, z)| (z - 0.1 * (std::f64::consts::TAU * 3.0 * (t + t0)).sin()).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 0.02,
        "residual of the 2 kHz tone after alignment: {worst}"
    );
}

/// Crafted files against the record guard: a chunk that declares a terabyte uncompressed
/// (the mcap crate would allocate it), a chunk whose records overrun its record (the mcap
/// crate panics), and a record longer than the file. Each is an error naming the byte.
/// Writes `bytes` to `path` and checks that ingest refuses it as an invalid MCAP file with
/// exactly `expected`.
fn check_refused(path: &std::path::Path, bytes: &[u8], expected: &str) {
    std::fs::write(path, bytes).unwrap();
    let err = sandvib_ingest::ingest("x", path, "test", &common::simple_map(), &common::opts())
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        format!("{}: not a valid MCAP file: {expected}", path.display())
    );
}

#[test]
fn implausible_record_and_chunk_sizes_are_refused_before_parsing() {
    let dir = common::tempdir("guards");
    let good = dir.join("good.mcap");
    common::json_mcap(&good, &common::simple_topics(), true);
    let bytes = std::fs::read(&good).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunk = summary.chunk_indexes[0].chunk_start_offset as usize;
    let body = chunk + 9;
    let check = |name: &str, edit: &dyn Fn(&mut Vec<u8>), expected: &str| {
        let mut b = bytes.clone();
        edit(&mut b);
        check_refused(&dir.join(name), &b, expected);
    };
    let put = |b: &mut Vec<u8>, at: usize, v: u64| b[at..at + 8].copy_from_slice(&v.to_le_bytes());
    check(
        "huge-chunk.mcap",
        &|b| put(b, body + 16, 1 << 40),
        &format!(
            "chunk at byte {chunk} declares 1099511627776 bytes uncompressed from {} compressed: implausible (limits 1073741824 bytes, 1024× expansion); the file is corrupt",
            {
                let clen =
                    u32::from_le_bytes(bytes[body + 28..body + 32].try_into().unwrap()) as usize;
                u64::from_le_bytes(
                    bytes[body + 32 + clen..body + 40 + clen]
                        .try_into()
                        .unwrap(),
                )
            }
        ),
    );
    let clen = u32::from_le_bytes(bytes[body + 28..body + 32].try_into().unwrap()) as usize;
    let rec_len = u64::from_le_bytes(bytes[chunk + 1..chunk + 9].try_into().unwrap());
    check(
        "overrun-chunk.mcap",
        &|b| put(b, body + 32 + clen, rec_len),
        &format!(
            "chunk at byte {chunk} declares {rec_len} bytes of records in a record of {rec_len} bytes"
        ),
    );
    check(
        "long-record.mcap",
        &|b| put(b, 9, u64::MAX / 2),
        &format!(
            "record (opcode 0x01) at byte 8 declares {} bytes, but only {} remain",
            u64::MAX / 2,
            bytes.len() - 8 - 17
        ),
    );
}

/// Guards the fuzzer showed were missing, on crafted files: a record inside a chunk longer
/// than the chunk and an attachment whose data length overruns its record (the mcap crate
/// would reserve either and abort on allocation), and a summary index that points outside
/// the file (the mcap crate adds offset and length unchecked).
#[test]
fn corrupt_lengths_inside_chunks_and_summary_indexes_are_refused() {
    let dir = common::tempdir("inner");
    let good = dir.join("good.mcap");
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .chunk_size(Some(4096))
        .calculate_summary_section_crc(false)
        .create(std::io::BufWriter::new(
            std::fs::File::create(&good).unwrap(),
        ))
        .unwrap();
    for (i, (topic, msgs)) in common::simple_topics().iter().enumerate() {
        let schema = w.add_schema("msg", "jsonschema", b"{}").unwrap();
        let id = w
            .add_channel(schema, topic, "json", &Default::default())
            .unwrap();
        for (k, (t, data)) in msgs.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: (k + i) as u32,
                log_time: *t,
                publish_time: *t,
            };
            w.write_to_known_channel(&header, data.as_bytes()).unwrap();
        }
    }
    w.attach(&mcap::Attachment {
        log_time: 0,
        create_time: 0,
        name: "calibration.dcm".into(),
        media_type: "text/plain".into(),
        data: std::borrow::Cow::Borrowed(b"KONSERVIERUNG_FORMAT 2.0\n"),
    })
    .unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: "run".into(),
        metadata: [("driver".to_string(), "a".to_string())].into(),
    })
    .unwrap();
    w.finish().unwrap();
    drop(w);
    let bytes = std::fs::read(&good).unwrap();
    sandvib_ingest::ingest("ok", &good, "test", &common::simple_map(), &common::opts()).unwrap();

    let check =
        |name: &str, b: Vec<u8>, expected: String| check_refused(&dir.join(name), &b, &expected);
    let u64_at = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());

    // The first record inside the first chunk declares far more than the chunk holds.
    let chunk =
        mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes[0].chunk_start_offset as usize;
    let body = chunk + 9;
    let uncompressed = u64_at(&bytes, body + 16);
    let clen = u32::from_le_bytes(bytes[body + 28..body + 32].try_into().unwrap()) as usize;
    let first = body + 40 + clen;
    let mut b = bytes.clone();
    b[first + 1..first + 9].copy_from_slice(&(u64::MAX / 4).to_le_bytes());
    check(
        "inner-record.mcap",
        b,
        format!(
            "chunk at byte {chunk}: the record (opcode 0x{:02x}) at byte 0 of its {uncompressed} uncompressed bytes declares {} bytes, but only {} remain; the file is corrupt",
            bytes[first],
            u64::MAX / 4,
            uncompressed - 9
        ),
    );

    // The first record with opcode `op` at the top level.
    let find = |op: u8| {
        let mut pos = 8;
        while bytes[pos] != op {
            pos += 9 + u64_at(&bytes, pos + 1) as usize;
        }
        pos
    };

    // The attachment's u64 data length (opcode 0x09: two times, name, media type, data)
    // declares a terabyte: refused before the mcap crate reserves it.
    let pos = find(0x09);
    let len = u64_at(&bytes, pos + 1) as usize;
    let at = 16 + 4 + "calibration.dcm".len() + 4 + "text/plain".len();
    let mut b = bytes.clone();
    b[pos + 9 + at..pos + 17 + at].copy_from_slice(&(1u64 << 40).to_le_bytes());
    check(
        "attachment-length.mcap",
        b,
        format!(
            "record (opcode 0x09) at byte {pos}: a length at byte {at} of the record declares 1099511627776 bytes, but only {} remain; the file is corrupt",
            len - at - 8
        ),
    );

    // The metadata index (opcode 0x0d) in the summary points past the end of the file.
    let pos = find(0x0d);
    let mut b = bytes.clone();
    b[pos + 9..pos + 17].copy_from_slice(&(u64::MAX - 3).to_le_bytes());
    let length = u64_at(&bytes, pos + 17);
    check(
        "metadata-index.mcap",
        b,
        format!(
            "the metadata index for `run` points at bytes {}+{length}, outside the file ({} bytes); the summary is corrupt",
            u64::MAX - 3,
            bytes.len()
        ),
    );
}
