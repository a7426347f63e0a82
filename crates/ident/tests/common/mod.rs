//! Fixtures shared by the identification tests and the solver comparison: the sample fit
//! runs, the shipped parameter files, and the default fit settings.

#![allow(dead_code)]

use sandvib_ident::pem::{CHANNELS, PemSettings, SurfaceModel};
use sandvib_ident::{FitRun, FitSettings, Loss};
use sandvib_ingest::generate::{Recording, to_mcap};
use sandvib_ingest::{ChannelMap, IngestOptions, ingest};
use sandvib_model::sim::Trajectory;
use sandvib_model::{ParamId, Params, Plant, Sand, Simulator, Surface, SurfaceSpec, Vehicle};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

pub fn params(vehicle: &str) -> Params {
    let read = |p: &str| std::fs::read_to_string(root().join("data-samples").join(p)).unwrap();
    let (v, _) = Vehicle::from_toml(&read(vehicle), vehicle).unwrap();
    let (s, _) = Sand::from_toml(&read("sand/dry-sand.toml"), "sand").unwrap();
    Params::new(v, s)
}

/// The cases of a data-driven test: every `.toml` file in `tests/NAME/` (sorted), each read
/// as a `T`, with its path; at least one.
pub fn cases<T: serde::de::DeserializeOwned>(name: &str) -> Vec<(PathBuf, T)> {
    let dir = root().join("crates/ident/tests").join(name);
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    paths.sort();
    assert!(!paths.is_empty(), "no cases in {}", dir.display());
    paths
        .into_iter()
        .map(|p| {
            let case = toml::from_str(&std::fs::read_to_string(&p).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, case)
        })
        .collect()
}

/// The sample pipeline's channel map of the test rig's logs.
pub fn sample_map() -> ChannelMap {
    let text = std::fs::read_to_string(root().join("pipelines/sample.toml")).unwrap();
    let table: toml::Table = text.parse().unwrap();
    ChannelMap::try_from(table["channels"]["testrig"].as_table().unwrap().clone()).unwrap()
}

/// `p` with `kg` more sprung mass (and vehicle mass): a load a little above `p`'s, as the
/// close-load cases (`tests/load-cases/`) and `examples/coverage` take it.
pub fn with_added_sprung_mass(p: &Params, kg: f64) -> Params {
    let mut q = *p;
    q.vehicle.sprung_mass += kg;
    q.vehicle.mass += kg;
    q
}

/// The surface of a generated run: ISO 8608-like (waviness 2), 0.4–6 m, 4 mm RMS.
pub fn course_surface(seed: u64) -> Surface {
    Surface::new(&SurfaceSpec::band(0.004, 0.4, 6.0, seed)).unwrap()
}

/// Length of a generated run, s.
pub const GENERATED_DURATION: f64 = 12.0;

/// One run of a generated test day ([`generated_run`]).
pub struct DayRun<'a> {
    pub name: &'a str,
    pub params: &'a Params,
    /// Torque after the first second, Nm.
    pub torque_high: f64,
    /// Seeds the logger's noise.
    pub seed: u64,
}

/// The torque request of generated `run`: 20 Nm for a second, then `run.torque_high`.
fn generated_torque(run: &DayRun) -> impl Fn(f64) -> f64 {
    let high = run.torque_high;
    move |t: f64| if t < 1.0 { 20.0 } else { high }
}

/// The simulated truth of generated `run` on `surface`: 12 s of the EV with `run.params`,
/// the torque of [`generated_torque`].
pub fn generated_truth(run: &DayRun, surface: &Surface) -> Trajectory {
    let plant = Plant::new(run.params);
    let sim = Simulator::new(&plant, surface, 5e-4).unwrap();
    let x0 = plant.rolling_state(2.0, 20.0, surface.eval(0.0).0);
    let n = (GENERATED_DURATION * 1000.0) as usize + 1;
    sim.simulate(&generated_torque(run), x0, 0.0, 1e-3, n)
        .unwrap()
}

/// One generated run of a test day ([`generated_truth`]), logged as MCAP by the sample
/// logger into `dir`, and read back through `ingest` with `map`.
pub fn generated_run(dir: &Path, map: &ChannelMap, run: &DayRun, surface: &Surface) -> FitRun {
    logged_run(dir, map, run, &generated_truth(run, surface))
}

/// `truth` of generated `run` logged as MCAP by the sample logger into `dir`, and read back
/// through `ingest` with `map`.
pub fn logged_run(dir: &Path, map: &ChannelMap, run: &DayRun, truth: &Trajectory) -> FitRun {
    let torque = generated_torque(run);
    let request: Vec<f64> = truth.t.iter().map(|t| torque(*t)).collect();
    let rec = Recording {
        truth,
        torque_request: &request,
        vib_control: false,
        tire_radius: run.params.vehicle.tire_radius,
        seed: run.seed ^ 0x5eed,
        metadata: BTreeMap::from([("run".to_string(), run.name.to_string())]),
        attachments: Vec::new(),
        start_ns: sandvib_ingest::generate::BASE_NS,
    };
    let path = dir.join(format!("{}.mcap", run.name));
    std::fs::write(&path, to_mcap(&rec, true).unwrap()).unwrap();
    let ing = ingest(run.name, &path, "testrig", map, &IngestOptions::default()).unwrap();
    FitRun {
        data: ing.run,
        params: *run.params,
        tolerances: sandvib_model::Tolerances::exact(),
    }
}

