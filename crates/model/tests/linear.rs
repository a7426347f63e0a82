//! The linear plant G_p(s): state-space transfer function, the eq (11) closed form with the
//! SPEC §4 erratum, the eq (12) factors and the paper's Fig. 9 resonances.

mod common;

use sandvib_model::linear::{Alpha2, closed_form, state_space};
use sandvib_model::{Gp, Params, Region};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// Checks that the poles of G_p (roots of α found through its companion matrix, plus the
/// integrator) equal the eigenvalues of the state matrix.
fn check_poles_are_eigenvalues(p: &Params, region: Region) {
    let gp = Gp::new(p, region).unwrap();
    let mut poles = gp.poles().unwrap();
    let mut eig = state_space(p, gp.slope).eigenvalues().unwrap();
    let key = |z: &num_complex::Complex64| (z.norm(), z.im);
    poles.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap());
    eig.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap());
    let scale = eig.iter().map(|z| z.norm()).fold(0.0, f64::max);
    for (p, e) in poles.iter().zip(&eig) {
        // The integrator is exactly 0 in G_p; compare it against the matrix scale.
        let err = (p - e).norm() / e.norm().max(1e-6 * scale);
        assert!(
            err < 1e-9,
            "{region:?}: pole {p} vs eigenvalue {e}: rel err {err:e}"
        );
    }
}

#[test]
fn poles_equal_state_matrix_eigenvalues() {
    for c_d in [0.0, 50.0] {
        for region in [
            Region::Linear,
            Region::NonLinear,
            Region::Operating { slip: 0.3 },
        ] {
            check_poles_are_eigenvalues(&common::spec_reference(c_d), region);
        }
    }
    for region in [Region::Linear, Region::NonLinear] {
        check_poles_are_eigenvalues(&common::conventional(), region);
    }
}

/// Checks the state-space coefficients against SPEC §9's table and the corrected closed form.
fn check_closed_form(region: Region, alpha: [f64; 5], beta: [f64; 5]) {
    let p = common::spec_reference(0.0);
    let gp = Gp::new(&p, region).unwrap();
    let cf = closed_form(&p, gp.slope, Alpha2::Corrected);
    for i in 0..5 {
        assert!(
            rel(gp.alpha[i], cf.alpha[i]) < 1e-9,
            "{region:?} alpha[{i}]: {} vs {}",
            gp.alpha[i],
            cf.alpha[i]
        );
        assert!(
            rel(gp.beta[i], cf.beta[i]) < 1e-9,
            "{region:?} beta[{i}]: {} vs {}",
            gp.beta[i],
            cf.beta[i]
        );
        // SPEC §9 prints seven significant digits.
        assert!(
            rel(gp.alpha[i], alpha[i]) < 1e-6,
            "{region:?} alpha[{i}] = {} vs SPEC {}",
            gp.alpha[i],
            alpha[i]
        );
        assert!(
            rel(gp.beta[i], beta[i]) < 1e-6,
            "{region:?} beta[{i}] = {} vs SPEC {}",
            gp.beta[i],
            beta[i]
        );
    }
}

#[test]
fn state_space_equals_corrected_closed_form() {
    check_closed_form(
        Region::Linear,
        [1.785600e1, 2.232000e2, 5.103811e5, 2.350505e6, 1.269611e9],
        [3.571200e2, 4.464000e3, 8.827615e6, 2.976000e7, 4.800000e8],
    );
    check_closed_form(
        Region::NonLinear,
        [1.785600e1, 2.232000e2, 2.041574e5, 2.350505e6, 6.348055e7],
        [3.571200e2, 4.464000e3, 2.703141e6, 2.976000e7, 2.400000e7],
    );
}

#[test]
fn printed_alpha2_gives_other_poles() {
    // The erratum of SPEC §4 is pinned: the paper's printed α_2 does not describe eq (8)–(9).
    let p = common::spec_reference(0.0);
    for region in [Region::Linear, Region::NonLinear] {
        let k = region.slope(&p);
        let good = closed_form(&p, k, Alpha2::Corrected).factor().unwrap();
        let printed = closed_form(&p, k, Alpha2::Printed);
        let moved = match printed.factor() {
            // A factorization exists: its low pole must differ clearly from the true one.
            Ok(f) => {
                rel(f.poles[0].omega, good.poles[0].omega) > 0.05
                    || (f.poles[0].zeta - good.poles[0].zeta).abs() > 0.05
            }
            // Or the printed form has no valid factorization at all (unstable, real roots).
            Err(_) => true,
        };
        assert!(moved, "{region:?}: printed α_2 gave the same poles");
        let printed_roots = sandvib_model::poly::roots(&printed.alpha, "printed").unwrap();
        let true_roots = sandvib_model::poly::roots(&good_alpha(&p, k), "true").unwrap();
        let nearest = printed_roots
            .iter()
            .map(|r| {
                true_roots
                    .iter()
                    .map(|t| (r - t).norm() / t.norm())
                    .fold(f64::MAX, f64::min)
            })
            .fold(0.0, f64::max);
        assert!(
            nearest > 0.01,
            "{region:?}: printed roots within {nearest} of the true ones"
        );
    }
}

