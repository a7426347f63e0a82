//! Runs the unit tests of the filter and the fit share: the sample set's logs read as the
//! sample pipeline reads them.

use crate::estimates::SurfaceModel;
use crate::pem::prepare::{CHANNELS, PemSettings};
use crate::settings::{FitRun, FitSettings, Loss};
use sandvib_model::ParamId;
use sandvib_model::{Params, Sand, Tolerances, Vehicle};

/// The sample set's 150 Nm run with the shipped EV and its default tolerances.
pub(crate) fn sample_run() -> FitRun {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
    let pipeline: toml::Table = read("pipelines/sample.toml").parse().unwrap();
    let map = sandvib_ingest::ChannelMap::try_from(
        pipeline["channels"]["testrig"].as_table().unwrap().clone(),
    )
    .unwrap();
    let ing = sandvib_ingest::ingest(
        "ev-off-150",
        &root.join("data-samples/logs/ev-off-150.mcap"),
        "testrig",
        &map,
        &sandvib_ingest::IngestOptions::default(),
    )
    .unwrap();
    let (v, _) = Vehicle::from_toml(&read("data-samples/vehicles/ev-csuv.toml"), "ev").unwrap();
    let (s, _) = Sand::from_toml(&read("data-samples/sand/dry-sand.toml"), "sand").unwrap();
    FitRun {
        data: ing.run,
        params: Params::new(v, s),
        tolerances: Tolerances::defaults(&v),
    }
}

/// f0 and c0 free from `run`'s own values, bounds a twentieth and twenty times them, ten
/// iterations: the unit tests' fit.
pub(crate) fn f0_c0_fit(run: &FitRun) -> FitSettings {
    let free = vec![ParamId::F0, ParamId::C0];
    let initial: Vec<f64> = free.iter().map(|id| run.params.get(*id)).collect();
    FitSettings {
        lower: initial.iter().map(|v| v / 20.0).collect(),
        upper: initial.iter().map(|v| v * 20.0).collect(),
        initial,
        free,
        window: 4.0,
        burn_in: 1.5,
        residual_rate: 100.0,
        channels: Vec::new(),
        max_iters: 10,
        loss: Loss::Linear,
        loss_scale: 0.1,
        starts: 1,
    }
}

/// The n⁻² surface model from 0.6 m (`SurfaceModel::n2_for_tests`), every channel, noise
/// estimated: the unit tests' prediction-error settings.
pub(crate) fn n2_pem() -> PemSettings {
    PemSettings {
        surface: SurfaceModel::n2_for_tests(0.6),
        channels: CHANNELS.iter().map(|c| c.to_string()).collect(),
        noise: Vec::new(),
        block: 1.0,
        burn_in: 0.2,
        estimate_asked: false,
    }
}
