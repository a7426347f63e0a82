//! Coverage study of the prediction-error fit (a benchmark, not a test: it takes minutes).
//!
//! Do the reported 95 % intervals hold the truth as often as they claim? Generated test days
//! with a fixed truth (`data-samples/sand/dry-sand.toml`) and, per day, new surfaces and new
//! sensor noise: three 12 s runs (the EV at two torque levels, the loaded EV at one), each on
//! its own in-band surface (ISO 8608-like, waviness 2, 0.4–6 m, 4 mm RMS), written as MCAP by
//! the sample logger and read back through `ingest` with the sample pipeline's channel map.
//! Each day is fitted from the recovery start (f0 ×0.5, c0 ×1.6, a0 ×0.7, a1 ×1.4, e0 ×0.6,
//! k_slip ×1.8, tau_kt ×0.75) with the defaults of `sandvib fit` (every noise estimated).
//!
//! ```text
//! cargo build --release --workspace --example coverage
//! target/release/examples/coverage [DAYS] [FIRST_SEED] [MAX_ITERATIONS]
//! ```
//!
//! (`--workspace`, so that the features resolve as for the binary and the release build of
//! polars is reused.) Prints one line per day and, per parameter, how many intervals held the
//! truth, the median |error| and the median half-width of the 95 % interval (an interval as
//! wide as the data need has the median |error| near a third of it, 0.674 / 1.96 for a normal
//! error; much less, and the interval is wider than they need). Reported in BENCHMARKS.md. The variants there are set by environment
//! variables: `COVERAGE_WLMAX=M` (the surface model's longest wavelength, default 6 m, as
//! `sandvib fit`), `COVERAGE_WLMAX_FREE=1` (estimate it), `COVERAGE_OTHER_LOAD=vehicles/…`
//! (the third run's vehicle), `COVERAGE_SPRUNG_MASS_ADDED=KG` (instead, the EV with that
//! much more sprung mass and vehicle mass: loads close together), `COVERAGE_SAND=FILE`
//! (another truth), `COVERAGE_PROFILE=1`
//! (also refit with a0, a1 held at the truth and print the likelihood difference),
//! `COVERAGE_SURFACE_MODEL=1` (each run's surface drawn from the filter's own surface model
//! instead of the band of sinusoids, so that what is left of a bias is the filter's),
//! `COVERAGE_STEEP=1` (the surface model's steeper part estimated), `COVERAGE_GROWTH=1`
//! (the surface's RMS growth along a run estimated),
//! `COVERAGE_MIX=1` (each day's course from issue 32's mix of spectra: waviness 1.5–3, bands
//! out to 50 m, washboards, a rising RMS; see `mix_course`), with `COVERAGE_REALISTIC=1`
//! drawn as the independent `open-surfaces` generator draws its courses (1 500 sinusoids
//! uniform in wavenumber from 0.2 m, complex-Gaussian amplitudes, a 0.2 m tyre envelope),
//! `COVERAGE_ORACLE=1` (per day the mean surface height under each run, the a0, a1 and the
//! sinkages at the two loads of the line through the static sinkages plus them, which is
//! what the levels alone tell since the resistance sees the sinkage plus the surface under
//! it, beside the fit's sinkages; and their medians),
//! `COVERAGE_NOISE_TRUE=1` (the logger's noise levels given instead of estimated),
//! `COVERAGE_VERBOSE=1` (every warning, the surface and the noise and innovations per
//! channel).

#[path = "../tests/common/mod.rs"]
mod common;

use sandvib_ident::pem::fit;
use sandvib_ident::{FitRun, FitSettings};
use sandvib_ingest::ChannelMap;
use sandvib_model::{ParamId, Params, Sand, Surface, Vehicle, WarningCode};
use std::path::Path;
use std::time::Instant;

const FACTORS: [f64; 7] = [0.5, 1.6, 0.7, 1.4, 0.6, 1.8, 0.75];

