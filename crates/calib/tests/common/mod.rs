//! Shared by the calibration tests: fixture paths and the shipped EV's calibration.

#![allow(dead_code)]

use sandvib_calib::{Calibration, Provenance};
use sandvib_model::control::Design;
use sandvib_model::{Gp, Params, Region, Sand, Vehicle};
use std::path::PathBuf;

/// A path relative to the crate.
pub fn dir(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

pub fn read(rel: &str) -> String {
    std::fs::read_to_string(dir(rel)).unwrap()
}

/// The calibration of the shipped EV on the default dry sand in the non-linear region (the
/// one data-samples/calibration holds), with `provenance`.
pub fn shipped(provenance: Provenance) -> Calibration {
    let (v, _) =
        Vehicle::from_toml(&read("../../data-samples/vehicles/ev-csuv.toml"), "ev").unwrap();
    let (s, _) = Sand::from_toml(&read("../../data-samples/sand/dry-sand.toml"), "sand").unwrap();
    let f = Gp::new(&Params::new(v, s), Region::NonLinear)
        .unwrap()
        .factor()
        .unwrap();
    let d = Design::new(&f, 1.0, 1e-3).unwrap();
    d.check().unwrap();
    Calibration::from_design(&d, provenance)
}
