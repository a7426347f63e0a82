//! Data quality on real logs: no clean log is masked, and every fault of the open fault set
//! (`data-samples/open-faults`, injected by an independent tool) is found where its
//! `variants.json` says it is.

mod common;

use common::root;
use sandvib_ingest::{ChannelMap, IngestOptions, ingest_files};
use sandvib_model::{MaskReason, WarningCode};
use std::path::{Path, PathBuf};

/// Every run of a pipeline file: (name, log files, channel map, ingest options).
fn runs_of(pipeline: &str) -> Vec<(String, Vec<PathBuf>, ChannelMap, IngestOptions)> {
    let path = root().join(pipeline);
    let text = std::fs::read_to_string(&path).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let dir = path.parent().unwrap();
    let opts: IngestOptions = table
        .get("ingest")
        .map(|t| t.clone().try_into().unwrap())
        .unwrap_or_default();
    table["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let logs = match &r["log"] {
                toml::Value::String(s) => vec![dir.join(s)],
                toml::Value::Array(a) => a.iter().map(|s| dir.join(s.as_str().unwrap())).collect(),
                other => panic!("log = {other}"),
            };
            let map_name = r["channels"].as_str().unwrap();
            let map = ChannelMap::try_from(table["channels"][map_name].as_table().unwrap().clone())
                .unwrap();
            (r["name"].as_str().unwrap().to_string(), logs, map, opts)
        })
        .collect()
}

fn paths(p: &[PathBuf]) -> Vec<&Path> {
    p.iter().map(PathBuf::as_path).collect()
}

/// The clean logs of the sample set (MCAP, CSV, MDF 4) and of the open set: nothing masked,
/// no gap reported, nothing sorted or dropped.
#[test]
fn clean_logs_have_no_masks() {
    let mut n = 0;
    for pipeline in [
        "pipelines/sample.toml",
        "pipelines/open-set.toml",
        "data-samples/mdf/mdf.toml",
    ] {
        for (name, logs, map, opts) in runs_of(pipeline) {
            let ing = ingest_files(&name, &paths(&logs), &name, &map, &opts)
                .unwrap_or_else(|e| panic!("{pipeline} {name}: {e}"));
            assert!(
                ing.run.masks.is_empty(),
                "{pipeline} {name}: {:?}",
                ing.run.masks
            );
            for q in &ing.quality {
                assert!(q.gaps.is_empty(), "{pipeline} {name}: {q:?}");
                assert_eq!(q.read, q.used, "{pipeline} {name}: {q:?}");
            }
            assert!(
                ing.warnings.is_empty(),
                "{pipeline} {name}: {:?}",
                ing.warnings
            );
            n += 1;
        }
    }
    assert!(n >= 19, "{n} clean runs");
}

/// The faulted run of a fault variant, ingested: (its quality, masks, warnings).
fn faulted(variant: &str) -> sandvib_ingest::Ingested {
    let pipes: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("data-samples/open-faults/pipelines/pipes.json"))
            .unwrap(),
    )
    .unwrap();
    let run = pipes
        .as_object()
        .unwrap()
        .values()
        .find(|p| p["variant"] == variant)
        .map(|p| p["run"].as_str().unwrap().to_string())
        .unwrap();
    let pipeline = format!("data-samples/open-faults/pipelines/{variant}.toml");
    let (name, logs, map, opts) = runs_of(&pipeline).into_iter().find(|r| r.0 == run).unwrap();
    ingest_files(&name, &paths(&logs), &name, &map, &opts)
        .unwrap_or_else(|e| panic!("{variant}: {e}"))
}

fn masks(ing: &sandvib_ingest::Ingested, channel: &str, reason: MaskReason) -> (usize, f64, f64) {
    let m: Vec<_> = ing
        .run
        .masks
        .iter()
        .filter(|m| m.channel == channel && m.reason == reason)
        .collect();
    (
        m.iter().map(|m| m.samples).sum(),
        m.iter().map(|m| m.start).fold(f64::INFINITY, f64::min),
        m.iter().map(|m| m.end).fold(f64::NEG_INFINITY, f64::max),
    )
}

/// No mask on channels the variant did not touch.
fn only(ing: &sandvib_ingest::Ingested, channel: &str) {
    for m in &ing.run.masks {
        assert_eq!(m.channel, channel, "{m:?}");
    }
}

