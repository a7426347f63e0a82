//! Fixtures shared by the model's integration tests: the shipped parameter files.

#![allow(dead_code)]

use sandvib_model::{Params, Sand, Vehicle};

pub fn data_file(rel: &str) -> (String, String) {
    let path = format!("{}/../../data-samples/{rel}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    (text, path)
}

pub fn vehicle(rel: &str) -> Vehicle {
    let (text, path) = data_file(rel);
    Vehicle::from_toml(&text, &path).unwrap().0
}

pub fn sand() -> Sand {
    let (text, path) = data_file("sand/dry-sand.toml");
    Sand::from_toml(&text, &path).unwrap().0
}

pub fn ev() -> Params {
    Params::new(vehicle("vehicles/ev-csuv.toml"), sand())
}

pub fn conventional() -> Params {
    Params::new(vehicle("vehicles/conventional-csuv.toml"), sand())
}

/// SPEC §9's reference inputs: the shipped EV's longitudinal values with the given `c_d`.
pub fn spec_reference(c_d: f64) -> Params {
    let mut p = ev();
    p.vehicle.shaft_damping = c_d;
    p
}
