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

/// The corpus' expected errors (`data-samples/bad/expected.toml`).
fn expected() -> toml::Table {
    let text = std::fs::read_to_string(format!("{BAD}/expected.toml")).unwrap();
    text.parse().unwrap()
}

/// Every `[[log]]` case of `expected.toml`: the file ingested with its map is refused with
/// exactly its error.
#[test]
fn every_log_case_is_refused_with_its_error() {
    let table = expected();
    let cases = table["log"].as_array().expect("[[log]] cases");
    assert!(cases.len() >= 13, "{} cases", cases.len());
    for case in cases {
        let field = |k: &str| case[k].as_str().unwrap().to_string();
        let file = field("file");
        let error = field("error").replace("{path}", &format!("{BAD}/{file}"));
        check(&file, &field("map"), &error);
    }
}

/// Every `[[recovered]]` case: the damaged file's complete part is read, with its warning.
#[test]
fn every_recovered_case_is_read_with_its_warning() {
    let table = expected();
    let cases = table["recovered"].as_array().expect("[[recovered]] cases");
    for case in cases {
        let field = |k: &str| case[k].as_str().unwrap().to_string();
        let file = field("file");
        let path = format!("{BAD}/{file}");
        let warning = field("warning").replace("{path}", &path);
        let map_name = field("map");
        let ing = ingest(
            "recovered",
            std::path::Path::new(&path),
            &map_name,
            &map(&map_name),
            &IngestOptions::default(),
        )
        .unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(
            ing.warnings.iter().any(|w| w.message == warning),
            "{file}: {:?} lacks {warning}",
            ing.warnings
        );
    }
}

/// Every file of the corpus directory has an expected error in `expected.toml` (or is one of
/// the files the cases start from), so that no case sits there untested.
#[test]
fn every_corpus_file_has_an_expected_error() {
    let table = expected();
    let mut named = std::collections::BTreeSet::new();
    for kind in ["log", "cli", "recovered"] {
        for case in table[kind].as_array().unwrap() {
            named.insert(case["file"].as_str().unwrap().to_string());
        }
    }
    let not_cases = [
        "README.md",
        "expected.toml",
        "maps.toml",
        "mf4_cases.py",
        "good-short.mcap",
        "good-short.mf4",
    ];
    for entry in std::fs::read_dir(BAD).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            not_cases.contains(&name.as_str()) || named.contains(&name),
            "data-samples/bad/{name} has no entry in data-samples/bad/expected.toml"
        );
    }
    for name in &named {
        assert!(
            std::path::Path::new(BAD).join(name).is_file(),
            "expected.toml names {name}, which is not in data-samples/bad"
        );
    }
}

#[test]
fn the_good_mf4_file_is_accepted() {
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
}
