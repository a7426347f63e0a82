//! MF4 files of other writers (`data-samples/mdf-files/`: CANedge loggers, CANape, INCA-era
//! and asammdf files from asammdf's test data): every file is inspected; its channel groups,
//! channel names and sample counts equal those PyPI asammdf reads (`FILE.channels.json`,
//! `expected.py`), and so do the values and unit strings of its numeric channels; and the
//! defects found on them stay fixed: a structure member named after another structure keeps
//! its name as in the file, a channel of bytes is refused as not numeric, the variable-length
//! signal-data groups are not listed as unnamed empty groups, and a name in several groups is
//! refused with the groups named. A new file is a new case.

mod common;

use sandvib_ingest::mdf_read::inspect;
use sandvib_ingest::{ChannelMap, ingest};
use std::path::PathBuf;

fn dir() -> PathBuf {
    common::root().join("data-samples/mdf-files")
}

fn files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("mf4")))
        .collect();
    v.sort();
    v
}

#[test]
fn every_file_reads_as_asammdf_reads_it() {
    let files = files();
    assert!(files.len() >= 10, "{} MF4 files", files.len());
    let mut writers = std::collections::BTreeSet::new();
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let json = dir().join(format!("{name}.channels.json"));
        let want: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        writers.insert(want["writer"].as_str().unwrap().to_string());
        let info = inspect(f).unwrap_or_else(|e| panic!("{name}: {e}"));
        let groups = want["groups"].as_array().unwrap();
        let (listed, vlsd): (Vec<_>, Vec<_>) = groups
            .iter()
            .partition(|g| !g["channels"].as_array().unwrap().is_empty());
        assert_eq!(info.vlsd_groups, vlsd.len(), "{name}: signal-data groups");
        assert_eq!(info.groups.len(), listed.len(), "{name}: groups");
        for (got, want) in info.groups.iter().zip(listed) {
            let names: Vec<&str> = got.channels.iter().map(|c| c.name.as_str()).collect();
            let want_names: Vec<&str> = want["channels"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| c.as_str().unwrap())
                .collect();
            assert_eq!(names, want_names, "{name}: group {}", got.index);
            assert_eq!(
                got.acquisition_name,
                want["acquisition_name"].as_str().unwrap(),
                "{name}"
            );
            assert_eq!(
                got.samples,
                want["cycles"].as_u64().unwrap(),
                "{name}: group {}",
                got.index
            );
        }
    }
    assert!(writers.len() >= 5, "writers: {writers:?}");
}

/// The sample MDF map with every signal on channel `name` (in `group` when given), so that
/// the first signal read meets it.
fn every_signal_on(name: &str, group: Option<&str>) -> ChannelMap {
    every_signal_on_in(name, group, None)
}

