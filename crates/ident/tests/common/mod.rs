//! Fixtures shared by the identification tests and the solver comparison: the sample fit
//! runs, the shipped parameter files, and the default fit settings.

#![allow(dead_code)]

use sandvib_ident::fit::{FitRun, FitSettings, Loss};
use sandvib_ident::pem::{CHANNELS, PemSettings, SurfaceModel};
use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use sandvib_model::{ParamId, Params, Sand, Vehicle};
use std::path::PathBuf;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

pub fn params(vehicle: &str) -> Params {
    let read = |p: &str| std::fs::read_to_string(root().join("data-samples").join(p)).unwrap();
    let (v, _) = Vehicle::from_toml(&read(vehicle), vehicle).unwrap();
    let (s, _) = Sand::from_toml(&read("sand/dry-sand.toml"), "sand").unwrap();
    Params::new(v, s)
}

pub fn sample_runs() -> Vec<FitRun> {
    let text = std::fs::read_to_string(root().join("pipelines/sample.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let map =
        ChannelMap::try_from(table["channels"]["testrig"].as_table().unwrap().clone()).unwrap();
    [
        ("ev-off-150.mcap", "vehicles/ev-csuv.toml"),
        ("ev-off-220.mcap", "vehicles/ev-csuv.toml"),
        ("ev-off-sweep.mcap", "vehicles/ev-csuv.toml"),
        ("ev-loaded-off-200.mcap", "vehicles/ev-csuv-loaded.toml"),
        ("ev-heavy-off-200.mcap", "vehicles/ev-csuv-heavy.toml"),
        ("ev-loaded-off-sweep.mcap", "vehicles/ev-csuv-loaded.toml"),
        ("ev-heavy-off-sweep.mcap", "vehicles/ev-csuv-heavy.toml"),
    ]
    .iter()
    .map(|(log, veh)| {
        let ing = ingest(
            log,
            &root().join("data-samples/logs").join(log),
            "testrig",
            &map,
            &IngestOptions::default(),
        )
        .unwrap();
        FitRun {
            data: ing.run,
            params: params(veh),
        }
    })
    .collect()
}

/// Settings with the seven sand parameters free, starting at the truth times `factors`,
/// bounds a factor 20 either side, the defaults of `sandvib fit`.
pub fn settings_from(truth: &Params, factors: &[f64; 7], max_iters: u64) -> FitSettings {
    let free = ParamId::SAND.to_vec();
    let initial: Vec<f64> = free
        .iter()
        .zip(factors)
        .map(|(id, f)| truth.get(*id) * f)
        .collect();
    FitSettings {
        lower: initial.iter().map(|v| v / 20.0).collect(),
        upper: initial.iter().map(|v| v * 20.0).collect(),
        initial,
        free,
        window: 4.0,
        burn_in: 1.5,
        residual_rate: 100.0,
        channels: vec![
            ("motor_speed".into(), 1.0),
            ("wheel_speed".into(), 1.0),
            ("vehicle_speed".into(), 1.0),
            ("accel_body".into(), 0.2),
        ],
        max_iters,
        loss: Loss::Linear,
        loss_scale: 0.1,
        starts: 1,
    }
}

/// The prediction-error settings of `sandvib fit`'s defaults: every channel in the
/// likelihood, every noise estimated from the samples, the surface's RMS and shortest
/// wavelength estimated, its longest fixed at 6 m.
pub fn pem_defaults() -> PemSettings {
    PemSettings {
        surface: SurfaceModel {
            rms: 0.004,
            rms_free: true,
            wavelength_min: 2.0,
            wavelength_min_free: true,
            wavelength_max: 6.0,
            wavelength_max_free: false,
        },
        channels: CHANNELS.iter().map(|c| c.to_string()).collect(),
        noise: Vec::new(),
        block: 1.0,
        burn_in: 0.2,
    }
}
