//! The prediction-error likelihood allocates nothing per filter step: the number of
//! allocations of one evaluation is the same for a run and for the same run cut to half its
//! length. Counted with a wrapping global allocator, on the test's own thread (a one-thread
//! rayon pool that uses it), so that the harness's other threads do not count.

// A global allocator needs `unsafe impl`; it only forwards to the system allocator.
#![allow(unsafe_code)]

mod common;
#[path = "../../model/tests/counting/mod.rs"]
mod counting;

use argmin::core::Operator;
use common::root;
use counting::allocations;
use sandvib_ident::FitRun;
use sandvib_ident::pem::PemProblem;
use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use sandvib_model::{Params, RunData, Samples, Sand, Vehicle};

/// Open-set run 01, ingested as the pipeline maps it.
fn run01() -> FitRun {
    let dir = root().join("data-samples/open-set");
    assert!(dir.join("README.md").exists(), "the open set is missing");
    let text = std::fs::read_to_string(root().join("pipelines/open-set.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let map = ChannelMap::try_from(table["channels"]["rig"].as_table().unwrap().clone()).unwrap();
    let read = |p: std::path::PathBuf| std::fs::read_to_string(p).unwrap();
    let (sand, _) = Sand::from_toml(&read(dir.join("start-sand.toml")), "start").unwrap();
    let (v, _) = Vehicle::from_toml(&read(dir.join("vehicles/ev.toml")), "ev").unwrap();
    let log = dir.join("logs/run01_ev_protobuf.mcap");
    let ing = ingest("o01", &log, "rig", &map, &IngestOptions::default()).unwrap();
    FitRun {
        data: ing.run,
        params: Params::new(v, sand),
        tolerances: sandvib_model::Tolerances::exact(),
    }
}

/// The run up to `t_end` s.
fn cut(run: &FitRun, t_end: f64) -> FitRun {
    let d = &run.data;
    let n = d.t.iter().take_while(|t| **t < t_end).count();
    let data = RunData {
        t: d.t[..n].to_vec(),
        signals: d
            .signals
            .iter()
            .map(|(k, v)| (k.clone(), v[..n].to_vec()))
            .collect(),
        samples: d
            .samples
            .iter()
            .map(|(k, s)| {
                let m = s.t.iter().take_while(|t| **t < t_end).count();
                let cut = Samples {
                    t: s.t[..m].to_vec(),
                    v: s.v[..m].to_vec(),
                };
                (k.clone(), cut)
            })
            .collect(),
        ..d.clone()
    };
    FitRun {
        data,
        params: run.params,
        tolerances: sandvib_model::Tolerances::exact(),
    }
}

/// Allocations of one likelihood evaluation (after a first one, so that lazily built state
/// does not count).
fn evaluation_allocations(pool: &rayon::ThreadPool, run: &FitRun) -> usize {
    let fit = common::settings_from(&run.params, &[1.0; 7], 1);
    let pem = common::pem_defaults();
    let runs = [run.clone()];
    let problem = PemProblem::new(&runs, &fit, &pem).unwrap();
    let z = problem.to_opt(&fit.initial);
    pool.install(|| {
        problem.apply(&z).unwrap();
        let before = allocations();
        let r = problem.apply(&z).unwrap();
        let after = allocations();
        assert!(r.iter().all(|v| v.is_finite()));
        after - before
    })
}

#[test]
fn a_likelihood_evaluation_allocates_the_same_for_any_run_length() {
    let full = run01();
    let half = cut(&full, 7.5);
    assert!(
        half.data.samples["accel_tire"].t.len() * 2 < full.data.samples["accel_tire"].t.len() + 10
    );
    // The current thread is the pool's only worker, so the evaluation runs where the
    // thread-local count is read.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .use_current_thread()
        .build()
        .unwrap();
    let (a, b) = (
        evaluation_allocations(&pool, &half),
        evaluation_allocations(&pool, &full),
    );
    // Some allocations per evaluation (the innovations, the residual vector), none per step:
    // the full run has twice the ~9000 measurement updates of the half.
    assert_eq!(a, b, "allocations: {a} for 7.5 s, {b} for 15 s");
    assert!(0 < a && a < 100, "{a} allocations per evaluation");
}
