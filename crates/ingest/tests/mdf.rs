//! MDF 4 ingest on files written by asammdf (data-samples/mdf/, written by write_mf4.py):
//! the same run read from its MCAP log and from its MF4 file gives the same aligned table,
//! for uncompressed, deflate and transposed-deflate data blocks; the start time, the channel
//! groups and the units are read from the file, and a map that does not fit is refused
//! with the channel, the groups or both units named.

mod common;

use sandvib_ingest::{ChannelMap, ingest};

fn mf4(run: &str) -> std::path::PathBuf {
    common::root().join(format!("data-samples/mdf/{run}.mf4"))
}

#[test]
fn the_same_run_from_mcap_and_from_mf4_gives_the_same_table() {
    for run in ["ev-off-150", "ev-loaded-off-200", "ev-heavy-off-200"] {
        let mcap = common::root().join(format!("data-samples/logs/{run}.mcap"));
        let a = ingest(
            run,
            &mcap,
            "testrig",
            &common::sample_map("testrig"),
            &common::opts(),
        )
        .unwrap();
        let b = ingest(
            run,
            &mf4(run),
            "mcu_logger",
            &common::mdf_map(),
            &common::opts(),
        )
        .unwrap();
        // Wall-clock start: the MCAP log time of the first sample, and the MF4 start time
        // plus the master time of its first sample (written in ns).
        assert_eq!(a.start_ns, b.start_ns, "{run}");
        assert_eq!(a.run.t0_ns, b.run.t0_ns, "{run}");
        assert_eq!(a.run.t, b.run.t, "{run}");
        assert_eq!(
            a.run.signals.keys().collect::<Vec<_>>(),
            b.run.signals.keys().collect::<Vec<_>>()
        );
        for (name, x) in &a.run.signals {
            let y = &b.run.signals[name];
            // One float32 step of the largest logged value (accelerations are logged with
            // gravity, 1 g more than what remains after ingest).
            let logged = x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
                + if name.starts_with("accel") {
                    9.80665
                } else {
                    0.0
                };
            let tol = f64::from(f32::EPSILON) * logged.max(1e-9);
            let worst = x
                .iter()
                .zip(y)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f64::max);
            assert!(worst <= tol, "{run}/{name}: {worst:e} > {tol:e}");
        }
        // The samples at their own instants too (what the prediction-error fit reads).
        for (name, s) in &a.run.samples {
            assert_eq!(s.t, b.run.samples[name].t, "{run}/{name}");
        }
    }
}

/// Only the mapped groups are read, and each signal from its own group: the two `Acc_Z`
/// channels (body and knuckle) differ.
#[test]
fn a_channel_in_two_groups_is_read_from_the_group_the_map_names() {
    let ing = ingest(
        "ev",
        &mf4("ev-off-150"),
        "mcu_logger",
        &common::mdf_map(),
        &common::opts(),
    )
    .unwrap();
    let (body, tire) = (
        ing.run.signal("accel_body").unwrap(),
        ing.run.signal("accel_tire").unwrap(),
    );
    assert!(body.iter().zip(tire).any(|(a, b)| (a - b).abs() > 0.1));
}

fn refused(map: ChannelMap) -> String {
    ingest("ev", &mf4("ev-off-150"), "m", &map, &common::opts())
        .map(|_| ())
        .unwrap_err()
        .to_string()
}

fn edited(edit: impl FnOnce(&mut toml::Table)) -> ChannelMap {
    let text = std::fs::read_to_string(common::root().join("data-samples/mdf/mdf.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let mut map = table["channels"]["mcu_logger"].as_table().unwrap().clone();
    edit(&mut map);
    ChannelMap::try_from(map).unwrap()
}

#[test]
fn a_map_that_does_not_fit_the_file_is_refused_with_what_is_wrong() {
    let file = mf4("ev-off-150").display().to_string();
    // The same channel name in two groups, no `group`: both groups named.
    let msg = refused(edited(|m| {
        m["accel_tire"].as_table_mut().unwrap().remove("group");
    }));
    assert_eq!(
        msg,
        format!(
            "{file}: channel `accel_tire`: channel `Acc_Z` is in 2 channel groups (`IMU_Body`, `IMU_Tire`); set `group` to one of them"
        )
    );
    // A unit that is not the file's: both named.
    let msg = refused(edited(|m| {
        m["motor_speed"]["unit"] = toml::Value::String("rad/s".into());
    }));
    assert_eq!(
        msg,
        format!(
            "{file}: channel `motor_speed`: channel `MotorSpeed` is in `rpm` in the file, the channel map says `rad/s`"
        )
    );
    // A channel that is not there, and one that is not in the group named.
    let msg = refused(edited(|m| {
        m["motor_torque"]["channel"] = toml::Value::String("MotorTorq".into());
    }));
    assert!(
        msg.contains("channel `motor_torque`: channel `MotorTorq` is not in the file"),
        "{msg}"
    );
    let msg = refused(edited(|m| {
        m["accel_body"]["group"] = toml::Value::String("IMU_Cab".into());
    }));
    assert!(
        msg.ends_with("channel `Acc_Z` is not in group `IMU_Cab`; it is in `IMU_Body`, `IMU_Tire`"),
        "{msg}"
    );
    // Averaged channels of two groups have no common time base.
    let msg = refused(edited(|m| {
        m["wheel_speed"]["channels"] =
            toml::Value::Array(vec!["WhlSpd_FL".into(), "MotorSpeed".into()]);
        m["wheel_speed"]["unit"] = toml::Value::String("rad/s".into());
    }));
    assert!(msg.contains("are in different channel groups"), "{msg}");
    // A map for MCAP topics read against an MF4 file.
    let msg = ingest(
        "ev",
        &mf4("ev-off-150"),
        "testrig",
        &common::sample_map("testrig"),
        &common::opts(),
    )
    .map(|_| ())
    .unwrap_err()
    .to_string();
    assert!(
        msg.contains("an MDF 4 log needs `channel` (or `channels`)"),
        "{msg}"
    );
}

#[test]
fn inspect_lists_groups_channels_units_and_rates() {
    let info = sandvib_ingest::mdf_read::inspect(&mf4("ev-loaded-off-200")).unwrap();
    assert_eq!(info.version, "4.10");
    assert_eq!(
        sandvib_ingest::utc::format(info.start_ns),
        "2025-12-06T05:46:40.000Z"
    );
    let names: Vec<&str> = info
        .groups
        .iter()
        .map(|g| g.acquisition_name.as_str())
        .collect();
    assert_eq!(
        names,
        ["PT_State", "Chassis_Wheels", "GNSS", "IMU_Body", "IMU_Tire"]
    );
    let imu = &info.groups[3];
    let acc = imu.channels.iter().find(|c| c.name == "Acc_Z").unwrap();
    assert_eq!(acc.unit, "g");
    assert!((acc.rate_hz.unwrap() - 500.0).abs() < 1.0, "{acc:?}");
    let gnss = &info.groups[2];
    assert!((gnss.channels[0].rate_hz.unwrap() - 10.0).abs() < 0.1);
}