/// As [`every_signal_on`], the map saying `unit` (the unit the file gives the channel).
fn every_signal_on_in(name: &str, group: Option<&str>, unit: Option<&str>) -> ChannelMap {
    let text = std::fs::read_to_string(common::root().join("data-samples/mdf/mdf.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let mut map = table["channels"]["mcu_logger"].as_table().unwrap().clone();
    for (_, spec) in map.iter_mut() {
        let spec = spec.as_table_mut().unwrap();
        spec.remove("channels");
        spec.remove("group");
        spec.insert("channel".into(), name.into());
        if let Some(g) = group {
            spec.insert("group".into(), g.into());
        }
        if let Some(u) = unit {
            spec.insert("unit".into(), u.into());
        }
    }
    ChannelMap::try_from(map).unwrap()
}

fn refusal(file: &str, map: &ChannelMap) -> String {
    ingest("r", &dir().join(file), "canedge", map, &common::opts())
        .map(|_| ())
        .unwrap_err()
        .to_string()
}

#[test]
fn the_defects_found_on_real_files_stay_fixed() {
    let lin = "canedge-94C49784-00000002.MF4";
    // Listed by the name in the file (asammdf's), not `LIN_TransmissionError.LIN_ReceiveError.…`.
    let info = inspect(&dir().join(lin)).unwrap();
    let names: Vec<&str> = info
        .groups
        .iter()
        .flat_map(|g| &g.channels)
        .map(|c| c.name.as_str())
        .collect();
    assert!(names.contains(&"LIN_ReceiveError.BusChannel"), "{names:?}");
    assert!(
        !names
            .iter()
            .any(|n| n.contains("LIN_TransmissionError.LIN_ReceiveError"))
    );
    // And found by it: the refusal is about its samples, not its name.
    let msg = refusal(lin, &every_signal_on("LIN_ReceiveError.ID", None));
    assert!(
        msg.contains("no samples") && !msg.contains("not in the file"),
        "{msg}"
    );
    // A channel of bytes is named as not numeric, with its group.
    let msg = refusal(lin, &every_signal_on("CAN_DataFrame.DataBytes", None));
    assert!(
        msg.contains("channel `CAN_DataFrame.DataBytes` (`CAN_DataFrame`) is not numeric: it holds ByteArray values"),
        "{msg}"
    );
    // No unnamed empty group: the signal-data group is counted apart.
    assert!(info.groups.iter().all(|g| !g.channels.is_empty()) && info.vlsd_groups == 1);
    // The same name in several groups (one per bus and direction): refused with the groups;
    // with `group` the one wanted is read.
    let many = "canedge-2F6913DB-00000001-63BEF5CD.MF4";
    let msg = refusal(many, &every_signal_on("CAN_DataFrame.ID", None));
    assert!(
        msg.contains("channel groups (`CAN9_Rx`, `CAN9_Tx`") && msg.contains("set `group`"),
        "{msg}"
    );
    let msg = refusal(many, &every_signal_on("CAN_DataFrame.ID", Some("CAN9_Tx")));
    assert!(
        !msg.contains("set `group`") && !msg.contains("not in"),
        "{msg}"
    );
}

/// The values of every numeric channel that asammdf names uniquely (`FILE.channels.json`
/// `values`: unit, count, first, last, sum) read through a channel map that says the unit
/// asammdf decoded, as `sandvib run` reads them (`mdf_read::read`, before the SI
/// conversion): the values and the unit string both readers decode must agree.
#[test]
fn values_equal_asammdfs() {
    let (mut compared, mut with_unit, mut not_finite) = (0, 0, 0);
    for f in files() {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let json = dir().join(format!("{name}.channels.json"));
        let want: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        // The channel's values as the first signal of a map on it reads them.
        let values_of = |channel: &str, w: &serde_json::Value| -> Vec<f64> {
            let map = every_signal_on_in(channel, w["group"].as_str(), w["unit"].as_str());
            let read = sandvib_ingest::mdf_read::read(&f, &map)
                .unwrap_or_else(|e| panic!("{name}: {channel}: {e}"));
            read.values().next().unwrap().values.clone()
        };
        for (channel, w) in want["values"].as_object().unwrap() {
            let unit = w["unit"].as_str().unwrap();
            let v = values_of(channel, w);
            let num = |k: &str| w[k].as_f64().unwrap();
            let sum: f64 = v.iter().sum();
            assert_eq!(
                v.len() as u64,
                w["n"].as_u64().unwrap(),
                "{name}: {channel}: count"
            );
            assert_eq!(
                (v[0], v[v.len() - 1]),
                (num("first"), num("last")),
                "{name}: {channel}"
            );
            assert!(
                (sum - num("sum")).abs() <= 1e-9 * num("sum").abs().max(1.0),
                "{name}: {channel}: sum {sum} against {}",
                num("sum")
            );
            compared += 1;
            with_unit += usize::from(!unit.is_empty());
        }
        // Where the conversion gives an infinite value (a rational conversion dividing by
        // zero), both readers give it at the same samples: the same count of them and the
        // same sum of the others.
        for (channel, w) in want["non_finite"].as_object().unwrap() {
            let v = values_of(channel, w);
            let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
            let want_sum = w["sum_finite"].as_f64().unwrap();
            let sum: f64 = finite.iter().sum();
            assert_eq!(
                (v.len() as u64, (v.len() - finite.len()) as u64),
                (w["n"].as_u64().unwrap(), w["not_finite"].as_u64().unwrap()),
                "{name}: {channel}: count, not finite"
            );
            assert!(
                (sum - want_sum).abs() <= 1e-9 * want_sum.abs().max(1.0),
                "{name}: {channel}: sum {sum} against {want_sum}"
            );
            not_finite += 1;
        }
    }
    assert!(
        compared >= 90 && with_unit >= 50 && not_finite >= 1,
        "{compared} channels compared, {with_unit} with a unit, {not_finite} with values not finite"
    );
}
