//! Generator → MCAP (protobuf), MCAP (JSON) and CSV → ingest: the same aligned signals, and
//! the simulated truth within the sensor noise.

mod common;

use sandvib_ingest::generate::{self, BASE_NS};
use sandvib_ingest::{Ingested, ingest};
use sandvib_model::Trajectory;
use sandvib_model::sim::idx;

fn rms(a: &[f64]) -> f64 {
    (a.iter().map(|x| x * x).sum::<f64>() / a.len() as f64).sqrt()
}

/// The truth of one signal at the ingested grid times.
fn truth_on_grid(
    tr: &Trajectory,
    ing: &Ingested,
    base_ns: i64,
    f: impl Fn(usize) -> f64,
) -> Vec<f64> {
    let offset = (ing.run.t0_ns - base_ns) as f64 * 1e-9;
    ing.run
        .t
        .iter()
        .map(|t| {
            let pos = ((t + offset) / 1e-3).clamp(0.0, (tr.t.len() - 1) as f64);
            let i = (pos as usize).min(tr.t.len() - 2);
            let w = pos - i as f64;
            f(i) + w * (f(i + 1) - f(i))
        })
        .collect()
}

/// Checks one ingested signal against the truth: RMS error below `tol` (in SI units).
/// The 0.1 s around the torque step at 1 s are left out: a 100 Hz logger cannot show a step
/// sharper than its sample interval, and that is not an ingest error.
fn check(
    tr: &Trajectory,
    ing: &Ingested,
    base_ns: i64,
    name: &str,
    tol: f64,
    f: impl Fn(usize) -> f64,
) {
    let truth = truth_on_grid(tr, ing, base_ns, f);
    let got = ing.run.signal(name).unwrap_or_else(|| panic!("no {name}"));
    let offset = (ing.run.t0_ns - base_ns) as f64 * 1e-9;
    let err: Vec<f64> = got
        .iter()
        .zip(&truth)
        .zip(&ing.run.t)
        .filter(|(_, t)| (*t + offset - 1.0).abs() > 0.05)
        .map(|((a, b), _)| a - b)
        .collect();
    let e = rms(&err);
    assert!(e < tol, "{}: {name} RMS error {e} ≥ {tol}", ing.run.name);
}

#[test]
fn three_formats_agree_with_each_other_and_the_truth() {
    let dir = common::tempdir("roundtrip");
    let truth = common::ev_truth();
    let request: Vec<f64> = truth.aux.iter().map(|a| a.t_m).collect();
    let rec = common::recording(&truth, &request, 7);
    std::fs::write(dir.join("pb.mcap"), generate::to_mcap(&rec, true).unwrap()).unwrap();
    std::fs::write(dir.join("js.mcap"), generate::to_mcap(&rec, false).unwrap()).unwrap();
    std::fs::write(dir.join("log.csv"), generate::to_csv(&rec)).unwrap();
    let mcap_map = common::sample_map("testrig");
    let csv_map = common::sample_map("testrig_csv");
    let opts = common::opts();
    let pb = ingest("pb", &dir.join("pb.mcap"), "testrig", &mcap_map, &opts).unwrap();
    let js = ingest("js", &dir.join("js.mcap"), "testrig", &mcap_map, &opts).unwrap();
    let csv = ingest("csv", &dir.join("log.csv"), "testrig_csv", &csv_map, &opts).unwrap();

    // Protobuf and JSON carry the same numbers: identical tables.
    assert_eq!(pb.run.t, js.run.t);
    for (name, a) in &pb.run.signals {
        let b = js.run.signal(name).unwrap();
        let d = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(d == 0.0, "{name}: protobuf and JSON differ by {d}");
    }
    // The CSV export rounds to six decimals and has its own time base: same grid length,
    // the same signals within that rounding.
    assert_eq!(pb.run.t.len(), csv.run.t.len());
    for (name, a) in &pb.run.signals {
        let b = csv.run.signal(name).unwrap();
        let d = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-4, "{name}: MCAP and CSV differ by {d}");
    }

    // Against the truth, within the noise of each sensor (σ converted to SI; 2σ bound on RMS).
    for (ing, base) in [(&pb, BASE_NS), (&csv, 0)] {
        check(
            &truth,
            ing,
            base,
            "motor_speed",
            2.0 * 0.5 * std::f64::consts::TAU / 60.0 + 0.02,
            |i| truth.x[i][idx::OMEGA_M],
        );
        check(
            &truth,
            ing,
            base,
            "wheel_speed",
            2.0 * 0.02 / 2f64.sqrt() + 0.01,
            |i| truth.x[i][idx::OMEGA_W],
        );
        check(
            &truth,
            ing,
            base,
            "vehicle_speed",
            2.0 * 0.05 / 3.6 + 0.01,
            |i| truth.x[i][idx::V],
        );
        check(&truth, ing, base, "motor_torque", 2.0 * 0.5 + 0.1, |i| {
            truth.aux[i].t_m
        });
        check(
            &truth,
            ing,
            base,
            "accel_body",
            2.0 * 0.005 * 9.80665 + 0.01,
            |i| truth.aux[i].a_body,
        );
        // The tire sees the surface directly and has content above the 500 Hz sensor's
        // Nyquist frequency: allow a tenth of its RMS on top of the noise.
        let tire_rms = rms(&truth.aux.iter().map(|a| a.a_tire).collect::<Vec<_>>());
        check(
            &truth,
            ing,
            base,
            "accel_tire",
            2.0 * 0.01 * 9.80665 + 0.1 * tire_rms,
            |i| truth.aux[i].a_tire,
        );
        assert!(
            ing.run
                .signal("vib_control")
                .unwrap()
                .iter()
                .all(|&f| f == 0.0)
        );
    }

    // MCAP metadata and attachments reach the caller.
    assert_eq!(pb.meta.metadata["sandvib.run"]["run"], "test");
    assert_eq!(pb.meta.attachments[0].name, "calibration.json");
    assert_eq!(pb.meta.attachments[0].data, b"{\"k\": 1}");
}

#[test]
fn generator_is_deterministic() {
    let truth = common::ev_truth();
    let request: Vec<f64> = truth.aux.iter().map(|a| a.t_m).collect();
    let a = generate::to_mcap(&common::recording(&truth, &request, 9), true).unwrap();
    let b = generate::to_mcap(&common::recording(&truth, &request, 9), true).unwrap();
    let c = generate::to_mcap(&common::recording(&truth, &request, 10), true).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(
        generate::to_csv(&common::recording(&truth, &request, 9)),
        generate::to_csv(&common::recording(&truth, &request, 9))
    );
}
