//! The bad-input corpus (`data-samples/bad/`, one small file per case): each is refused with
//! exactly this error. Paths are relative to the crate, as cargo runs tests from there, so
//! the messages are the same on every machine.

mod common;

use sandvib_ingest::{ChannelMap, IngestOptions, ingest};

const BAD: &str = "../../data-samples/bad";

fn map(name: &str) -> ChannelMap {
    if name == "testrig" {
        return common::sample_map("testrig");
    }
    if name == "mcu_logger" {
        return common::mdf_map();
    }
    let text = std::fs::read_to_string(format!("{BAD}/maps.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    ChannelMap::try_from(table["channels"][name].as_table().unwrap().clone()).unwrap()
}

/// Ingests `file` of the corpus with the channel map `map_name` and checks the whole message.
fn check(file: &str, map_name: &str, expected: &str) {
    let path = format!("{BAD}/{file}");
    let err = ingest(
        "bad",
        std::path::Path::new(&path),
        map_name,
        &map(map_name),
        &IngestOptions::default(),
    )
    .map(|_| ())
    .expect_err(file);
    assert_eq!(err.to_string(), expected, "{file}");
}

#[test]
fn the_good_file_the_corpus_starts_from_is_accepted() {
    let path = format!("{BAD}/good-short.mcap");
    let ing = ingest(
        "good",
        std::path::Path::new(&path),
        "testrig",
        &map("testrig"),
        &IngestOptions::default(),
    )
    .unwrap();
    assert!(ing.run.duration() > 2.0);
}

#[test]
fn mcap_cases() {
    check(
        "truncated.mcap",
        "testrig",
        "../../data-samples/bad/truncated.mcap: not a valid MCAP file: does not end with the MCAP magic: the file is truncated (51149 bytes) or still being written",
    );
    check(
        "wrong-magic.mcap",
        "testrig",
        "../../data-samples/bad/wrong-magic.mcap: not a valid MCAP file: does not start with the MCAP magic \"\\x89MCAP0\\r\\n\" (first bytes 89 58 43 41 50 30 0d 0a): another format?",
    );
    check(
        "bad-crc.mcap",
        "simple_json",
        "../../data-samples/bad/bad-crc.mcap: not a valid MCAP file: Chunk CRC failed (expected B3CBC1C6, got ECB7A4AB)",
    );
    check(
        "schema-mismatch.mcap",
        "testrig",
        "../../data-samples/bad/schema-mismatch.mcap: channel `torque_request`: cannot decode message on topic `/pt/state` (protobuf): message 0 at log time 0 ns: invalid protobuf `sandvib.testrig.PtState`: failed to decode Protobuf message: buffer underflow",
    );
}

#[test]
fn csv_cases() {
    check(
        "ragged-row.csv",
        "simple_csv",
        "../../data-samples/bad/ragged-row.csv: not a valid CSV file: line 9 has 3 fields, the header has 5: a ragged row (is the file cut short or hand-edited, or is the separator ',' wrong?)",
    );
    check(
        "non-numeric.csv",
        "simple_csv",
        "../../data-samples/bad/non-numeric.csv: channel `motor_speed`: column `wm` row 11: \"n/a\" is not a number",
    );
    check(
        "decimal-comma.csv",
        "semicolon_csv",
        "../../data-samples/bad/decimal-comma.csv: channel `time`: column `time` row 2: \"0,00\" is not a number (decimal commas? set decimal_comma = true in the map's [csv] table)",
    );
    check(
        "never-moves.csv",
        "simple_csv",
        "../../data-samples/bad/never-moves.csv: channel `vehicle_speed`: the vehicle never moves (largest speed 0.010 m/s < 0.5 m/s)",
    );
    check(
        "zero-torque.csv",
        "simple_csv",
        "../../data-samples/bad/zero-torque.csv: channel `motor_torque`: the motor torque is zero throughout the run",
    );
    check(
        "equal-timestamps.csv",
        "simple_csv",
        "../../data-samples/bad/equal-timestamps.csv: channel `motor_torque`: all 300 samples have the same timestamp (t = 0.000000 s): the time source is not a clock",
    );
}

#[test]
fn mf4_cases() {
    let path = format!("{BAD}/good-short.mf4");
    let good = ingest(
        "good",
        std::path::Path::new(&path),
        "mcu_logger",
        &map("mcu_logger"),
        &IngestOptions::default(),
    )
    .unwrap();
    assert!(good.run.duration() > 2.0);
    check(
        "truncated.mf4",
        "mcu_logger",
        "../../data-samples/bad/truncated.mf4: not a valid MDF 4 file: File is truncated: expected 24 bytes at offset 0x8448, got 0",
    );
    // A link beyond the end of the file reads as a block cut off by the end.
    check(
        "bad-link.mf4",
        "mcu_logger",
        "../../data-samples/bad/bad-link.mf4: not a valid MDF 4 file: File is truncated: expected 24 bytes at offset 0xa870, got 0",
    );
    check(
        "block-length.mf4",
        "mcu_logger",
        "../../data-samples/bad/block-length.mf4: not a valid MDF 4 file: Invalid block size: ##CN has size 16, expected at least 24",
    );
    check(
        "dz-size.mf4",
        "mcu_logger",
        "../../data-samples/bad/dz-size.mf4: channel `torque_request`: reading `TorqueRequest`: Decompression error: Decompressed size mismatch: expected 5781 bytes, got 5773",
    );
}
