//! The prediction-error fit on data sandvib did not make: `data-samples/open-set`, the
//! project's copy of the published open set, written by an independent implementation of
//! SPEC §3 with an unmeasured in-band surface, truth in its README. The set is committed
//! with the repository; a missing set is a failure, not a skip.

mod common;

use common::root;
use sandvib_ident::pem::{PemSettings, SurfaceModel, fit, surface_track};
use sandvib_ident::{FitRun, FitSettings};
use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use sandvib_model::{Params, Sand, Vehicle, Warning, WarningCode};

/// The published truth (data-samples/open-set/README.md), in `ParamId::SAND` order.
const TRUTH: [f64; 7] = [450000.0, 0.030, 1.8e-6, 0.015, 4.5, 2100.0, 0.060];

fn open_set() -> std::path::PathBuf {
    let dir = root().join("data-samples/open-set");
    assert!(
        dir.join("README.md").exists(),
        "the open set is missing at {}",
        dir.display()
    );
    dir
}

fn runs(which: &[(&str, &str)]) -> Vec<FitRun> {
    let dir = open_set();
    let text = std::fs::read_to_string(root().join("pipelines/open-set.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let map = ChannelMap::try_from(table["channels"]["rig"].as_table().unwrap().clone()).unwrap();
    let read = |p: std::path::PathBuf| std::fs::read_to_string(p).unwrap();
    let (sand, _) = Sand::from_toml(&read(dir.join("start-sand.toml")), "start").unwrap();
    which
        .iter()
        .map(|(log, veh)| {
            let ing = ingest(
                log,
                &dir.join("logs").join(log),
                "rig",
                &map,
                &IngestOptions::default(),
            )
            .unwrap();
            let (v, _) = Vehicle::from_toml(&read(dir.join("vehicles").join(veh)), veh).unwrap();
            FitRun {
                data: ing.run,
                params: Params::new(v, sand),
                tolerances: sandvib_model::Tolerances::exact(),
            }
        })
        .collect()
}

/// Runs 01 and 03: the EV at two static loads.
fn two_loads() -> Vec<FitRun> {
    runs(&[
        ("run01_ev_protobuf.mcap", "ev.toml"),
        ("run03_evloaded_protobuf.mcap", "ev-loaded.toml"),
    ])
}

fn settings(start: &Params, max_iters: u64) -> (FitSettings, PemSettings) {
    let factors = [1.0; 7];
    let mut fit = common::settings_from(start, &factors, max_iters);
    // The windowed fit percent beside the likelihood compares the speeds only.
    fit.channels.retain(|(c, _)| c != "accel_body");
    // Every noise is estimated from the samples: nothing from the set's README.
    let pem = common::pem_defaults();
    (fit, pem)
}

/// One EV run alone (one static load), from the published start: the longitudinal and
/// sinkage-rate parameters are found, the truth is inside every interval, and the fit says
/// that a0 and a1 are not determined by one load (their intervals are wide and hold the
/// truth).
#[test]
fn one_run_finds_the_traction_and_says_what_it_cannot_separate() {
    let runs = runs(&[("run01_ev_protobuf.mcap", "ev.toml")]);
    let (fit_s, pem) = settings(&runs[0].params, 30);
    let res = fit(&runs, &fit_s, &pem, None).unwrap();
    report(&res);
    // k_slip and tau_kt within 5 %, f0, c0 and e0 within 10 % (at one static load f0 trades
    // with the static sinkage, SPEC §6), and every interval holds the truth, a0's and a1's too.
    for (i, tol) in [(0usize, 0.10), (1, 0.10), (4, 0.10), (5, 0.05), (6, 0.05)] {
        let rel = res.estimate[i] / TRUTH[i] - 1.0;
        assert!(rel.abs() < tol, "{}: {:+.1} %", res.names[i], 100.0 * rel);
    }
    assert_truth_inside(&res);
    // Intervals computed in log space never cross zero.
    assert!(res.ci95.iter().all(|(lo, _)| *lo > 0.0));
    // a0 and a1 are not determined by one static load: the fit says so for both.
    for p in ["a0", "a1"] {
        assert!(
            res.warnings
                .iter()
                .any(|w| w.code == WarningCode::WideInterval && w.parameters == [p]),
            "{p}: {:?}",
            res.warnings
        );
    }
    // And why: one static load, whose sinkage the fit gives instead.
    assert_one_load(&res, &runs[0].params);
    let pem = res.pem.as_ref().unwrap();
    assert_eq!(
        pem.innovations.len(),
        5,
        "every channel is in the likelihood"
    );
    assert!(pem.nll_final < pem.nll_initial);
}

/// Two EV runs (01, 02; one static load), from the published start: the likelihood's
/// dynamics put a0 at +49 %, the truth outside the interval they give; the fit reports the
/// split as not determined, and every interval holds the truth, e0's too (+1.5 %).
#[test]
fn two_runs_at_one_load_give_intervals_that_hold() {
    let runs = runs(&[
        ("run01_ev_protobuf.mcap", "ev.toml"),
        ("run02_ev_json.mcap", "ev.toml"),
    ]);
    let (fit_s, pem) = settings(&runs[0].params, 60);
    let res = fit(&runs, &fit_s, &pem, None).unwrap();
    report(&res);
    assert_truth_inside(&res);
    assert_one_load(&res, &runs[0].params);
}

/// The fit says that every run has one static load, and the static sinkage a0 F_z + a1 it
/// reports instead holds the truth's.
fn assert_one_load(res: &sandvib_ident::FitResult, vehicle: &Params) {
    let load = sandvib_model::Plant::new(vehicle).static_load();
    let sum = TRUTH[2] * load + TRUTH[3];
    let st = res.pem.as_ref().unwrap().static_sinkage.as_ref().unwrap();
    assert_eq!(st.load, load);
    let ci = st.sum_ci95;
    assert!(
        res.warnings
            .iter()
            .any(|w| w.code == WarningCode::NotDetermined
                && w.message.starts_with("every fit run has one static load")),
        "{:?}",
        res.warnings
    );
    assert!(ci.0 <= sum && sum <= ci.1, "truth {sum} against {ci:?}");
}

/// The pipeline's fit runs (01–04: the EV, loaded and heavy, so three static loads), from
/// the published start, every noise estimated: all seven parameters within 10 % of the
/// published truth, the truth inside every 95 % interval, no parameter undetermined, and
/// the f0–c0 correlation said as what the data determine (any other pair likewise, with
/// each of its parameters within ±5 %).
#[test]
fn three_loads_determine_all_seven() {
    let runs = runs(&[
        ("run01_ev_protobuf.mcap", "ev.toml"),
        ("run02_ev_json.mcap", "ev.toml"),
        ("run03_evloaded_protobuf.mcap", "ev-loaded.toml"),
        ("run04_evheavy_protobuf.mcap", "ev-heavy.toml"),
    ]);
    let (fit_s, pem) = settings(&runs[0].params, 60);
    let res = fit(&runs, &fit_s, &pem, None).unwrap();
    report(&res);
    for (i, name) in res.names.iter().enumerate() {
        let rel = res.estimate[i] / TRUTH[i] - 1.0;
        assert!(rel.abs() < 0.10, "{name}: {:+.1} %", 100.0 * rel);
    }
    assert_truth_inside(&res);
    // No parameter is undetermined: no interval wider than ±50 %, none on a bound.
    let undetermined: Vec<&Warning> = res
        .warnings
        .iter()
        .filter(|w| [WarningCode::WideInterval, WarningCode::AtBound].contains(&w.code))
        .collect();
    assert!(undetermined.is_empty(), "{undetermined:?}");
    // f0–c0 is correlated beyond 0.95 (−0.993; −0.980 by the Fisher information alone):
    // the speeds give the drag `f0 (a0 F_z + a1 + c0 s)`, and with the knuckle's noise
    // estimated right (0.196–0.200 m/s², the set's 0.2) the pair stays coupled although each
    // is determined to 1 %. With the noise read 25 % too high (0.22–0.27, the third
    // differences before 2026-12-18) it was −0.93. It is not the covariance step: with 0.5 ms
    // steps it is −0.993 with each of four discretizations of the process noise (BENCHMARKS.md
    // "The process noise's discretization"). What the data know is their product, the
    // slip-sinkage drag `r b f0 c0 s`, to ±0.22 % (each alone ±1.9 %), and the warning must
    // say so rather than that the data hardly separate them. Since the surface block is
    // discretized exactly (2026-12-24) c0–a0 is just past 0.95 too (0.951, their ratio ±0.62 %,
    // each ±2 %). Any such pair must be of that kind: what the data determine said, and every
    // parameter along it known by the data within ±5 %, so that the warning is information.
    let correlated: Vec<&Warning> = res
        .warnings
        .iter()
        .filter(|w| w.code == WarningCode::Correlated)
        .collect();
    assert!(
        correlated.iter().any(|w| w.parameters == ["f0", "c0"]
            && w.message.starts_with("f0 and c0 are correlated")
            && w.message.contains("the data determine their product (±0.2")),
        "{correlated:?}"
    );
    for w in &correlated {
        assert!(
            w.message.contains("the data determine their"),
            "{w:?}: does not say what the data determine"
        );
        // By the data: the standard error the warning's figures are of (a0's 95 % interval
        // here is wider, ±11 %).
        for p in &w.parameters {
            let i = res.names.iter().position(|n| n == p).unwrap();
            let half = 1.96 * res.std_error[i] / res.estimate[i];
            assert!(half < 0.05, "{w:?}: {p} only within ±{:.1} %", 100.0 * half);
        }
    }
}

/// Every free parameter's 95 % interval holds the published truth.
fn assert_truth_inside(res: &sandvib_ident::FitResult) {
    for (i, name) in res.names.iter().enumerate() {
        let (lo, hi) = res.ci95[i];
        assert!(
            lo <= TRUTH[i] && TRUTH[i] <= hi,
            "{name}: truth {} outside [{lo}, {hi}]",
            TRUTH[i]
        );
    }
}

fn report(res: &sandvib_ident::FitResult) {
    for (i, name) in res.names.iter().enumerate() {
        eprintln!(
            "{name:8} est {:12.5e} ({:+6.1} %) ci [{:.4e}, {:.4e}]",
            res.estimate[i],
            100.0 * (res.estimate[i] / TRUTH[i] - 1.0),
            res.ci95[i].0,
            res.ci95[i].1
        );
    }
    eprintln!("{:#?}", res.warnings);
}

/// The surface corner's start is the best of its grid by the likelihood: from 2 m (the
/// default) runs 01 and 03 start at 0.5 m, next to the course's corner (the fits estimate
/// about 0.6 m), where the likelihood at the start is far higher than at 2 m (measured:
/// negative log-likelihood 5.36e5 against 4.19e6).
#[test]
fn the_corner_start_is_chosen_by_the_likelihood() {
    let runs = two_loads();
    // No iterations: the result is the start.
    let (fit_s, pem) = settings(&runs[0].params, 0);
    assert_eq!(pem.surface.wavelength_min, 2.0);
    let chosen = fit(&runs, &fit_s, &pem, None).unwrap().pem.unwrap();
    let mut held = pem.clone();
    held.surface.wavelength_min_free = false;
    let at_default = fit(&runs, &fit_s, &held, None).unwrap().pem.unwrap();
    eprintln!(
        "start {} m: NLL {:.6e}; at 2 m: {:.6e}",
        chosen.model.wavelength_min, chosen.nll_initial, at_default.nll_initial
    );
    assert_eq!(chosen.model.wavelength_min, 0.5);
    assert_eq!(at_default.model.wavelength_min, 2.0);
    assert!(
        chosen.nll_initial < 0.5 * at_default.nll_initial,
        "{} against {}",
        chosen.nll_initial,
        at_default.nll_initial
    );
}

/// Runs and Jacobian columns are parallel tasks collected in a fixed order: a few iterations
/// on one and on two threads give bit-identical estimates and likelihoods.
#[test]
fn estimates_do_not_depend_on_the_thread_count() {
    let runs = two_loads();
    let (fit_s, pem) = settings(&runs[0].params, 3);
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| fit(&runs, &fit_s, &pem, None).unwrap())
    };
    let (one, two) = (on(1), on(2));
    assert_eq!(one.estimate, two.estimate);
    assert_eq!(one.std_error, two.std_error);
    assert_eq!(one.cost_final, two.cost_final);
}

