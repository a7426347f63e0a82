//! Runs the unit tests of the filter and the fit share: the sample set's logs read as the
//! sample pipeline reads them.

use crate::settings::FitRun;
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
