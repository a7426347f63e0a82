//! The vibration controller: SPEC §9 reference coefficients, the synthesis checks, the
//! paper's Fig. 13 effect in closed loop.

mod common;

use sandvib_model::control::{Controller, Design, closed_loop};
use sandvib_model::signal::welch;
use sandvib_model::sim::Grid;
use sandvib_model::{Gp, Plant, Region, Simulator, Surface, SurfaceSpec, Trajectory};

fn design(p: &sandvib_model::Params, region: Region) -> Design {
    let f = Gp::new(p, region).unwrap().factor().unwrap();
    Design::new(&f, 1.0, 1e-3).unwrap()
}

/// Checks a digital biquad's coefficients against SPEC §9 (seven significant digits).
fn check_coefficients(
    name: &str,
    got: &sandvib_model::control::BiquadF32,
    b: [f64; 3],
    a: [f64; 2],
) {
    let close = |g: f32, w: f64| (f64::from(g) - w).abs() <= 1e-6 * w.abs().max(1e-2);
    for i in 0..3 {
        assert!(
            close(got.b[i], b[i]),
            "{name} b{i}: {} vs {}",
            got.b[i],
            b[i]
        );
    }
    for i in 0..2 {
        assert!(
            close(got.a[i], a[i]),
            "{name} a{}: {} vs {}",
            i + 1,
            got.a[i],
            a[i]
        );
    }
}

#[test]
fn coefficients_match_spec_reference() {
    let d = design(&common::spec_reference(50.0), Region::NonLinear);
    assert!((d.gp1.pole.omega - 17.874389).abs() < 1e-5);
    assert!((d.gp1.m_p1 - 13.6153).abs() < 1e-3);
    check_coefficients(
        "feedforward",
        &d.feedforward.1,
        [9.882685e-1, -1.964567, 9.766123e-1],
        [-1.964567, 9.648808e-1],
    );
    check_coefficients(
        "band_pass",
        &d.band_pass.1,
        [1.755959e-2, 0.0, -1.755959e-2],
        [-1.964567, 9.648808e-1],
    );
}

/// Checks one design: stable, within 1 % of the continuous response up to fs/4, perfect zeroing.
fn check_design(region: Region, ts: f64) {
    let f = Gp::new(&common::ev(), region).unwrap().factor().unwrap();
    let d = Design::new(&f, 1.0, ts).unwrap();
    let c = d
        .check()
        .unwrap_or_else(|e| panic!("{region:?} at {ts} s: {e}"));
    assert!(c.zeroing < 1e-3, "{region:?}: zeroing {}", c.zeroing);
    assert!(c.pole_radius.iter().all(|r| *r < 1.0));
    assert!(
        c.response_error.iter().all(|e| *e <= 0.01),
        "{region:?}: {:?}",
        c.response_error
    );
}

#[test]
fn checks_pass_for_the_shipped_ev_in_both_regions() {
    check_design(Region::NonLinear, 1e-3);
    // In the linear region ω_p1 is the 8 Hz shaft mode. At 1 ms Tustin's frequency warping
    // moves the skirts of its filters by 1.3–1.4 % of their peak gain at fs/4, and the check
    // refuses that design; at 0.5 ms the same filters pass.
    let f = Gp::new(&common::ev(), Region::Linear)
        .unwrap()
        .factor()
        .unwrap();
    let msg = Design::new(&f, 1.0, 1e-3)
        .unwrap()
        .check()
        .unwrap_err()
        .to_string();
    assert!(msg.contains("discrete vs continuous"), "{msg}");
    check_design(Region::Linear, 5e-4);
}

#[test]
fn a_failed_check_names_the_filter() {
    // k = 0.5 is a valid design but not perfect zeroing; an absurd period makes the
    // discrete response depart from the continuous one.
    let f = Gp::new(&common::ev(), Region::NonLinear)
        .unwrap()
        .factor()
        .unwrap();
    let d = Design::new(&f, 1.0, 0.01).unwrap();
    let msg = d.check().unwrap_err().to_string();
    assert!(msg.contains("filter `") && msg.contains("check"), "{msg}");
    let mut bad = Design::new(&f, 1.0, 1e-3).unwrap();
    bad.band_pass.1.a[1] = 1.01;
    let msg = bad.check().unwrap_err().to_string();
    assert!(
        msg.contains("band_pass") && msg.contains("stability"),
        "{msg}"
    );
}

#[test]
fn degenerate_plants_are_refused() {
    let mut f = Gp::new(&common::ev(), Region::NonLinear)
        .unwrap()
        .factor()
        .unwrap();
    f.poles[1] = f.poles[0];
    let msg = Design::new(&f, 1.0, 1e-3).unwrap_err().to_string();
    assert!(msg.contains("not separated"), "{msg}");
    let mut f = Gp::new(&common::ev(), Region::NonLinear)
        .unwrap()
        .factor()
        .unwrap();
    f.poles[0].zeta = -0.1;
    assert!(Design::new(&f, 1.0, 1e-3).is_err());
}

/// The Fig. 13 run: 2000 Nm at the wheels from 3 m/s on the 5 mm surface, 8 s, 1 kHz.
fn fig13(on: bool) -> Trajectory {
    let p = common::ev();
    let plant = Plant::new(&p);
    let surface = Surface::new(&SurfaceSpec {
        rms: 0.005,
        wavelength_min: 0.2,
        wavelength_max: 1.0,
        seed: 1,
        length: 1000.0,
        // Equal amplitudes: the short-wavelength texture these tests were written for.
        waviness: 1.0,
        ..SurfaceSpec::band(0.0, 1.0, 1.0, 0)
    })
    .unwrap();
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let req = 2000.0 / p.vehicle.gear_ratio;
    let x0 = plant.rolling_state(3.0, req, surface.eval(0.0).0);
    let d = design(&p, Region::NonLinear);
    let mut ctl = Controller::new(d.coefficients(), req, x0[0]);
    let (tr, _) = closed_loop(
        &sim,
        &|_t: f64| req,
        on.then_some(&mut ctl),
        x0,
        Grid {
            t0: 0.0,
            dt: 1e-3,
            n: 8001,
        },
    )
    .unwrap();
    tr
}

#[test]
fn paper_fig13_controller_suppresses_the_vibration() {
    let (off, on) = (fig13(false), fig13(true));
    let d = design(&common::ev(), Region::NonLinear);
    let f_p1 = d.gp1.pole.freq_hz();
    let band = |tr: &Trajectory, f: fn(&sandvib_model::Aux) -> f64| {
        let x: Vec<f64> = tr.aux.iter().skip(2000).map(f).collect();
        welch(&x, 1000.0, 4096).band_rms(f_p1 / 2f64.sqrt(), f_p1 * 2f64.sqrt())
    };
    let db = |a: f64, b: f64| 20.0 * (a / b).log10();
    let body = db(band(&off, |a| a.a_body), band(&on, |a| a.a_body));
    let slip = db(band(&off, |a| a.slip), band(&on, |a| a.slip));
    let v_off = off.x.last().unwrap()[2];
    let v_on = on.x.last().unwrap()[2];
    assert!(body >= 6.0, "body-acceleration reduction {body:.2} dB");
    assert!(slip >= 12.0, "slip-speed reduction {slip:.2} dB");
    assert!(v_on > 0.95 * v_off, "final speed {v_on} on vs {v_off} off");
}