/// The mean surface height under a generated run's `truth` after its first second (where
/// the fits' likelihood starts): what the runs' levels alone cannot tell from the static
/// sinkage `a0 W + a1`, since the resistance sees `f0 (a0 W + a1 + h)`
/// (`examples/coverage`, `COVERAGE_ORACLE=1`).
pub fn mean_height_under(truth: &Trajectory, surface: &Surface) -> f64 {
    let xi = sandvib_model::sim::idx::X;
    let h: Vec<f64> = (truth.t.iter().zip(&truth.x))
        .filter(|(t, _)| **t >= 1.0)
        .map(|(_, x)| surface.eval(x[xi]).0)
        .collect();
    h.iter().sum::<f64>() / h.len() as f64
}

/// The three runs of generated test day `day` (as `examples/coverage` has them): the EV
/// `vehicles.0` at 190 and 225 Nm, the other vehicle `vehicles.1` at 210 Nm, seeded from
/// `1000 day`, each made by `make`.
pub fn generated_day(
    vehicles: (&Params, &Params),
    day: u64,
    make: &dyn Fn(&DayRun) -> FitRun,
) -> Vec<FitRun> {
    let s = 1000 * day;
    [
        ("ev-190", vehicles.0, 190.0, s + 1),
        ("ev-225", vehicles.0, 225.0, s + 2),
        ("loaded-210", vehicles.1, 210.0, s + 3),
    ]
    .into_iter()
    .map(|(name, params, torque_high, seed)| {
        make(&DayRun {
            name,
            params,
            torque_high,
            seed,
        })
    })
    .collect()
}

pub fn sample_runs() -> Vec<FitRun> {
    let map = sample_map();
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
            tolerances: sandvib_model::Tolerances::exact(),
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
/// wavelength estimated, its longest fixed at 6 m, no steeper part.
pub fn pem_defaults() -> PemSettings {
    PemSettings {
        surface: SurfaceModel {
            rms: 0.004,
            rms_free: true,
            wavelength_min: 2.0,
            wavelength_min_free: true,
            wavelength_max: 6.0,
            wavelength_max_free: false,
            steep_rms: 0.0,
            steep_rms_free: false,
            steep_wavelength: 6.0,
            steep_wavelength_free: false,
            rms_growth: 1.0,
            rms_growth_free: false,
        },
        estimate_asked: false,
        channels: CHANNELS.iter().map(|c| c.to_string()).collect(),
        noise: Vec::new(),
        block: 1.0,
        burn_in: 0.2,
    }
}

/// A surface drawn from the filter's own surface model (`pem` module docs): the OU process
/// in distance (corner 6 m) through the fourth-order Butterworth low-pass at 0.6 m, less
/// its first-order high-passed slow part, integrated in steps of 1 mm over 400 m and
/// scaled to 4 mm RMS. With it the filter's surface model is exactly right, so what is
/// left of a bias is the filter's, not the spectrum's.
pub fn model_surface(seed: u64) -> Surface {
    let mut rng = sandvib_model::rng::SplitMix64::new(seed ^ 0xabcd);
    let (alpha, beta) = (std::f64::consts::TAU / 6.0, std::f64::consts::TAU / 0.6);
    let zeta = sandvib_ident::pem::BUTTERWORTH;
    let dx = 1e-3;
    let n = 400_000;
    // Start near stationarity: run 200 m first and drop it.
    let (mut h1, mut y1, mut u1, mut y2, mut u2, mut m) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut xs = Vec::with_capacity(n);
    let mut hs = Vec::with_capacity(n);
    for k in 0..n + 200_000 {
        h1 += -alpha * h1 * dx + (2.0 * alpha * dx).sqrt() * rng.normal();
        let du1 = beta * beta * (h1 - y1) - 2.0 * zeta[0] * beta * u1;
        y1 += u1 * dx;
        u1 += du1 * dx;
        let du2 = beta * beta * (y1 - y2) - 2.0 * zeta[1] * beta * u2;
        y2 += u2 * dx;
        u2 += du2 * dx;
        m += alpha * (y2 - m) * dx;
        if k >= 200_000 {
            xs.push((k - 200_000) as f64 * dx);
            hs.push(y2 - m);
        }
    }
    let mean = hs.iter().sum::<f64>() / n as f64;
    let rms = (hs.iter().map(|h| (h - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    for h in &mut hs {
        *h *= 0.004 / rms;
    }
    Surface::from_profile(&xs, &hs, 0.01).unwrap()
}