#[test]
fn the_open_fault_set_is_found_where_it_was_injected() {
    // The control: nothing.
    let ing = faulted("o00_rewrite");
    assert!(ing.run.masks.is_empty() && ing.warnings.is_empty());

    // Clipped body acceleration: 71 samples, 20 high and 51 low.
    let ing = faulted("o02_body_clip70");
    let (n, a, b) = masks(&ing, "accel_body", MaskReason::Clipped);
    assert_eq!(n, 71);
    assert!(a > 1.0 && b < 15.0, "{a} {b}");
    only(&ing, "accel_body");

    // GNSS dropout: 8.92–12.02 s (t from the log's first message; the grid starts within
    // a few ms of it), masked as a gap.
    let ing = faulted("o03_gnss_dropout3s");
    let gap: Vec<_> = ing.run.masks.iter().collect();
    assert_eq!(gap.len(), 1, "{gap:?}");
    assert_eq!(gap[0].reason, MaskReason::Gap);
    assert_eq!(gap[0].channel, "vehicle_speed");
    assert!((gap[0].start - 8.92).abs() < 0.03 && (gap[0].end - 12.02).abs() < 0.03);

    // NaN for 5.20–5.50 s in both wheels and three +Inf: 33 messages.
    let ing = faulted("o04_wheels_nan_inf");
    let (n, a, b) = masks(&ing, "wheel_speed", MaskReason::NonFinite);
    assert_eq!(n, 33);
    assert!(a > 3.0 && b < 12.5, "{a} {b}");
    only(&ing, "wheel_speed");

    // The stale motor speed: the 80 repeats of 10.3–11.1 s (the first of the 81 equal
    // values is the last live one).
    let ing = faulted("o05_motor_stuck800ms");
    let (n, a, b) = masks(&ing, "motor_speed", MaskReason::Stuck);
    assert_eq!(n, 80);
    assert!(
        (a - 10.29).abs() < 0.03 && (b - 11.11).abs() < 0.03,
        "{a} {b}"
    );
    only(&ing, "motor_speed");

    // Truncated at 55 %: every topic up to 7.166 s (the span all channels cover ends with
    // the 10 Hz GNSS's last sample), and a warning saying so.
    let ing = faulted("o07_truncated55");
    assert!(
        (7.0..7.17).contains(&ing.run.duration()),
        "{}",
        ing.run.duration()
    );
    assert!(
        ing.warnings
            .iter()
            .any(|w| w.code == WarningCode::CutFile && w.message.contains("cut short")),
        "{:?}",
        ing.warnings
    );

    // The rollover: two files joined, the clean run's length, nothing masked.
    let ing = faulted("o08_rollover40");
    assert!(ing.run.masks.is_empty());
    assert!(ing.run.duration() > 14.8);
    assert!(
        ing.warnings.iter().any(
            |w| w.code == WarningCode::JoinedFiles && w.message.contains("joined from 2 files")
        )
    );

    // Duplicates and swaps: 15 of each, counted.
    let ing = faulted("o09_wheels_dup_swap");
    let q = ing
        .quality
        .iter()
        .find(|q| q.channel == "wheel_speed")
        .unwrap();
    assert_eq!((q.duplicates, q.sorted), (15, 15));
    assert!(ing.run.masks.is_empty());

    // The 60 ms gap of the powertrain: reported, not masked.
    let ing = faulted("o10_pt_gap50ms");
    assert!(ing.run.masks.is_empty());
    for ch in ["motor_torque", "motor_speed"] {
        let q = ing.quality.iter().find(|q| q.channel == ch).unwrap();
        assert_eq!(q.gaps.len(), 1, "{q:?}");
        let (a, b) = q.gaps[0];
        assert!((b - a - 0.060).abs() < 0.002, "{a} {b}");
    }
}

/// The rolling radius the open set's logs give at low torque (vehicle over wheel speed)
/// is the true tire radius (0.338 m, its README) less the ~1 % slip at 20 Nm: within 2 %
/// (the default tolerance of a loaded tire radius) and not above it.
#[test]
fn the_rolling_radius_from_the_logs_is_the_tire_radius() {
    let mut n = 0;
    for (name, logs, map, opts) in runs_of("pipelines/open-set.toml") {
        let ing = ingest_files(&name, &paths(&logs), &name, &map, &opts).unwrap();
        let Some(r) = sandvib_ingest::quality::rolling_radius(&ing.run) else {
            continue;
        };
        assert!(r.points >= 50, "{name}: {r:?}");
        assert!(
            r.radius <= 0.338 && r.radius > 0.338 * 0.98,
            "{name}: rolling radius {r:?} against 0.338 m"
        );
        n += 1;
    }
    assert!(n >= 4, "{n} runs with a rolling radius");
}
