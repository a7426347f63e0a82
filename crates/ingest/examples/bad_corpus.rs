//! Writes the MCAP files of the bad-input corpus in `data-samples/bad/` (the text files there
//! are written by hand). Run from the repository root:
//!   cargo run -p sandvib-ingest --example bad_corpus
//! Each file starts from `good-short.mcap` (a 2.5 s testrig log) or from a small JSON log,
//! and breaks one thing.

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::Path;

fn main() {
    let dir = Path::new("data-samples/bad");
    let good = std::fs::read(dir.join("good-short.mcap")).expect("run from the repository root");

    // Cut in the middle of the data section.
    std::fs::write(dir.join("truncated.mcap"), &good[..good.len() / 2]).unwrap();

    // Not an MCAP file at all as far as the magic says.
    let mut magic = good.clone();
    magic[1..5].copy_from_slice(b"XCAP");
    std::fs::write(dir.join("wrong-magic.mcap"), &magic).unwrap();

    // One flipped byte inside an uncompressed chunk: only its CRC tells.
    let path = dir.join("bad-crc.mcap");
    common::json_mcap_with(
        &path,
        &common::simple_topics(),
        mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(1 << 20)),
    );
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunk = &summary.chunk_indexes[0];
    // Inside the records, past the chunk header: a digit of a JSON number.
    let at = (chunk.chunk_start_offset + chunk.chunk_length / 2) as usize;
    let i = (at..at + 200).find(|&i| bytes[i].is_ascii_digit()).unwrap();
    bytes[i] = if bytes[i] == b'7' { b'8' } else { b'7' };
    std::fs::write(&path, &bytes).unwrap();

    // A protobuf channel with the testrig's schema whose messages are JSON text.
    let stream = mcap::MessageStream::new(&good).unwrap();
    let first = stream
        .map(|m| m.unwrap())
        .find(|m| m.channel.topic == "/pt/state")
        .unwrap();
    let schema = first.channel.schema.clone().unwrap();
    let path = dir.join("schema-mismatch.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&path).unwrap(),
    ))
    .unwrap();
    let sid = w
        .add_schema(&schema.name, &schema.encoding, &schema.data)
        .unwrap();
    let ch = w
        .add_channel(sid, "/pt/state", "protobuf", &Default::default())
        .unwrap();
    for k in 0..300u32 {
        let t = u64::from(k) * 10_000_000;
        let text = format!(
            "{{\"motor_torque_nm\": {}, \"motor_speed_rpm\": 900}}",
            100 + k
        );
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k,
                log_time: t,
                publish_time: t,
            },
            text.as_bytes(),
        )
        .unwrap();
    }
    w.finish().unwrap();
    eprintln!("wrote the MCAP cases into {}", dir.display());
}
