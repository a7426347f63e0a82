//! Inputs the fuzzer (`fuzz/`) found crashing, kept as they were found: each must now be
//! refused with exactly this error, by `ingest` and by `inspect` alike. `fuzz/README.md`
//! records the run that found each one.

mod common;

use sandvib_ingest::mcap_read::inspect;
use sandvib_ingest::{IngestOptions, ingest};
use std::path::Path;

const DIR: &str = "tests/fuzz-regressions";

/// Ingests and inspects `file`; both must fail with `expected`, never panic.
fn check(file: &str, expected: &str) {
    let path = format!("{DIR}/{file}");
    let path = Path::new(&path);
    let map = common::sample_map("testrig");
    let err = ingest("fuzz", path, "testrig", &map, &IngestOptions::default())
        .map(|_| ())
        .expect_err(file);
    assert_eq!(err.to_string(), expected, "ingest {file}");
    let err = inspect(path).map(|_| ()).expect_err(file);
    assert_eq!(err.to_string(), expected, "inspect {file}");
}

#[test]
fn mcap_crashes_found_by_the_fuzzer() {
    // Found by `mcap_ingest` after 172 executions, a mutation of the protobuf seed whose
    // records no longer line up. `ingest` already refused it, but `inspect` skipped the structure checks
    // and the mcap crate tried to allocate the declared uncompressed size (capacity overflow).
    check(
        "mcap-inspect-capacity-overflow.mcap",
        "tests/fuzz-regressions/mcap-inspect-capacity-overflow.mcap: not a valid MCAP file: record (opcode 0x00) at byte 78813 declares 5125639 bytes, but only 23469 remain",
    );
}
