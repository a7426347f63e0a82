//! Every kind of bad input is refused with an error that names the file and the channel.

mod common;

use common::{json_mcap, simple_map, simple_topics};
use sandvib_ingest::{ChannelMap, IngestError, IngestOptions, ingest};
use std::path::Path;

/// Ingests `path` with `map` and checks that it fails with a message containing the file
/// name and every one of `needles`.
fn check_err(path: &Path, map: &ChannelMap, opts: &IngestOptions, needles: &[&str]) -> IngestError {
    let err = ingest("bad", path, "test", map, opts).expect_err("bad input was accepted");
    let msg = err.to_string();
    let file = path.file_name().unwrap().to_str().unwrap();
    assert!(
        msg.contains(file),
        "message does not name the file {file}: {msg}"
    );
    for n in needles {
        assert!(msg.contains(n), "message lacks `{n}`: {msg}");
    }
    err
}

fn write_simple(
    dir: &Path,
    name: &str,
    edit: impl FnOnce(&mut Vec<(&'static str, Vec<(u64, String)>)>),
) -> std::path::PathBuf {
    let mut topics = simple_topics();
    edit(&mut topics);
    let path = dir.join(name);
    json_mcap(&path, &topics, true);
    path
}

#[test]
fn a_clean_simple_log_is_accepted() {
    // The baseline every bad case below departs from.
    let dir = common::tempdir("ok");
    let path = write_simple(&dir, "ok.mcap", |_| {});
    let ing = ingest("ok", &path, "test", &simple_map(), &common::opts()).unwrap();
    assert!(
        (ing.run.duration() - 3.99).abs() < 1e-9,
        "{}",
        ing.run.duration()
    );
    assert!(ing.warnings.is_empty());
}

#[test]
fn missing_file_topic_field_and_column() {
    let dir = common::tempdir("missing");
    let map = simple_map();
    check_err(
        &dir.join("nope.mcap"),
        &map,
        &common::opts(),
        &["no such file"],
    );
    let no_gps = write_simple(&dir, "nogps.mcap", |t| t.retain(|(n, _)| *n != "/gps"));
    check_err(
        &no_gps,
        &map,
        &common::opts(),
        &["vehicle_speed", "/gps", "not in the log"],
    );
    let no_field = write_simple(&dir, "nofield.mcap", |t| {
        t[1].1 = (0..400)
            .map(|k| (k as u64 * 10_000_000, "{\"speed\": 3.0}".to_string()))
            .collect()
    });
    check_err(
        &no_field,
        &map,
        &common::opts(),
        &["vehicle_speed", "no field `v`"],
    );
    let csv = dir.join("cols.csv");
    std::fs::write(&csv, "time,tq,wm,ww\n0,1,2,3\n1,1,2,3\n").unwrap();
    let csv_map = csv_simple_map();
    check_err(
        &csv,
        &csv_map,
        &common::opts(),
        &["vehicle_speed", "no column `v`"],
    );
}

fn spec_col(name: &str) -> &'static str {
    match name {
        "motor_torque" => "tq",
        "motor_speed" => "wm",
        _ => "ww",
    }
}

#[test]
fn unknown_unit_and_unknown_signal() {
    let dir = common::tempdir("unit");
    let path = write_simple(&dir, "unit.mcap", |_| {});
    let mut map = simple_map();
    map.signals.values_mut().for_each(|s| {
        if s.field.as_deref() == Some("v") {
            s.unit = "furlong/fortnight".into();
        }
    });
    let msg = ingest("u", &path, "testmap", &map, &common::opts())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("testmap")
            && msg.contains("vehicle_speed")
            && msg.contains("furlong/fortnight"),
        "{msg}"
    );
    let table: toml::Table = "[engine_speed]\ntopic = \"/pt\"\nfield = \"x\"\nunit = \"rpm\"\n"
        .parse()
        .unwrap();
    let msg = ChannelMap::try_from(table).unwrap_err();
    assert!(
        msg.contains("engine_speed") && msg.contains("motor_speed"),
        "{msg}"
    );
}

