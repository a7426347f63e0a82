//! Inputs the fuzzer (`fuzz/`) found crashing, kept as they were found: each must now be
//! refused with exactly this error by `ingest` (MCAP and MDF 4), and by `inspect` where it reads the damaged part. `fuzz/README.md`
//! records the run that found each one.

mod common;

use sandvib_ingest::mcap_read::inspect;
use sandvib_ingest::{IngestOptions, ingest};
use std::path::Path;

const DIR: &str = "tests/fuzz-regressions";

/// Ingests and inspects `file`: ingest must fail with `expected`, and inspect with
/// `inspect_expected`, or succeed when that is `None` (the damage is in what only ingest
/// decodes).
fn check(file: &str, expected: &str, inspect_expected: Option<&str>) {
    let path = format!("{DIR}/{file}");
    let path = Path::new(&path);
    let map = common::sample_map("testrig");
    let err = ingest("fuzz", path, "testrig", &map, &IngestOptions::default())
        .map(|_| ())
        .expect_err(file);
    assert_eq!(err.to_string(), expected, "ingest {file}");
    let inspected = inspect(path).map(|_| ()).map_err(|e| e.to_string());
    assert_eq!(
        inspected,
        inspect_expected.map_or(Ok(()), |m| Err(m.to_string())),
        "inspect {file}"
    );
}

#[test]
fn mcap_crashes_found_by_the_fuzzer() {
    // Found by `mcap_ingest` after 172 executions: a mutation of the protobuf seed with a
    // corrupt record length inside a chunk and another outside. `ingest` refused it on the
    // outer one, but `inspect` ran no structure check and the mcap crate panicked reserving
    // the inner length (capacity overflow).
    check(
        "mcap-inspect-capacity-overflow.mcap",
        "tests/fuzz-regressions/mcap-inspect-capacity-overflow.mcap: not a valid MCAP file: record (opcode 0x00) at byte 78813 declares 5125639 bytes, but only 23469 remain",
        Some(
            "tests/fuzz-regressions/mcap-inspect-capacity-overflow.mcap: not a valid MCAP file: chunk at byte 56: the record (opcode 0x00) at byte 38194 of its 156046 uncompressed bytes declares 9871890383565226527 bytes, but only 117843 remain; the file is corrupt",
        ),
    );
    // Found by `mcap_ingest` after 161 executions of the second run, once the first was fixed:
    // one byte changed inside a zstd chunk of the JSON seed, so a decompressed record declared
    // 8.2e18 bytes and the mcap crate's allocation aborted the process (no panic to catch).
    let inner = "tests/fuzz-regressions/mcap-record-length-inside-chunk.mcap: not a valid MCAP file: chunk at byte 56: the record (opcode 0x3a) at byte 1870 of its 199193 uncompressed bytes declares 8246691441002688056 bytes, but only 197314 remain; the file is corrupt";
    check("mcap-record-length-inside-chunk.mcap", inner, Some(inner));
    // Found by `mcap_ingest` in the third run: a protobuf schema whose descriptor set makes
    // prost-reflect panic (index out of bounds). The ingest boundary caught it but blamed the
    // MCAP parser; the error now names the schema.
    check(
        "mcap-malformed-descriptor-set.mcap",
        "tests/fuzz-regressions/mcap-malformed-descriptor-set.mcap: channel `vehicle_speed`: cannot decode message on topic `/gnss/vel` (protobuf): schema `sandvib.testrig.GnssVel` is a malformed FileDescriptorSet (the descriptor decoder failed: index out of bounds: the len is 0 but the index is 0)",
        None,
    );
    // Found by `mcap_ingest` built with AddressSanitizer (whose allocator enforces
    // libFuzzer's malloc limit): a chunk index in the summary whose compression string
    // declares 3.1 GB. The mcap crate reserved it before reading.
    let summary = "tests/fuzz-regressions/mcap-summary-string-length.mcap: not a valid MCAP file: record (opcode 0x08) at byte 101964: a length at byte 44 of the record declares 3147307134 bytes, but only 70 remain; the file is corrupt";
    check("mcap-summary-string-length.mcap", summary, Some(summary));
    // Found right after that fix: a record length changed so that one record swallows the
    // rest of the file, summary and footer included. The walk saw a well-formed file; the
    // summary reader took the footer from its fixed place and parsed records the walk never
    // saw, one with a 4 GB string.
    let footer = "tests/fuzz-regressions/mcap-summary-outside-the-walk.mcap: not a valid MCAP file: the last record before the closing magic is not a footer (opcode 0x02, 29 bytes); the file is corrupt";
    check("mcap-summary-outside-the-walk.mcap", footer, Some(footer));
}

#[test]
fn mdf_crashes_found_by_the_fuzzer() {
    // Found by `mdf_ingest` after about 150 000 executions (84 s): a mutation of
    // good-short.mf4 whose start time plus a master time overflowed i64 ns in our own code
    // (`attempt to add with overflow`). It is refused now, naming the channel and the times.
    let file = "mdf-start-time-overflow.mf4";
    let path = format!("{DIR}/{file}");
    let err = ingest(
        "fuzz",
        Path::new(&path),
        "mcu_logger",
        &common::mdf_map(),
        &IngestOptions::default(),
    )
    .map(|_| ())
    .expect_err(file)
    .to_string();
    assert!(
        err.starts_with(&format!("{path}: channel `"))
            && err.contains("is outside the range of ns since 1970"),
        "{err}"
    );
    // inspect decodes every group's master, and one of them is corrupt elsewhere.
    let inspected = sandvib_ingest::mdf_read::inspect(Path::new(&path))
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert_eq!(
        inspected,
        format!(
            "{path}: not a valid MDF 4 file: master channel `time`: Decompression error: corrupt deflate stream"
        )
    );
}
