//! The full nonlinear model: static equilibrium, step-size convergence, blow-up detection,
//! and the paper's Fig. 10 and Fig. 15 behaviour.

mod common;

use sandvib_model::signal::welch;
use sandvib_model::sim::{Piecewise, Simulator, idx};
use sandvib_model::{ModelError, Params, Plant, Surface, SurfaceSpec, Trajectory};

/// The surface of the Fig. 10 comparison: 5 mm RMS, wavelengths 0.2–1 m.
fn sand_surface(seed: u64) -> Surface {
    Surface::new(&SurfaceSpec {
        rms: 0.005,
        wavelength_min: 0.2,
        wavelength_max: 1.0,
        seed,
        length: 1000.0,
        // Equal amplitudes: the short-wavelength texture these tests were written for.
        waviness: 1.0,
        ..SurfaceSpec::band(0.0, 1.0, 1.0, 0)
    })
    .unwrap()
}

/// A constant wheel torque from 3 m/s without slip, at 1 kHz output.
fn constant_wheel_torque(
    p: &Params,
    wheel_torque: f64,
    surface: &Surface,
    seconds: f64,
    step: f64,
) -> Trajectory {
    let plant = Plant::new(p);
    let t_m = wheel_torque / p.vehicle.gear_ratio;
    let x0 = plant.rolling_state(3.0, t_m, surface.eval(0.0).0);
    let sim = Simulator::new(&plant, surface, step).unwrap();
    sim.simulate(
        &|_t: f64| t_m,
        x0,
        0.0,
        1e-3,
        (seconds * 1000.0) as usize + 1,
    )
    .unwrap()
}

/// Welch spectrum of one signal after the first 2 s (the start-up transient), 4 s segments.
fn spectrum(signal: impl Iterator<Item = f64>) -> sandvib_model::signal::Spectrum {
    let x: Vec<f64> = signal.skip(2000).collect();
    welch(&x, 1000.0, 4096)
}

#[test]
fn static_equilibrium_holds() {
    for p in [common::ev(), common::conventional()] {
        let plant = Plant::new(&p);
        let surface = Surface::flat();
        let x0 = plant.initial_state(0.0, 0.0, 0.0, 0.0, 0.0);
        let z0 = p.sand.a0 * plant.static_load() + p.sand.a1;
        assert_eq!(x0[idx::Z_T], z0);
        assert_eq!(x0[idx::Z_M2], z0);
        let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
        let tr = sim.simulate(&|_t: f64| 0.0, x0, 0.0, 1e-3, 5001).unwrap();
        for (x, t) in tr.x.iter().zip(&tr.t) {
            for i in 0..x.len() {
                assert!(
                    (x[i] - x0[i]).abs() <= 1e-12 * (1.0 + x0[i].abs()),
                    "t = {t}: state {i} moved from {} to {}",
                    x0[i],
                    x[i]
                );
            }
        }
        assert!(
            tr.aux
                .iter()
                .all(|a| (a.f_z - plant.static_load()).abs() < 1e-9)
        );
    }
}

#[test]
fn halving_the_step_changes_outputs_little() {
    // Stated tolerance: every state and output moves by less than 1e-4 of its own range over
    // the run when the 0.5 ms step is halved (RK4's error shrinks 16-fold per halving).
    let p = common::ev();
    let surface = sand_surface(1);
    let coarse = constant_wheel_torque(&p, 2000.0, &surface, 6.0, 5e-4);
    let fine = constant_wheel_torque(&p, 2000.0, &surface, 6.0, 2.5e-4);
    let columns = |tr: &Trajectory| -> Vec<Vec<f64>> {
        let mut cols: Vec<Vec<f64>> = (0..9)
            .map(|i| tr.x.iter().map(|x| x[i]).collect())
            .collect();
        cols.extend((0..9).map(|i| tr.aux.iter().map(|a| a.to_array()[i]).collect()));
        cols
    };
    for (k, (c, f)) in columns(&coarse).iter().zip(columns(&fine)).enumerate() {
        let range =
            f.iter().cloned().fold(f64::MIN, f64::max) - f.iter().cloned().fold(f64::MAX, f64::min);
        let diff = c
            .iter()
            .zip(&f)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            diff <= 1e-4 * range.max(1e-9),
            "column {k}: max change {diff:e} vs range {range:e}"
        );
    }
}