/// The surface the filter tracks under a run is the course's: on run 01, with the published
/// sand, the tracked height follows the truth's `h_road` (data-samples/open-set/truth, the
/// noise-free surface under the wheel) with a correlation above 0.97 and an RMS error under
/// a quarter of the course's RMS (measured: 0.991, 0.59 mm against 4.28 mm). Validation
/// replays runs on this track.
#[test]
fn the_tracked_surface_is_the_course() {
    let runs = runs(&[("run01_ev_protobuf.mcap", "ev.toml")]);
    let (fit_s, pem) = settings(&runs[0].params, 1);
    let model = SurfaceModel {
        rms: 0.01,
        wavelength_min: 0.6,
        ..pem.surface
    };
    let track = surface_track(&runs[0], &fit_s, &pem, &TRUTH, &model).unwrap();
    let text = std::fs::read_to_string(open_set().join("truth/run01_ev_truth_100hz.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (cx, ch, ct) = (col("x[m]"), col("h_road[m]"), col("time_s"));
    let (mut a, mut b) = (Vec::new(), Vec::new());
    let mut j = 0;
    for line in lines {
        let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        // After the filter's first second, where the track has settled.
        if f[ct] < 1.0 || f[cx] > *track.x.last().unwrap() {
            continue;
        }
        while track.x[j + 1] < f[cx] {
            j += 1;
        }
        a.push(track.h[j]);
        b.push(f[ch]);
    }
    let n = a.len() as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / n;
    let (ma, mb) = (mean(&a), mean(&b));
    let cov: f64 = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - ma) * (y - mb))
        .sum::<f64>()
        / n;
    let sd = |v: &[f64], m: f64| (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
    let corr = cov / (sd(&a, ma) * sd(&b, mb));
    let rms_err = (a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / n).sqrt();
    eprintln!(
        "{} points, correlation {corr:.3}, rms error {rms_err:.5} m, course rms {:.5} m",
        a.len(),
        sd(&b, mb)
    );
    assert!(corr > 0.97, "correlation {corr}");
    assert!(rms_err < 0.25 * sd(&b, mb), "rms error {rms_err}");
}