#[test]
fn undecodable_encoding_and_mismatched_schema() {
    let dir = common::tempdir("enc");
    // A protobuf channel whose schema is not a FileDescriptorSet.
    let path = dir.join("schema.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&path).unwrap(),
    ))
    .unwrap();
    let bad = w
        .add_schema("x.Pt", "protobuf", b"definitely not a descriptor")
        .unwrap();
    let ch = w
        .add_channel(bad, "/pt", "protobuf", &Default::default())
        .unwrap();
    let js = w.add_schema("g", "jsonschema", b"{}").unwrap();
    let gps = w
        .add_channel(js, "/gps", "json", &Default::default())
        .unwrap();
    for k in 0..400u32 {
        let t = u64::from(k) * 10_000_000;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k,
                log_time: t,
                publish_time: t,
            },
            b"\x08\x01",
        )
        .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: gps,
                sequence: k,
                log_time: t,
                publish_time: t,
            },
            b"{\"v\": 3}",
        )
        .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    check_err(
        &path,
        &simple_map(),
        &common::opts(),
        &["/pt", "FileDescriptorSet"],
    );

    // JSON messages that are not JSON (the schema says one thing, the bytes another).
    let garbage = write_simple(&dir, "garbage.mcap", |t| {
        t[0].1[5].1 = "\u{1}\u{2}binary".into()
    });
    check_err(
        &garbage,
        &simple_map(),
        &common::opts(),
        &["/pt", "invalid JSON"],
    );
}

#[test]
fn truncated_and_corrupt_mcap() {
    let dir = common::tempdir("corrupt");
    let good = write_simple(&dir, "good.mcap", |_| {});
    let bytes = std::fs::read(&good).unwrap();
    // Cut in half: the complete records before the cut are read, with a warning.
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let ing = ingest("cut", &cut, "test", &simple_map(), &common::opts()).unwrap();
    assert!(ing.run.duration() < 3.0, "{}", ing.run.duration());
    assert!(
        ing.warnings[0].code == sandvib_model::WarningCode::CutFile
            && ing.warnings[0].message.contains("cut short"),
        "{:?}",
        ing.warnings
    );
    // Cut inside the header: nothing complete to read.
    let stub = dir.join("stub.mcap");
    std::fs::write(&stub, &bytes[..20]).unwrap();
    let err = check_err(&stub, &simple_map(), &common::opts(), &["MCAP"]);
    assert!(matches!(err, IngestError::Mcap { .. }), "{err:?}");
    let mut flipped = bytes.clone();
    for b in &mut flipped[200..600] {
        *b ^= 0x5a;
    }
    let bad = dir.join("flipped.mcap");
    std::fs::write(&bad, &flipped).unwrap();
    check_err(&bad, &simple_map(), &common::opts(), &[]);
    let magic = dir.join("magic.mcap");
    let mut m = bytes.clone();
    m[0] = b'X';
    std::fs::write(&magic, &m).unwrap();
    check_err(&magic, &simple_map(), &common::opts(), &["MCAP"]);
}

#[test]
fn empty_channel_and_non_finite_values() {
    let dir = common::tempdir("values");
    let empty = write_simple(&dir, "empty.mcap", |t| t[1].1.clear());
    check_err(&empty, &simple_map(), &common::opts(), &["vehicle_speed"]);
    let csv = dir.join("nan.csv");
    let mut text = String::from("time,tq,wm,ww,v\n");
    for k in 0..400 {
        let v = if k == 123 {
            "inf".to_string()
        } else {
            "3.0".to_string()
        };
        text += &format!("{},{},80,8.8,{}\n", k as f64 * 0.01, 100, v);
    }
    std::fs::write(&csv, text).unwrap();
    // One non-finite sample is masked, not refused: between its neighbours.
    let ing = ingest("nan", &csv, "test", &csv_simple_map(), &common::opts()).unwrap();
    assert_eq!(ing.run.masks.len(), 1, "{:?}", ing.run.masks);
    let m = &ing.run.masks[0];
    assert_eq!((m.channel.as_str(), m.samples), ("vehicle_speed", 1));
    assert!(
        (m.start - 1.22).abs() < 1e-9 && (m.end - 1.24).abs() < 1e-9,
        "{m:?}"
    );
    // A channel non-finite for most of the run is refused, naming its masks.
    let mut text = String::from("time,tq,wm,ww,v\n");
    for k in 0..400 {
        let v = if k > 100 { "nan" } else { "3.0" };
        text += &format!("{},{},80,8.8,{}\n", k as f64 * 0.01, 100, v);
    }
    let csv = dir.join("mostly-nan.csv");
    std::fs::write(&csv, text).unwrap();
    check_err(
        &csv,
        &csv_simple_map(),
        &common::opts(),
        &[
            "vehicle_speed",
            "too little left",
            "non-finite 1.000–3.990 s (299 samples)",
        ],
    );
}