#[test]
fn blow_up_is_reported_with_time_and_state() {
    // A 50 ms step is far beyond RK4's stability limit for the 10 Hz shaft mode and the 80 ms
    // traction lag with K_t: the state grows without bound and must be reported, not returned.
    let p = common::ev();
    let plant = Plant::new(&p);
    let surface = Surface::flat();
    let sim = Simulator::new(&plant, &surface, 0.05).unwrap();
    let x0 = plant.initial_state(80.0, 8.8, 3.0, 200.0, 0.0);
    let err = sim
        .simulate(&|_t: f64| 200.0, x0, 0.0, 0.05, 2000)
        .unwrap_err();
    match &err {
        ModelError::NonFinite { t, state } => {
            assert!(*t > 0.0 && *t < 100.0);
            assert!(state.iter().any(|v| !v.is_finite()));
        }
        other => panic!("expected NonFinite, got {other}"),
    }
    let msg = err.to_string();
    assert!(msg.contains("t = ") && msg.contains("omega_m="), "{msg}");
}

#[test]
fn bad_step_is_refused() {
    let plant = Plant::new(&common::ev());
    let surface = Surface::flat();
    for step in [0.0, -1e-3, f64::NAN, 1.0] {
        assert!(
            matches!(
                Simulator::new(&plant, &surface, step),
                Err(ModelError::BadOption { .. })
            ),
            "step {step}"
        );
    }
}

#[test]
fn paper_fig10_ev_vibrates_more_than_conventional() {
    // The same 2000 Nm at the wheels and the same surface for both vehicles.
    let surface = sand_surface(1);
    let ev = constant_wheel_torque(&common::ev(), 2000.0, &surface, 8.0, 5e-4);
    let cv = constant_wheel_torque(&common::conventional(), 2000.0, &surface, 8.0, 5e-4);
    let band = |tr: &Trajectory, f: fn(&sandvib_model::Aux) -> f64| {
        spectrum(tr.aux.iter().map(f)).band_rms(1.5, 6.0)
    };
    let slip_ratio = band(&ev, |a| a.slip) / band(&cv, |a| a.slip);
    let body_ratio = band(&ev, |a| a.a_body) / band(&cv, |a| a.a_body);
    assert!(
        slip_ratio >= 5.0,
        "slip-speed band RMS EV/conventional = {slip_ratio}"
    );
    assert!(
        body_ratio >= 2.0,
        "body-acceleration band RMS EV/conventional = {body_ratio}"
    );
    // The EV really is in the non-linear region: its mean slip is well past s_k = F_max / K_t.
    let plant = Plant::new(&common::ev());
    let s_k = common::ev().vehicle.peak_traction * plant.static_load()
        / common::ev().vehicle.traction_slope;
    let mean_slip =
        ev.aux.iter().skip(2000).map(|a| a.slip).sum::<f64>() / (ev.aux.len() - 2000) as f64;
    assert!(mean_slip > 2.0 * s_k, "mean slip {mean_slip} vs s_k {s_k}");
}

#[test]
fn paper_fig15_slip_sinkage_and_body_share_one_frequency() {
    for seed in [1, 2, 3] {
        let surface = sand_surface(seed);
        let ev = constant_wheel_torque(&common::ev(), 2000.0, &surface, 8.0, 5e-4);
        let slip = spectrum(ev.aux.iter().map(|a| a.slip))
            .peak(0.5, 10.0)
            .unwrap();
        let sink = spectrum(ev.x.iter().map(|x| x[idx::Z_T]))
            .peak(0.5, 10.0)
            .unwrap();
        let body = spectrum(ev.aux.iter().map(|a| a.a_body))
            .peak(0.5, 10.0)
            .unwrap();
        for (name, f) in [
            ("slip", slip),
            ("sinkage", sink),
            ("body acceleration", body),
        ] {
            assert!(
                (1.5..=4.0).contains(&f),
                "seed {seed}: {name} peaks at {f} Hz"
            );
        }
        // One Welch bin is 0.24 Hz wide.
        assert!(
            (slip - sink).abs() < 0.25 && (slip - body).abs() < 0.25,
            "seed {seed}: peaks {slip}, {sink}, {body} Hz"
        );
    }
}