fn params(vehicle: &str) -> Params {
    let read =
        |p: &str| std::fs::read_to_string(common::root().join("data-samples").join(p)).unwrap();
    let (v, _) = Vehicle::from_toml(&read(vehicle), vehicle).unwrap();
    let sand = std::env::var("COVERAGE_SAND").map_or_else(
        |_| read("sand/dry-sand.toml"),
        |p| std::fs::read_to_string(p).unwrap(),
    );
    let (s, _) = Sand::from_toml(&sand, "sand").unwrap();
    Params::new(v, s)
}

/// The surface of one run.
fn surface_of(run: &common::DayRun) -> Surface {
    if std::env::var_os("COVERAGE_SURFACE_MODEL").is_some() {
        common::model_surface(run.seed)
    } else if std::env::var_os("COVERAGE_MIX").is_some() {
        Surface::new(&mix_course(run.seed / 1000, run.seed)).unwrap()
    } else {
        common::course_surface(run.seed)
    }
}

/// With `COVERAGE_ORACLE=1`, per run its static load and the mean surface height under it
/// ([`common::mean_height_under`]).
type Heights = std::cell::RefCell<Vec<(f64, f64)>>;

/// One run on its own surface ([`common::generated_run`]).
fn run(dir: &Path, map: &ChannelMap, run: &common::DayRun, heights: &Heights) -> FitRun {
    let surface = surface_of(run);
    let truth = common::generated_truth(run, &surface);
    if std::env::var_os("COVERAGE_ORACLE").is_some() {
        let load = sandvib_model::Plant::new(run.params).static_load();
        heights
            .borrow_mut()
            .push((load, common::mean_height_under(&truth, &surface)));
    }
    common::logged_run(dir, map, run, &truth)
}

/// The line through the runs' static sinkages plus the mean surface height under each
/// (least squares over the runs): what a fit that got everything else exactly right would
/// read from the levels alone, since the resistance sees `f0 (a0 W + a1 + h̄)`. Its relative
/// errors against the truth `a0`, `a1`, and of its sinkage at the least and the largest
/// load. Not a bound on a fit: on 20 mixed days the fit's sinkage was within 1.5 % (median)
/// where the levels alone are off by up to 25 % (BENCHMARKS.md, "The longer corner where
/// asked, and what the levels tell").
fn oracle_split(heights: &[(f64, f64)], a0: f64, a1: f64) -> [f64; 4] {
    let n = heights.len() as f64;
    let (sw, ss) = heights.iter().fold((0.0, 0.0), |(sw, ss), (w, h)| {
        (sw + w, ss + a0 * w + a1 + h)
    });
    let (mw, ms) = (sw / n, ss / n);
    let (sxy, sxx) = heights.iter().fold((0.0, 0.0), |(sxy, sxx), (w, h)| {
        let s = a0 * w + a1 + h;
        (sxy + (w - mw) * (s - ms), sxx + (w - mw) * (w - mw))
    });
    let b0 = sxy / sxx;
    let b1 = ms - b0 * mw;
    let at = |w: f64| (b0 * w + b1) / (a0 * w + a1) - 1.0;
    let lo = heights.iter().map(|h| h.0).fold(f64::INFINITY, f64::min);
    let hi = heights
        .iter()
        .map(|h| h.0)
        .fold(f64::NEG_INFINITY, f64::max);
    [b0 / a0 - 1.0, b1 / a1 - 1.0, at(lo), at(hi)]
}

/// The fit's static sinkage at its least and largest load against the truth `a0 W + a1`
/// there (relative errors): from the loads' line, or, where the fit could not split the
/// sinkage, its one sum at the mean load (twice).
fn fit_sinkages(res: &sandvib_ident::FitResult, a0: f64, a1: f64) -> Option<[f64; 2]> {
    let p = res.pem.as_ref()?;
    if let Some(s) = &p.static_sinkage {
        let e = s.sum / (a0 * s.load + a1) - 1.0;
        return Some([e, e]);
    }
    let l = p.load_sinkages.as_ref()?;
    let err = |i: usize| l.sum[i] / (a0 * l.loads[i] + a1) - 1.0;
    Some([err(0), err(l.loads.len() - 1)])
}