fn csv_simple_map() -> ChannelMap {
    let mut map = simple_map();
    for (c, spec) in map.signals.iter_mut() {
        spec.topic = None;
        spec.field = None;
        spec.column = Some(if c.name() == "vehicle_speed" {
            "v".into()
        } else {
            spec_col(c.name()).into()
        });
    }
    map
}

#[test]
fn time_going_backwards_duplicates_and_gaps() {
    let dir = common::tempdir("time");
    let map = simple_map();
    // A small reordering is sorted, with a warning.
    let small = write_simple(&dir, "small.mcap", |t| t[1].1.swap(100, 101));
    let ing = ingest("s", &small, "test", &map, &common::opts()).unwrap();
    assert!(
        ing.warnings
            .iter()
            .any(|w| w.channel.as_deref() == Some("vehicle_speed") && w.message.contains("sorted")),
        "{:?}",
        ing.warnings
    );
    // A clock that jumps back by a second is refused.
    let back = write_simple(&dir, "back.mcap", |t| t[1].1[200].0 -= 1_000_000_000);
    check_err(
        &back,
        &map,
        &common::opts(),
        &["vehicle_speed", "backwards"],
    );
    // One time, two values.
    let dup = write_simple(&dir, "dup.mcap", |t| {
        let (time, _) = t[1].1[50].clone();
        t[1].1[51] = (time, "{\"v\": 9.0}".into());
    });
    check_err(
        &dup,
        &map,
        &common::opts(),
        &["vehicle_speed", "duplicate timestamp"],
    );
    // A gap longer than max_gap is masked; one over most of the run is refused.
    let gap = write_simple(&dir, "gap.mcap", |t| t[1].1.drain(100..180).for_each(drop));
    let ing = ingest("gap", &gap, "test", &map, &common::opts()).unwrap();
    assert_eq!(ing.run.masks.len(), 1, "{:?}", ing.run.masks);
    assert_eq!(ing.run.masks[0].reason, sandvib_model::MaskReason::Gap);
    assert!((ing.run.masks[0].end - ing.run.masks[0].start - 0.81).abs() < 1e-6);
    let long = write_simple(&dir, "long-gap.mcap", |t| {
        t[1].1.drain(50..350).for_each(drop)
    });
    check_err(
        &long,
        &map,
        &common::opts(),
        &["vehicle_speed", "too little left", "gap"],
    );
    let all_equal = write_simple(&dir, "equal.mcap", |t| {
        t[1].1.iter_mut().for_each(|m| m.0 = 5_000_000)
    });
    check_err(&all_equal, &map, &common::opts(), &["vehicle_speed"]);
}

#[test]
fn short_runs_and_implausible_runs() {
    let dir = common::tempdir("short");
    let path = write_simple(&dir, "short.mcap", |_| {});
    let opts = IngestOptions {
        min_duration: 10.0,
        ..common::opts()
    };
    check_err(&path, &simple_map(), &opts, &["min_duration"]);
    let still = write_simple(&dir, "still.mcap", |t| {
        t[1].1.iter_mut().for_each(|m| m.1 = "{\"v\": 0.01}".into())
    });
    check_err(
        &still,
        &simple_map(),
        &common::opts(),
        &["vehicle_speed", "never moves"],
    );
    let zero = write_simple(&dir, "zero.mcap", |t| {
        t[0].1
            .iter_mut()
            .for_each(|m| m.1 = "{\"tq\": 0, \"wm\": 80, \"ww\": 8.8}".into())
    });
    check_err(
        &zero,
        &simple_map(),
        &common::opts(),
        &["motor_torque", "zero"],
    );
}