#[test]
fn restart_from_a_state_continues_the_run() {
    // A window restarted from the state that a run reached continues it exactly: the property
    // that multiple shooting relies on.
    let p = common::ev();
    let surface = sand_surface(4);
    let plant = Plant::new(&p);
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let torque = Piecewise::new(vec![(0.0, 50.0), (1.0, 220.0), (3.0, 150.0)]).unwrap();
    let x0 = plant.initial_state(80.0, 8.8, 3.0, 50.0, surface.eval(0.0).0);
    let whole = sim.simulate(&torque, x0, 0.0, 1e-3, 4001).unwrap();
    let second = sim
        .simulate(&torque, whole.x[2000], 2.0, 1e-3, 2001)
        .unwrap();
    // Equal up to the rounding of the sample times (t0 + k dt is formed differently).
    let (a, b) = (second.x.last().unwrap(), whole.x.last().unwrap());
    for i in 0..9 {
        assert!(
            (a[i] - b[i]).abs() <= 1e-9 * (1.0 + b[i].abs()),
            "state {i}: {} vs {}",
            a[i],
            b[i]
        );
    }
}

#[test]
fn held_torque_matches_constant_input() {
    // advance_hold over 1 ms periods equals run with a constant input: ZOH is exact there.
    let p = common::ev();
    let surface = sand_surface(5);
    let plant = Plant::new(&p);
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let x0 = plant.initial_state(80.0, 8.8, 3.0, 200.0, surface.eval(0.0).0);
    let run = sim.simulate(&|_t: f64| 200.0, x0, 0.0, 1e-3, 1001).unwrap();
    let mut x = x0;
    for k in 0..1000 {
        sim.advance_hold(&mut x, k as f64 * 1e-3, 1e-3, 200.0)
            .unwrap();
    }
    let last = run.x.last().unwrap();
    for i in 0..9 {
        assert!(
            (x[i] - last[i]).abs() <= 1e-9 * (1.0 + last[i].abs()),
            "state {i}: {} vs {}",
            x[i],
            last[i]
        );
    }
}

