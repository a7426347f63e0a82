//! Parameter files: the shipped ones load, and every kind of bad file is refused with an
//! error that names the file, the key and the value.

mod common;

use sandvib_model::{ModelError, Params, Sand, Vehicle};

/// A vehicle file with `key` set to `value` (or removed when `value` is `None`), plus `extra`.
fn ev_with(key: &str, value: Option<&str>, extra: &str) -> String {
    let (text, _) = common::data_file("vehicles/ev-csuv.toml");
    let mut out: Vec<String> = text
        .lines()
        .filter_map(|l| {
            if l.split('=').next().map(str::trim) == Some(key) {
                value.map(|v| format!("{key} = {v}"))
            } else {
                Some(l.to_string())
            }
        })
        .collect();
    out.push(extra.to_string());
    out.join("\n")
}

/// Checks that parsing `text` as a vehicle file fails and that the message names the file,
/// `key`, and contains `needle`.
fn check_vehicle_error(text: &str, key: &str, needle: &str) {
    let err = Vehicle::from_toml(text, "bad-vehicle.toml").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("bad-vehicle.toml"), "no file in: {msg}");
    assert!(msg.contains(key), "no key `{key}` in: {msg}");
    assert!(msg.contains(needle), "no `{needle}` in: {msg}");
}

#[test]
fn shipped_files_load_and_validate() {
    for p in [common::ev(), common::conventional()] {
        p.validate("shipped").unwrap();
    }
    assert_eq!(common::ev().vehicle.mass, 1860.0);
    assert_eq!(common::conventional().vehicle.mass, 1520.0);
}

#[test]
fn bad_vehicle_files_name_the_key() {
    check_vehicle_error(&ev_with("mass", None, ""), "mass", "missing");
    check_vehicle_error(&ev_with("mass", Some("-1860.0"), ""), "mass", "-1860");
    check_vehicle_error(&ev_with("mass", Some("nan"), ""), "mass", "finite");
    check_vehicle_error(
        &ev_with("gear_ratio", Some("inf"), ""),
        "gear_ratio",
        "finite",
    );
    check_vehicle_error(
        &ev_with("tire_radius", Some("338"), ""),
        "tire_radius",
        "338",
    );
    check_vehicle_error(
        &ev_with("tire_radius", Some("338"), ""),
        "tire_radius",
        "plausible range",
    );
    check_vehicle_error(
        &ev_with("spring_rate", Some("\"stiff\""), ""),
        "spring_rate",
        "must be a number",
    );
    check_vehicle_error(
        &ev_with("mass", Some("1860.0"), "colour = \"red\""),
        "colour",
        "unknown key",
    );
    check_vehicle_error(
        &ev_with("mass", Some("1860.0"), "f0 = 4e5"),
        "f0",
        "unknown key",
    );
    check_vehicle_error("mass = = 3", "", "not valid TOML");
}

#[test]
fn bad_sand_files_name_the_key() {
    let (good, _) = common::data_file("sand/dry-sand.toml");
    let check = |text: &str, key: &str| {
        let msg = Sand::from_toml(text, "bad-sand.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("bad-sand.toml") && msg.contains(key), "{msg}");
    };
    check(&good.replace("e0 = 6.0", "e0 = 0.0"), "e0");
    check(&good.replace("tau_kt = 0.08", "tau_kt = -0.08"), "tau_kt");
    check(&good.replace("c0 = 0.02", ""), "c0");
    check(&format!("{good}\nmass = 3.0"), "mass");
}

#[test]
fn k_slip_must_stay_below_traction_slope() {
    let mut p: Params = common::ev();
    p.sand.k_slip = p.vehicle.traction_slope;
    match p.validate("combo") {
        Err(ModelError::BadValue { key, origin, .. }) => {
            assert_eq!(key, "k_slip");
            assert_eq!(origin, "combo");
        }
        other => panic!("expected BadValue for k_slip, got {other:?}"),
    }
}

#[test]
fn sand_file_round_trips() {
    let sand = common::sand();
    let text = sand.to_toml("fitted", &["fitted by a test".to_string()]);
    let (back, name) = Sand::from_toml(&text, "roundtrip").unwrap();
    assert_eq!(back, sand);
    assert_eq!(name.as_deref(), Some("fitted"));
}

#[test]
fn get_and_set_cover_every_parameter() {
    let mut p = common::ev();
    for id in sandvib_model::ParamId::all() {
        let v = p.get(id);
        p.set(id, v * 2.0 + 1.0);
        assert_eq!(p.get(id), v * 2.0 + 1.0, "{}", id.name());
        assert_eq!(sandvib_model::ParamId::from_name(id.name()), Some(id));
    }
}

/// Tolerances in vehicle files (`tests/tolerances/*.toml`, one case per file): a file whose
/// first line is `# expect: KEY = N %, KEY = X, …` reads with those tolerances (relative or
/// absolute, 1σ), a file whose first line is `# error: NEEDLE, …` is refused with a message
/// naming the file and holding every needle. A new case is a new file.
#[test]
fn vehicle_tolerances_read_as_written() {
    use sandvib_model::{ParamId, ToleranceOrigin};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tolerances");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(files.len() >= 9, "{} cases", files.len());
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let origin = path.display().to_string();
        let first = text.lines().next().unwrap();
        let result = Vehicle::with_tolerances(&text, &origin);
        if let Some(needles) = first.strip_prefix("# error: ") {
            let msg = result.expect_err(&origin).to_string();
            assert!(msg.contains(&origin), "{origin}: no file in {msg}");
            for n in needles.split(", ") {
                assert!(msg.contains(n), "{origin}: no `{n}` in {msg}");
            }
            continue;
        }
        let spec = first
            .strip_prefix("# expect: ")
            .expect("an expect or error line");
        let (vehicle, tol, _) = result.unwrap_or_else(|e| panic!("{origin}: {e}"));
        let p = Params::new(vehicle, common::ev().sand);
        for item in spec.split(", ") {
            let (key, want) = item.split_once(" = ").unwrap();
            let id = ParamId::from_name(key).unwrap();
            let sigma = match want.strip_suffix(" %") {
                Some(pct) => pct.parse::<f64>().unwrap() / 100.0 * p.get(id),
                None => want.parse().unwrap(),
            };
            assert!(
                (tol.sigma(id) - sigma).abs() <= 1e-12 * sigma.max(1.0),
                "{origin}: {key} tolerance {} against {sigma}",
                tol.sigma(id)
            );
        }
        if text.contains("# expect-origin: default") {
            assert_eq!(tol.origin(ParamId::MotorInertia), ToleranceOrigin::Default);
        }
    }
}
