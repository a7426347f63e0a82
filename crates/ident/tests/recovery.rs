//! Fit of the sample runs (truth known from the generator).

mod common;

use common::{params, pem_defaults, root, sample_runs, settings_from};
use sandvib_ident::output_error::fit;
use sandvib_ident::{FitResult, FitRun, FitSettings};
use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use sandvib_model::{ParamId, Params};
use std::sync::OnceLock;

/// The recovery start of issue 4 (f0 ×0.5, c0 ×1.6, a0 ×0.7, a1 ×1.4, e0 ×0.6, k_slip ×1.8,
/// tau_kt ×0.75).
const RECOVERY: [f64; 7] = [0.5, 1.6, 0.7, 1.4, 0.6, 1.8, 0.75];

/// The default (prediction-error) fit of the seven fit runs of the sample pipeline from the
/// recovery start, made once for the tests that need it.
fn recovered() -> &'static (FitSettings, FitResult) {
    static FIT: OnceLock<(FitSettings, FitResult)> = OnceLock::new();
    FIT.get_or_init(|| {
        let truth = params("vehicles/ev-csuv.toml");
        let mut settings = settings_from(&truth, &RECOVERY, 60);
        settings.channels.retain(|(c, _)| c != "accel_body");
        let t = std::time::Instant::now();
        let res =
            sandvib_ident::pem::fit(&sample_runs(), &settings, &pem_defaults(), None).unwrap();
        eprintln!("{:?}, {} iterations", t.elapsed(), res.iterations);
        (settings, res)
    })
}

/// From the recovery start on the seven fit runs of the sample pipeline (in-band course,
/// the surface unmeasured): the likelihood falls, every estimate stays in its bounds and
/// ends within 10 % of the truth, and every truth lies inside its 95 % interval.
#[test]
fn all_seven_parameters_are_recovered() {
    let truth = params("vehicles/ev-csuv.toml");
    let free = ParamId::SAND.to_vec();
    let (settings, res) = recovered();
    for (i, id) in free.iter().enumerate() {
        eprintln!(
            "{:8} truth {:12.5e} est {:12.5e} ({:+6.1} %) ci [{:.4e}, {:.4e}]",
            id.name(),
            truth.get(*id),
            res.estimate[i],
            100.0 * (res.estimate[i] / truth.get(*id) - 1.0),
            res.ci95[i].0,
            res.ci95[i].1
        );
    }
    eprintln!("warnings {:?}", res.warnings);
    assert!(
        res.cost_final < 0.6 * res.cost_initial,
        "cost {} -> {}",
        res.cost_initial,
        res.cost_final
    );
    for (i, id) in free.iter().enumerate() {
        assert!(
            res.estimate[i] >= settings.lower[i] && res.estimate[i] <= settings.upper[i],
            "{} left its bounds",
            id.name()
        );
        let rel = res.estimate[i] / truth.get(*id) - 1.0;
        assert!(rel.abs() < 0.10, "{}: {:+.1} %", id.name(), 100.0 * rel);
        let (lo, hi) = res.ci95[i];
        assert!(
            lo <= truth.get(*id) && truth.get(*id) <= hi,
            "{}: truth {} outside [{lo}, {hi}]",
            id.name(),
            truth.get(*id)
        );
    }
}

fn quick_settings(truth: &Params) -> FitSettings {
    settings_from(truth, &[1.3; 7], 5)
}

#[test]
fn estimates_do_not_depend_on_the_thread_count() {
    let runs = sample_runs();
    let settings = quick_settings(&params("vehicles/ev-csuv.toml"));
    let with = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| fit(&runs, &settings).unwrap())
    };
    let (a, b) = (with(1), with(2));
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.estimate), bits(&b.estimate));
    assert_eq!(bits(&a.std_error), bits(&b.std_error));
}