fn good_alpha(p: &Params, k: f64) -> [f64; 5] {
    closed_form(p, k, Alpha2::Corrected).alpha
}

/// Checks the (Hz, ζ) factors of eq (12) against SPEC §9 (c_d = 50, M_p = 20).
fn check_modes(region: Region, poles: [(f64, f64); 2], zeros: [(f64, f64); 2]) {
    let f = Gp::new(&common::spec_reference(50.0), region)
        .unwrap()
        .factor()
        .unwrap();
    assert!(rel(f.m_p, 20.0) < 1e-9, "M_p = {}", f.m_p);
    for (got, want) in f.poles.iter().zip(poles).chain(f.zeros.iter().zip(zeros)) {
        // SPEC §9 prints four decimals: agree within half a unit of the last one.
        assert!(
            (got.freq_hz() - want.0).abs() <= 5.01e-5,
            "{region:?}: {} Hz vs {} Hz",
            got.freq_hz(),
            want.0
        );
        assert!(
            (got.zeta - want.1).abs() <= 5.01e-5,
            "{region:?}: ζ {} vs {}",
            got.zeta,
            want.1
        );
    }
}

#[test]
fn factors_match_spec_reference() {
    check_modes(
        Region::Linear,
        [(8.3394, 0.0945), (25.6123, 0.1103)],
        [(1.1712, 0.2352), (25.0747, 0.0948)],
    );
    check_modes(
        Region::NonLinear,
        [(2.8448, 0.3319), (16.7887, 0.1590)],
        [(0.4740, 1.8470), (13.8521, 0.1283)],
    );
    let f = Gp::new(&common::spec_reference(50.0), Region::NonLinear)
        .unwrap()
        .factor()
        .unwrap();
    assert!(rel(f.poles[0].omega, 17.874389) < 1e-6);
    assert!(rel(f.zeros[0].omega, 2.978541) < 1e-6);
    assert!(rel(f.poles[1].omega, 105.486540) < 1e-6);
    assert!(rel(f.m_p1(), 13.6153) < 1e-4, "M_p1 = {}", f.m_p1());
}

/// The frequency of the highest local maximum of the Bode magnitude |G_p(jω)| over 0.5–50 Hz,
/// as one reads the resonance off the paper's Fig. 9.
fn dominant_resonance_hz(p: &Params, region: Region) -> f64 {
    let gp = Gp::new(p, region).unwrap();
    let freqs: Vec<f64> = (0..5000)
        .map(|i| 0.5 * (100.0f64).powf(i as f64 / 4999.0))
        .collect();
    let mag: Vec<f64> = gp.response(&freqs).iter().map(|g| g.norm()).collect();
    let (i, _) = (1..mag.len() - 1)
        .filter(|&i| mag[i] > mag[i - 1] && mag[i] > mag[i + 1])
        .map(|i| (i, mag[i]))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .expect("no resonance peak");
    freqs[i]
}

#[test]
fn paper_fig9_resonances() {
    let ev = common::ev();
    let lin = dominant_resonance_hz(&ev, Region::Linear);
    let nl = dominant_resonance_hz(&ev, Region::NonLinear);
    assert!(
        (8.0..=12.0).contains(&lin),
        "linear-region resonance at {lin} Hz"
    );
    assert!(
        (2.0..=4.0).contains(&nl),
        "non-linear-region resonance at {nl} Hz"
    );
}

#[test]
fn frequency_response_matches_factored_form() {
    let gp = Gp::new(&common::ev(), Region::NonLinear).unwrap();
    let f = gp.factor().unwrap();
    for hz in [0.3, 1.0, 2.8, 10.0, 40.0] {
        let s = num_complex::Complex64::new(0.0, std::f64::consts::TAU * hz);
        let q = |m: &sandvib_model::Mode| s * s + 2.0 * m.zeta * m.omega * s + m.omega * m.omega;
        let want = f.m_p / s * q(&f.zeros[0]) * q(&f.zeros[1]) / (q(&f.poles[0]) * q(&f.poles[1]));
        let got = gp.response(&[hz])[0];
        assert!(
            (got - want).norm() / want.norm() < 1e-9,
            "{hz} Hz: {got} vs {want}"
        );
    }
}