/// The course of `day` in the mix of issue 32 (`COVERAGE_MIX=1`): waviness drawn uniform in
/// 1.5–3, the band out to 6, 20 or 50 m by turns, a 2 mm washboard at 0.6 m every fourth
/// day and an RMS that doubles over the first 100 m every fourth day (the two apart),
/// scaled so that 4 mm of the height lies in 0.4–6 m as on the sample course. Every run of
/// a day has that course's spectrum, each its own realization (`seed`).
fn mix_course(day: u64, seed: u64) -> sandvib_model::SurfaceSpec {
    let mut rng = sandvib_model::rng::SplitMix64::new(day ^ 0x006d_6978);
    let waviness = 1.5 + 1.5 * rng.uniform_from_zero();
    let wavelength_max = [6.0, 20.0, 50.0][(day % 3) as usize];
    // As the independent generator: sinusoids uniform in wavenumber from 0.2 m (most of them
    // short), complex-Gaussian amplitudes, the height averaged over a 0.2 m contact.
    let realistic = std::env::var_os("COVERAGE_REALISTIC").is_some();
    let wavelength_min = if realistic { 0.2 } else { 0.4 };
    // Share of the variance in 0.4–6 m of a PSD ∝ k^−w over λ_min … λ_max (before the
    // envelope): the variance up to k goes as k^(1−w).
    let per_ln_k = |l: f64| (std::f64::consts::TAU / l).powf(1.0 - waviness) / (1.0 - waviness);
    let share =
        (per_ln_k(0.4) - per_ln_k(6.0)) / (per_ln_k(wavelength_min) - per_ln_k(wavelength_max));
    let rms = 0.004 / share.sqrt();
    let band = sandvib_model::SurfaceSpec::band(rms, wavelength_min, wavelength_max, seed);
    sandvib_model::SurfaceSpec {
        waviness,
        corrugation_amplitude: if day % 4 == 1 { 0.002 } else { 0.0 },
        rms_end: (day % 4 == 3).then_some(2.0 * rms),
        rms_ramp: 100.0,
        components: if realistic { 1500 } else { band.components },
        spacing: if realistic {
            sandvib_model::Spacing::Uniform
        } else {
            band.spacing
        },
        random_amplitudes: realistic,
        envelope_length: if realistic { 0.2 } else { 0.0 },
        ..band
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let days: u64 = args.get(1).map_or(20, |s| s.parse().expect("DAYS"));
    let first: u64 = args.get(2).map_or(1, |s| s.parse().expect("FIRST_SEED"));
    let max_iters: u64 = args
        .get(3)
        .map_or(60, |s| s.parse().expect("MAX_ITERATIONS"));
    let map = common::sample_map();
    let ev = params("vehicles/ev-csuv.toml");
    let other = std::env::var("COVERAGE_OTHER_LOAD")
        .unwrap_or_else(|_| "vehicles/ev-csuv-loaded.toml".to_string());
    let mut loaded = params(&other);
    if let Ok(v) = std::env::var("COVERAGE_SPRUNG_MASS_ADDED") {
        // The EV itself with this much more sprung mass, as `tests/load-cases/` has it.
        let added: f64 = v.parse().expect("COVERAGE_SPRUNG_MASS_ADDED");
        loaded = common::with_added_sprung_mass(&ev, added);
    }
    let free = ParamId::SAND.to_vec();
    let truth: Vec<f64> = free.iter().map(|id| ev.get(*id)).collect();
    let mut fs = common::settings_from(&ev, &FACTORS, max_iters);
    // The windowed fit percent beside the likelihood compares the speeds only.
    fs.channels.retain(|(c, _)| c != "accel_body");
    let mut pem = common::pem_defaults();
    if let Ok(v) = std::env::var("COVERAGE_WLMAX") {
        pem.surface.wavelength_max = v.parse().expect("COVERAGE_WLMAX");
    }
    pem.surface.wavelength_max_free = std::env::var_os("COVERAGE_WLMAX_FREE").is_some();
    if std::env::var_os("COVERAGE_STEEP").is_some() {
        // `[fit.surface] steep_rms = 0.002, steep_rms_free = true`.
        pem.surface.steep_rms = 0.002;
        pem.surface.steep_rms_free = true;
    }
    // `[fit.surface] rms_growth_free = true`.
    pem.surface.rms_growth_free = std::env::var_os("COVERAGE_GROWTH").is_some();
    // `[fit.surface] estimate_asked` (on in `sandvib fit`, off with `COVERAGE_ASKED=0`).
    pem.estimate_asked = std::env::var("COVERAGE_ASKED").map_or(true, |v| v != "0");
    if std::env::var_os("COVERAGE_NOISE_TRUE").is_some() {
        // The sample logger's noise (ingest::generate), in SI units.
        let g = 9.80665;
        pem.noise = vec![
            ("motor_speed".into(), 0.5 * std::f64::consts::TAU / 60.0),
            ("wheel_speed".into(), 0.02 / 2f64.sqrt()),
            ("vehicle_speed".into(), 0.05 / 3.6),
            ("accel_body".into(), 0.005 * g),
            ("accel_tire".into(), 0.01 * g),
            ("motor_torque".into(), 0.5),
        ];
    }
    let dir = std::env::temp_dir().join(format!("sandvib-coverage-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut inside = vec![0usize; free.len()];
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); free.len()];
    // Per parameter and day the interval's half-width relative to the truth, against which
    // a median |error| is to be read (see the module docs: about a third of it where the
    // interval is as wide as the data need).
    let mut widths: Vec<Vec<f64>> = vec![Vec::new(); free.len()];
    let mut warned = vec![0usize; free.len()];
    let mut times = Vec::new();
    // Per day: the largest |error| in standard errors, and whether the mismatch warning fired.
    let mut mismatch: Vec<(f64, bool)> = Vec::new();
    let names: Vec<&str> = free.iter().map(|id| id.info().name).collect();
    // With `COVERAGE_ORACLE=1`: per day the |error| of a0 and a1 that the mean heights alone give.
    let mut oracle: Vec<[f64; 4]> = Vec::new();
    // And the fit's static sinkage at the two loads, relative errors.
    let mut sinkages: Vec<[f64; 2]> = Vec::new();
    println!("day  {}  time", names.join("  "));
    for day in first..first + days {
        if std::env::var_os("COVERAGE_MIX").is_some() {
            let c = mix_course(day, 0);
            println!(
                "      course: waviness {:.2}, {}–{} m, {:.1} mm RMS{}{}{}",
                c.waviness,
                c.wavelength_min,
                c.wavelength_max,
                1e3 * c.rms,
                if c.corrugation_amplitude > 0.0 {
                    ", washboard 2 mm at 0.6 m"
                } else {
                    ""
                },
                if c.rms_end.is_some() {
                    ", RMS doubling over 100 m"
                } else {
                    ""
                },
                if c.random_amplitudes {
                    ", uniform random sinusoids, 0.2 m envelope"
                } else {
                    ""
                }
            );
        }
        let heights = Heights::default();
        let runs = common::generated_day((&ev, &loaded), day, &|d| run(&dir, &map, d, &heights));
        let heights = heights.into_inner();
        if !heights.is_empty() {
            let o = oracle_split(&heights, truth[2], truth[3]);
            let h: Vec<String> = heights
                .iter()
                .map(|(_, h)| format!("{:+.2}", 1e3 * h))
                .collect();
            println!(
                "      oracle: mean heights {} mm; the line through the sinkages plus them: a0 {:+.1} %, a1 {:+.1} %, sinkage {:+.1} / {:+.1} %",
                h.join(" "),
                1e2 * o[0],
                1e2 * o[1],
                1e2 * o[2],
                1e2 * o[3]
            );
            oracle.push(o);
        }
        let t = Instant::now();
        let res = match fit(&runs, &fs, &pem, None) {
            Ok(r) => r,
            Err(e) => {
                let mut chain = e.to_string();
                let mut source = std::error::Error::source(&e);
                while let Some(s) = source {
                    chain.push_str(&format!(": {s}"));
                    source = s.source();
                }
                println!("{day:3}  fit failed: {chain}");
                continue;
            }
        };
        times.push(t.elapsed().as_secs_f64());
        let mut line = format!("{day:3} ");
        for i in 0..free.len() {
            let rel = res.estimate[i] / truth[i] - 1.0;
            let (lo, hi) = res.ci95[i];
            let ok = lo <= truth[i] && truth[i] <= hi;
            inside[i] += usize::from(ok);
            errors[i].push(rel.abs());
            widths[i].push(0.5 * (hi - lo) / truth[i].abs());
            if res
                .warnings
                .iter()
                .any(|w| w.parameters.first().is_some_and(|p| p == names[i]))
            {
                warned[i] += 1;
            }
            line += &format!(" {:+6.1}%{}", 100.0 * rel, if ok { " " } else { "*" });
        }
        if std::env::var_os("COVERAGE_PROFILE").is_some() {
            // The likelihood with a0 and a1 held at the truth and the rest refitted: how
            // much worse than the estimate's is it?
            let keep: Vec<usize> = (0..free.len())
                .filter(|i| !matches!(free[*i], ParamId::A0 | ParamId::A1))
                .collect();
            let pick = |v: &[f64]| keep.iter().map(|i| v[*i]).collect::<Vec<f64>>();
            let fs2 = FitSettings {
                free: keep.iter().map(|i| free[*i]).collect(),
                initial: pick(&res.estimate),
                lower: pick(&fs.lower),
                upper: pick(&fs.upper),
                ..fs.clone()
            };
            let res2 = fit(&runs, &fs2, &pem, None).unwrap();
            let (a, b) = (
                res.pem.as_ref().unwrap().nll_final,
                res2.pem.as_ref().unwrap().nll_final,
            );
            println!(
                "      NLL at the estimate {a:.3}, with a0, a1 at the truth {b:.3} (+{:.3})",
                b - a
            );
            let refit: Vec<String> = keep
                .iter()
                .zip(&res2.estimate)
                .zip(&res2.ci95)
                .map(|((i, e), (lo, hi))| {
                    let ok = *lo <= truth[*i] && truth[*i] <= *hi;
                    format!(
                        "{} {:+.2}%{}",
                        names[*i],
                        100.0 * (e / truth[*i] - 1.0),
                        if ok { "" } else { "*" }
                    )
                })
                .collect();
            println!("      refitted there: {}", refit.join(", "));
        }
        if let Some(f) = fit_sinkages(&res, truth[2], truth[3]).filter(|_| !oracle.is_empty()) {
            println!(
                "      the fit's static sinkage {:+.1} / {:+.1} %",
                1e2 * f[0],
                1e2 * f[1]
            );
            sinkages.push(f);
        }
        if let Some(l) = res.pem.as_ref().and_then(|p| p.load_sinkages.as_ref()) {
            let levels: Vec<String> = (l.run_levels.iter())
                .map(|r| format!("{:.2} ± {:.2}", 1e3 * r.level, 1e3 * r.level_std))
                .collect();
            let chi2 = l
                .level_scatter
                .map_or("-".to_string(), |(c, k)| format!("{c:.1} on {k}"));
            println!(
                "      the runs' levels {} mm, χ² {chi2}, the loads' line's errors ×{:.2}",
                levels.join(", "),
                l.scale
            );
        }
        let (z, warn) = mismatch_line(&res, &truth);
        println!(
            "{line}  {:.1} s, {} iterations",
            times.last().unwrap(),
            res.iterations
        );
        println!("      {warn}");
        mismatch.push((
            z,
            res.warnings
                .iter()
                .any(|w| w.code == WarningCode::SurfaceMismatch),
        ));
        if std::env::var_os("COVERAGE_VERBOSE").is_some() {
            for w in &res.warnings {
                println!("      {w}");
            }
            let pr = res.pem.as_ref().unwrap();
            println!(
                "      surface rms {:.5} m, corner {:.3} m, growth {:.3} per 100 m",
                pr.surface_rms, pr.model.wavelength_min, pr.model.rms_growth
            );
            for s in &pr.innovations {
                println!(
                    "      {} {}: noise {:.4}{} std {:.3} lag1 {:+.3}",
                    s.run,
                    s.channel,
                    s.noise,
                    if s.noise_estimated { " (est.)" } else { "" },
                    s.std,
                    s.lag1
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let n = times.len();
    println!("\n{n} days fitted; * = truth outside the 95 % interval");
    println!(
        "| parameter | truth | inside 95 % | median abs error | median half-width of the interval | flagged |"
    );
    println!("|---|---|---|---|---|---|");
    let median_of = |v: &[f64]| {
        let mut e = v.to_vec();
        e.sort_by(f64::total_cmp);
        e.get(e.len() / 2).copied().unwrap_or(f64::NAN)
    };
    for i in 0..free.len() {
        println!(
            "| {} | {} | {}/{n} | {:.2} % | {:.2} % | {} |",
            names[i],
            truth[i],
            inside[i],
            100.0 * median_of(&errors[i]),
            100.0 * median_of(&widths[i]),
            warned[i]
        );
    }
    if !oracle.is_empty() {
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        let of = |v: &[[f64; 4]], i: usize| 1e2 * median(v.iter().map(|o| o[i].abs()).collect());
        println!(
            "oracle (the levels alone, with the mean heights under the runs): median |error| a0 {:.2} %, a1 {:.2} %, sinkage {:.2} / {:.2} %",
            of(&oracle, 0),
            of(&oracle, 1),
            of(&oracle, 2),
            of(&oracle, 3)
        );
        let fs = |i: usize| 1e2 * median(sinkages.iter().map(|s| s[i].abs()).collect());
        println!(
            "the fit's static sinkage: median |error| {:.2} / {:.2} % ({} days)",
            fs(0),
            fs(1),
            sinkages.len()
        );
    }
    let far: Vec<bool> = mismatch.iter().filter(|m| m.0 > 3.0).map(|m| m.1).collect();
    let near: Vec<bool> = mismatch
        .iter()
        .filter(|m| m.0 <= 3.0)
        .map(|m| m.1)
        .collect();
    let count = |v: &[bool]| v.iter().filter(|w| **w).count();
    println!(
        "surface_mismatch: on {}/{} days with an estimate > 3 standard errors off, on {}/{} of the others",
        count(&far),
        far.len(),
        count(&near),
        near.len()
    );
    times.sort_by(f64::total_cmp);
    if n > 0 {
        println!(
            "fit time: median {:.1} s, max {:.1} s",
            times[n / 2],
            times[n - 1]
        );
    }
}

/// A day's largest |error| in the estimate's standard errors (the likelihood's sandwich,
/// before any widening: `res.ci95` may hold the loads' line or the step towards a richer
/// surface model), and a line with it and, per mismatch check, its score and the largest
/// expected change in standard errors.
fn mismatch_line(res: &sandvib_ident::FitResult, truth: &[f64]) -> (f64, String) {
    let (worst, z) = (0..truth.len())
        .map(|i| (i, (res.estimate[i] - truth[i]).abs() / res.std_error[i]))
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    let mut line = format!(
        "largest error {z:.1} standard errors ({});",
        res.names[worst]
    );
    for c in res.pem.iter().flat_map(|p| &p.mismatch) {
        let (i, m) = c
            .change_std
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .unwrap();
        line += &format!(
            " {} score {:.1} step {:+.2}, {} {:+.1} se;",
            c.alternative, c.score, c.step, res.names[i], m
        );
    }
    let warned = res
        .warnings
        .iter()
        .any(|w| w.code == WarningCode::SurfaceMismatch);
    line += if warned { " WARNED" } else { "" };
    (z, line)
}