#[test]
fn fixed_parameters_stay_and_divergence_names_the_values() {
    let runs = sample_runs();
    let truth = params("vehicles/ev-csuv.toml");
    let mut s = quick_settings(&truth);
    // Fit two parameters only: the others keep the run's values.
    s.free = vec![ParamId::KSlip, ParamId::TauKt];
    s.initial = vec![1800.0, 0.1];
    s.lower = vec![100.0, 0.01];
    s.upper = vec![20000.0, 1.0];
    let res = fit(&runs, &s).unwrap();
    assert_eq!(res.names, vec!["k_slip", "tau_kt"]);
    // A starting point whose simulation blows up is reported with its values, not as NaN.
    let mut bad = quick_settings(&truth);
    bad.free = vec![ParamId::TauKt];
    bad.initial = vec![1e-7];
    bad.lower = vec![1e-9];
    bad.upper = vec![1.0];
    // The error keeps what caused it: the run and values on top, the model's reason below.
    let msg = sandvib_ident::error::chain(&fit(&runs, &bad).unwrap_err());
    assert!(
        msg.contains("non-finite") && msg.contains("tau_kt = 9.99999"),
        "{msg}"
    );
}

/// The held-out CSV run, never seen by the fit: the fitted model follows its speeds over the
/// fit's windows (≥ 90 %), and replayed on the surface the filter estimated under it, the
/// free run's body acceleration peaks where the measured one does (within 0.2 Hz).
#[test]
fn validation_run_is_reproduced() {
    use sandvib_ident::output_error::FitProblem;
    use sandvib_ident::pem::surface_track;
    use sandvib_model::signal::welch;
    use sandvib_model::sim::Sampled;
    use sandvib_model::{Plant, Simulator, Surface};
    let truth = params("vehicles/ev-csuv.toml");
    let (settings, res) = recovered();
    // The held-out CSV run, never seen by the fit.
    let text = std::fs::read_to_string(root().join("pipelines/sample.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let map =
        ChannelMap::try_from(table["channels"]["testrig_csv"].as_table().unwrap().clone()).unwrap();
    let ing = ingest(
        "ev-off-180",
        &root().join("data-samples/logs/ev-off-180.csv"),
        "testrig_csv",
        &map,
        &IngestOptions::default(),
    )
    .unwrap();
    let mut fitted = truth;
    for (id, v) in settings.free.iter().zip(&res.estimate) {
        fitted.set(*id, *v);
    }
    let validate = [FitRun {
        data: ing.run.clone(),
        params: fitted,
        tolerances: sandvib_model::Tolerances::exact(),
    }];
    let problem = FitProblem::new(&validate, settings).unwrap();
    let values: Vec<f64> = settings.free.iter().map(|id| fitted.get(*id)).collect();
    let fits = problem.window_fit_percent(&values).unwrap();
    for (c, (name, _)) in settings.channels.iter().enumerate().take(3) {
        let fp = fits[c].unwrap();
        eprintln!("{name}: fit {fp:.1} %");
        assert!(fp >= 90.0, "{name}: fit {fp:.1} % on the validation run");
    }
    // The vibration frequency: a free run of the fitted model driven by the measured torque
    // on the surface the filter tracked under this run, against the measured body
    // acceleration, after a 2 s start-up.
    let d = &ing.run;
    let model = res.pem.as_ref().unwrap().model;
    let track = surface_track(
        &validate[0],
        settings,
        &pem_defaults(),
        &res.estimate,
        &model,
    )
    .unwrap();
    let surface = Surface::from_profile(&track.x, &track.h, 0.01).unwrap();
    let plant = Plant::new(&fitted);
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let tq = d.signal("motor_torque").unwrap();
    let input = Sampled::new(0.0, 1.0 / d.rate, tq.to_vec()).unwrap();
    let (wm, ww, v) = (
        d.signal("motor_speed").unwrap(),
        d.signal("wheel_speed").unwrap(),
        d.signal("vehicle_speed").unwrap(),
    );
    let x0 = plant.window_state(wm[0], ww[0], v[0]);
    let tr = sim.simulate(&input, x0, 0.0, 1e-3, d.t.len()).unwrap();
    let sim_body: Vec<f64> = tr.aux.iter().skip(2000).map(|a| a.a_body).collect();
    let meas_body: Vec<f64> = d
        .signal("accel_body")
        .unwrap()
        .iter()
        .skip(2000)
        .copied()
        .collect();
    let (fs, fm) = (
        welch(&sim_body, 1000.0, 4096).peak(1.0, 6.0).unwrap(),
        welch(&meas_body, 1000.0, 4096).peak(1.0, 6.0).unwrap(),
    );
    eprintln!("body-acceleration peak: simulated {fs:.2} Hz, measured {fm:.2} Hz");
    assert!(
        (fs - fm).abs() <= 0.2,
        "simulated {fs:.2} Hz vs measured {fm:.2} Hz"
    );
}

#[test]
fn multi_start_keeps_the_best_start() {
    let runs = sample_runs();
    let truth = params("vehicles/ev-csuv.toml");
    let mut s = settings_from(&truth, &[1.0; 7], 4);
    s.free = vec![ParamId::KSlip, ParamId::TauKt];
    s.initial = vec![3000.0, 0.2];
    s.lower = vec![100.0, 0.01];
    s.upper = vec![20000.0, 1.0];
    s.starts = 3;
    let res = fit(&runs, &s).unwrap();
    assert_eq!(res.starts.len(), 3);
    let starts: Vec<_> = res.starts.iter().map(|st| st.clone().unwrap()).collect();
    // The first start is the configured one; the others differ from it and stay in bounds.
    assert_eq!(starts[0].initial, s.initial);
    for st in &starts[1..] {
        assert_ne!(st.initial, s.initial);
        for (i, v) in st.initial.iter().enumerate() {
            assert!((s.lower[i]..=s.upper[i]).contains(v), "{v} out of bounds");
        }
    }
    let best = starts
        .iter()
        .map(|st| st.cost_final)
        .fold(f64::INFINITY, f64::min);
    let chosen = starts
        .iter()
        .find(|st| st.estimate == res.estimate)
        .unwrap();
    assert_eq!(chosen.cost_final, best);
    assert!(
        res.simulations
            > starts
                .iter()
                .map(|st| st.iterations as usize)
                .sum::<usize>()
    );
}

/// Outliers (spikes of 2 m/s in the vehicle speed, as from a GNSS dropout)
/// pull a least-squares fit of f0 and e0 away from the fit of the clean data; a robust loss
/// stays much closer to its clean fit.
#[test]
fn robust_loss_resists_outliers() {
    use sandvib_ident::Loss;
    let clean = sample_runs();
    let mut spiky = clean.clone();
    for run in &mut spiky {
        let n = run.data.t.len();
        let v = run.data.signal_mut("vehicle_speed").unwrap();
        // Every 200th sample of the 1 kHz grid: 5 % of the samples that the 100 Hz residuals use.
        for i in (0..n).filter(|i| i % 200 == 0) {
            v[i] += 2.0;
        }
    }
    let truth = params("vehicles/ev-csuv.toml");
    let mut s = settings_from(&truth, &[1.0; 7], 15);
    s.free = vec![ParamId::F0, ParamId::E0];
    s.initial = vec![1.3 * truth.get(ParamId::F0), 0.8 * truth.get(ParamId::E0)];
    s.lower = vec![1e4, 0.1];
    s.upper = vec![1e7, 100.0];
    // Each loss against its own fit of the clean data: a robust loss also weighs the clean
    // residuals differently (body acceleration has the largest), so it has its own optimum.
    let distance = |s: &FitSettings| {
        let reference = fit(&clean, s).unwrap().estimate;
        let res = fit(&spiky, s).unwrap();
        res.estimate
            .iter()
            .zip(&reference)
            .map(|(e, r)| (e / r - 1.0).abs())
            .sum::<f64>()
    };
    let plain = distance(&s);
    s.loss = Loss::Huber;
    s.loss_scale = 0.1;
    let huber = distance(&s);
    s.loss = Loss::SoftL1;
    let soft = distance(&s);
    eprintln!("off the clean fit: least squares {plain:.4}, Huber {huber:.4}, soft-L1 {soft:.4}");
    assert!(
        huber < 0.5 * plain,
        "Huber {huber} vs least squares {plain}"
    );
    assert!(
        soft < 0.5 * plain,
        "soft-L1 {soft} vs least squares {plain}"
    );
}