#[test]
fn csv_ragged_rows_text_and_decimal_commas() {
    let dir = common::tempdir("csv");
    let map = csv_simple_map();
    let rows = |f: &dyn Fn(usize) -> String| -> String {
        let mut s = String::from("time,tq,wm,ww,v\n");
        for k in 0..400 {
            s += &f(k);
        }
        s
    };
    let ragged = dir.join("ragged.csv");
    std::fs::write(
        &ragged,
        rows(&|k| {
            if k == 7 {
                "0.07,1,2\n".into()
            } else {
                format!("{},100,80,8.8,3,9\n", k as f64 * 0.01)
            }
        }),
    )
    .unwrap();
    check_err(&ragged, &map, &common::opts(), &[]);
    let text = dir.join("text.csv");
    std::fs::write(
        &text,
        rows(&|k| {
            format!(
                "{},100,{},8.8,3\n",
                k as f64 * 0.01,
                if k == 9 { "n/a" } else { "80" }
            )
        }),
    )
    .unwrap();
    check_err(
        &text,
        &map,
        &common::opts(),
        &["motor_speed", "row 11", "\"n/a\" is not a number"],
    );
    // Decimal commas with `;` but the map says `,` and points: a clear hint.
    let commas = dir.join("commas.csv");
    let mut semi = map.clone();
    semi.csv.separator = ";".into();
    std::fs::write(
        &commas,
        "time;tq;wm;ww;v\n".to_string()
            + &(0..400)
                .map(|k| format!("{},{:02};100,5;80;8,8;3,0\n", k / 100, k % 100))
                .collect::<String>(),
    )
    .unwrap();
    check_err(&commas, &semi, &common::opts(), &["decimal_comma = true"]);
    // With the right setting it reads.
    semi.csv.decimal_comma = true;
    let ing = ingest("c", &commas, "test", &semi, &common::opts()).unwrap();
    assert_eq!(ing.run.signal("motor_torque").unwrap()[0], 100.5);
}

/// A CSV as a German-locale tool exports it, in Windows-1252 with `°` and `µ` in its header,
/// and the same in UTF-16 with a byte-order mark and in UTF-8 with one: the columns are
/// found by their names as written, and the values are the same as the UTF-8 file's.
#[test]
fn csv_in_the_encodings_tools_write() {
    let dir = common::tempdir("csv-encodings");
    let mut map = csv_simple_map();
    for (c, spec) in map.signals.iter_mut() {
        if c.name() == "motor_speed" {
            spec.column = Some("wm °/s µ".into());
        }
    }
    let mut text = String::from("time,tq,wm °/s µ,ww,v\n");
    for k in 0..400 {
        text += &format!("{},100,{},8.8,3\n", k as f64 * 0.01, 80 + k % 7);
    }
    let latin1: Vec<u8> = text
        .chars()
        .map(|c| u8::try_from(u32::from(c)).unwrap())
        .collect();
    let mut utf16 = vec![0xFF, 0xFE];
    utf16.extend(text.encode_utf16().flat_map(u16::to_le_bytes));
    let mut bom = vec![0xEF, 0xBB, 0xBF];
    bom.extend(text.as_bytes());
    let mut read = Vec::new();
    for (name, bytes) in [
        ("utf8.csv", text.as_bytes().to_vec()),
        ("latin1.csv", latin1),
        ("utf16.csv", utf16),
        ("bom.csv", bom),
    ] {
        let f = dir.join(name);
        std::fs::write(&f, bytes).unwrap();
        let ing = ingest("s", &f, "test", &map, &common::opts())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        read.push(format!("{:?}", ing.frame));
    }
    assert!(
        read.iter().all(|r| *r == read[0]),
        "the four files read alike"
    );
}
