//! The bundled sample logs ingest with the sample pipeline's maps, and the control-on run
//! shows what it should: the controller flag, its calibration attached, less vibration.

mod common;

use sandvib_ingest::ingest;
use sandvib_model::signal::welch;

fn sample(name: &str, map: &str) -> sandvib_ingest::Ingested {
    let path = common::root().join("data-samples/logs").join(name);
    ingest(name, &path, map, &common::sample_map(map), &common::opts()).unwrap()
}

/// Body-acceleration RMS around f_p1 of the shipped EV (2.84 Hz), after the first 2 s.
fn band(ing: &sandvib_ingest::Ingested, signal: &str) -> f64 {
    let x: Vec<f64> = ing
        .run
        .signal(signal)
        .unwrap()
        .iter()
        .skip(2000)
        .copied()
        .collect();
    let f = 2.8448;
    welch(&x, 1000.0, 4096).band_rms(f / 2f64.sqrt(), f * 2f64.sqrt())
}

#[test]
fn control_on_run_carries_flag_and_calibration_and_vibrates_less() {
    let off = sample("ev-off-220.mcap", "testrig");
    let on = sample("ev-on-220.mcap", "testrig");
    assert!(
        off.run
            .signal("vib_control")
            .unwrap()
            .iter()
            .all(|&f| f == 0.0)
    );
    assert!(
        on.run
            .signal("vib_control")
            .unwrap()
            .iter()
            .all(|&f| f == 1.0)
    );
    assert_eq!(on.meta.metadata["sandvib.run"]["vib_control"], "on");
    let att = on
        .meta
        .attachments
        .iter()
        .find(|a| a.name == "calibration.dcm")
        .expect("calibration attached");
    assert!(String::from_utf8_lossy(&att.data).contains("KONSERVIERUNG_FORMAT 2.0"));
    // The request is the same profile; the motor torque is the controller's command.
    let db = 20.0 * (band(&off, "accel_body") / band(&on, "accel_body")).log10();
    assert!(db > 6.0, "measured body-acceleration reduction {db:.1} dB");
    let csv_on = sample("ev-on-180.csv", "testrig_csv");
    assert!(
        csv_on
            .run
            .signal("vib_control")
            .unwrap()
            .iter()
            .all(|&f| f == 1.0)
    );
}