#[test]
fn surface_has_its_rms_and_is_deterministic() {
    let spec = SurfaceSpec {
        rms: 0.005,
        wavelength_min: 0.3,
        wavelength_max: 4.0,
        seed: 7,
        length: 500.0,
        // Equal amplitudes: the short-wavelength texture these tests were written for.
        waviness: 1.0,
        ..SurfaceSpec::band(0.0, 1.0, 1.0, 0)
    };
    let a = Surface::new(&spec).unwrap();
    let b = Surface::new(&spec).unwrap();
    let c = Surface::new(&SurfaceSpec { seed: 8, ..spec }).unwrap();
    let xs: Vec<f64> = (0..50_000).map(|i| i as f64 * 0.01).collect();
    let rms = (xs.iter().map(|&x| a.eval(x).0.powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
    assert!((rms - 0.005).abs() < 0.0005, "rms {rms}");
    assert!(xs.iter().all(|&x| a.eval(x) == b.eval(x)));
    assert!(xs.iter().any(|&x| a.eval(x) != c.eval(x)));
    // Periodic with its length, without a jump at the seam.
    assert!((a.eval(499.999).0 - a.eval(-0.001).0).abs() < 1e-12);
    assert!((a.eval(10.0).0 - a.eval(510.0).0).abs() < 1e-12);
}

/// RMS of `s` over `[a, b)` m, every 1 cm.
fn rms_over(s: &Surface, a: f64, b: f64) -> f64 {
    let n = ((b - a) / 0.01) as usize;
    (((0..n)
        .map(|i| s.eval(a + i as f64 * 0.01).0.powi(2))
        .sum::<f64>())
        / n as f64)
        .sqrt()
}

/// A corrugation alone: its amplitude, its wavelength (zero crossings every half of it on
/// average), a slope that matches the height's differences, and still seamless at the
/// surface's length (the phase walk is tied back to its start).
#[test]
fn a_corrugation_has_its_amplitude_and_wavelength_and_repeats() {
    let spec = SurfaceSpec {
        corrugation_amplitude: 0.002,
        length: 400.0,
        ..SurfaceSpec::band(0.0, 0.4, 6.0, 3)
    };
    let s = Surface::new(&spec).unwrap();
    let rms = rms_over(&s, 0.0, 400.0);
    assert!((rms - 0.002 / 2f64.sqrt()).abs() < 2e-5, "rms {rms}");
    let crossings = (0..40_000)
        .filter(|&i| {
            let x = i as f64 * 0.01;
            (s.eval(x).0 > 0.0) != (s.eval(x + 0.01).0 > 0.0)
        })
        .count();
    let spacing = 400.0 / crossings as f64;
    assert!((spacing - 0.3).abs() < 0.01, "half wavelength {spacing} m");
    let (h0, dh) = s.eval(123.4);
    let slope = (s.eval(123.401).0 - s.eval(123.399).0) / 0.002;
    assert!(
        (dh - slope).abs() < 0.02 * dh.abs().max(1e-3),
        "{dh} against {slope} ({h0})"
    );
    assert!((s.eval(399.999).0 - s.eval(-0.001).0).abs() < 1e-6);
    // With a walk its phase wanders: not the fixed-phase sinusoid.
    let fixed = Surface::new(&SurfaceSpec {
        corrugation_phase_diffusion: 0.0,
        ..spec
    })
    .unwrap();
    assert!(
        (0..1000).any(|i| (s.eval(i as f64 * 0.3).0 - fixed.eval(i as f64 * 0.3).0).abs() > 1e-3)
    );
}

/// An RMS that rises along the course: the first 20 m near the start's RMS, beyond the ramp
/// near the end's; the default (no `rms_end`) leaves the band's bits as they were.
#[test]
fn a_ramped_surface_changes_its_rms_along_the_course() {
    let band = SurfaceSpec::band(0.003, 0.4, 6.0, 11);
    let ramped = Surface::new(&SurfaceSpec {
        rms_end: Some(0.007),
        rms_ramp: 180.0,
        ..band
    })
    .unwrap();
    let plain = Surface::new(&band).unwrap();
    let (first, last) = (
        rms_over(&ramped, 0.0, 30.0),
        rms_over(&ramped, 200.0, 600.0),
    );
    let (p_first, p_last) = (rms_over(&plain, 0.0, 30.0), rms_over(&plain, 200.0, 600.0));
    // The same realization scaled: 1.0…1.1 over the first 30 m, 7/3 beyond the ramp.
    assert!(
        first / p_first > 1.0 && first / p_first < 1.2,
        "{first} {p_first}"
    );
    assert!((last / p_last - 7.0 / 3.0).abs() < 1e-9, "{last} {p_last}");
    let bad = Surface::new(&SurfaceSpec {
        rms_end: Some(-0.001),
        ..band
    })
    .unwrap_err()
    .to_string();
    assert!(
        bad.contains("surface.rms_end") && bad.contains("-0.001"),
        "{bad}"
    );
}

/// The tyre envelope: a washboard of 0.6 m under a 0.2 m contact keeps sinc(π/3) = 0.827 of
/// its amplitude (the open-surfaces README: 0.83 at 0.6 m), a band's long waves pass, and
/// without it every bit is as it was.
#[test]
fn the_tyre_envelope_averages_over_the_contact_length() {
    let washboard = SurfaceSpec {
        corrugation_amplitude: 0.002,
        corrugation_phase_diffusion: 0.0,
        length: 400.0,
        ..SurfaceSpec::band(0.0, 0.4, 6.0, 3)
    };
    let bare = Surface::new(&washboard).unwrap();
    let enveloped = Surface::new(&SurfaceSpec {
        envelope_length: 0.2,
        ..washboard
    })
    .unwrap();
    let gain = rms_over(&enveloped, 0.0, 400.0) / rms_over(&bare, 0.0, 400.0);
    let u = std::f64::consts::PI / 3.0;
    assert!((gain - u.sin() / u).abs() < 1e-3, "gain {gain}");
    // A band of 2–20 m loses less than 2 % of its RMS.
    let long = SurfaceSpec::band(0.004, 2.0, 20.0, 5);
    let gain = rms_over(
        &Surface::new(&SurfaceSpec {
            envelope_length: 0.2,
            ..long
        })
        .unwrap(),
        0.0,
        1000.0,
    ) / rms_over(&Surface::new(&long).unwrap(), 0.0, 1000.0);
    assert!(gain > 0.98 && gain <= 1.0, "gain {gain}");
    let bad = Surface::new(&SurfaceSpec {
        envelope_length: -0.1,
        ..long
    })
    .unwrap_err()
    .to_string();
    assert!(bad.contains("surface.envelope_length") && bad.contains("-0.1"));
}

/// Uniformly spaced sinusoids with random amplitudes, as an independent generator draws a
/// long course's spectrum: the expected RMS over realizations, each realization's own
/// (the spread a real band has), and the spectrum's slope: of a band n⁻² over 0.4–40 m, the
/// part beyond 6 m holds the share the PSD gives it.
#[test]
fn uniformly_spaced_random_amplitudes_keep_the_spectrum() {
    let spec = |seed| SurfaceSpec {
        components: 1000,
        spacing: sandvib_model::Spacing::Uniform,
        random_amplitudes: true,
        length: 500.0,
        ..SurfaceSpec::band(0.01, 0.4, 40.0, seed)
    };
    let rms: Vec<f64> = (0..8)
        .map(|seed| rms_over(&Surface::new(&spec(seed)).unwrap(), 0.0, 500.0))
        .collect();
    let mean_square = rms.iter().map(|r| r * r).sum::<f64>() / rms.len() as f64;
    assert!(
        (mean_square.sqrt() - 0.01).abs() < 0.0015,
        "RMS over realizations {rms:?}"
    );
    // With sinusoids apart by several multiples of 2π / length (no two round to one
    // wavenumber), fixed amplitudes give every realization the same RMS over the period,
    // the phases notwithstanding; random ones spread it (about 1/√(2n) of it).
    let spread = |random: bool| {
        let r: Vec<f64> = (0..8)
            .map(|seed| {
                let spec = SurfaceSpec {
                    components: 200,
                    waviness: 0.0,
                    random_amplitudes: random,
                    ..spec(seed)
                };
                rms_over(&Surface::new(&spec).unwrap(), 0.0, 500.0)
            })
            .collect();
        let m = r.iter().sum::<f64>() / r.len() as f64;
        (r.iter().map(|x| (x - m).powi(2)).sum::<f64>() / r.len() as f64).sqrt() / m
    };
    let (random, fixed) = (spread(true), spread(false));
    assert!(
        random > 0.01 && fixed < 0.1 * random,
        "relative spread of the RMS: random {random}, fixed {fixed}"
    );
    // PSD ∝ n⁻² (fixed amplitudes, so that the realization is the spectrum): the variance
    // beyond 6 m over the whole, (1/0.025 − 1/(1/6)) / (1/0.025 − 1/2.5) = 85.9 %. The surface
    // is periodic over its 500 m, so its Fourier coefficients at j / 500 m are exact.
    let fixed = Surface::new(&SurfaceSpec {
        random_amplitudes: false,
        ..spec(1)
    })
    .unwrap();
    let n = 50_000;
    let h: Vec<f64> = (0..n).map(|i| fixed.eval(i as f64 * 0.01).0).collect();
    let total = h.iter().map(|v| v * v).sum::<f64>() / n as f64;
    let long: f64 = (1..=83)
        .map(|j| {
            let k = std::f64::consts::TAU * j as f64 / 500.0;
            let (c, s) = h.iter().enumerate().fold((0.0, 0.0), |(c, s), (i, v)| {
                let (sn, cs) = (k * i as f64 * 0.01).sin_cos();
                (c + v * cs, s + v * sn)
            });
            2.0 * (c * c + s * s) / (n as f64 * n as f64)
        })
        .sum();
    assert!(
        (long / total - 0.859).abs() < 0.03,
        "share beyond 6 m {}",
        long / total
    );
    let bad = Surface::new(&SurfaceSpec {
        components: 0,
        ..spec(1)
    })
    .unwrap_err()
    .to_string();
    assert!(bad.contains("surface.components"), "{bad}");
}
