//! The linear plant `G_p(s)` of SPEC §4: linearization, transfer function, eq (12) factors.
//!
//! The transfer function is computed from the state-space matrices of the longitudinal
//! sub-model (so the shaft damping `c_d` of SPEC §3 is included), not from the paper's
//! closed form; [`closed_form`] is kept to check it against, with the corrected `α_2`.

use crate::error::{ModelError, Result};
use crate::params::Params;
use crate::poly;
use crate::sim::Plant;
use num_complex::Complex64;

/// Where the traction slope of the linearization comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Region {
    /// `K = K_t`.
    Linear,
    /// `K = K_slip`.
    NonLinear,
    /// `K = ∂F_ss/∂s` at the given slip speed (m/s) and the static axle load.
    Operating { slip: f64 },
}

impl Region {
    /// The traction slope `K` of this region, N s/m.
    pub fn slope(&self, p: &Params) -> f64 {
        match *self {
            Region::Linear => p.vehicle.traction_slope,
            Region::NonLinear => p.sand.k_slip,
            Region::Operating { slip } => {
                let plant = Plant::new(p);
                plant.traction(slip, plant.static_load()).1
            }
        }
    }

    pub fn label(&self) -> String {
        match self {
            Region::Linear => "linear".into(),
            Region::NonLinear => "nonlinear".into(),
            Region::Operating { slip } => format!("operating point (slip {slip} m/s)"),
        }
    }
}

/// Number of states of the longitudinal sub-model.
pub const NLON: usize = 5;

/// The longitudinal sub-model `ẋ = A x + B T_m`, `ω_m = C x`, states `ω_m, ω_w, V, θ_d, F`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    pub a: [[f64; NLON]; NLON],
    pub b: [f64; NLON],
    pub c: [f64; NLON],
}

/// Linearizes the longitudinal model (eqs 8–9 with the shaft damper; `F_d` ignored as in the
/// paper) with traction slope `k`.
pub fn state_space(p: &Params, k: f64) -> StateSpace {
    let v = &p.vehicle;
    let (jm, jw2, m, n) = (v.motor_inertia, 2.0 * v.wheel_inertia, v.mass, v.gear_ratio);
    let (kd, cd, r, tau) = (
        v.shaft_stiffness,
        v.shaft_damping,
        v.tire_radius,
        p.sand.tau_kt,
    );
    // Rows: ω̇_m, ω̇_w, V̇, θ̇_d, Ḟ.  T_d = K_d θ_d + c_d (ω_m/N − ω_w).
    let a = [
        [-cd / (n * n * jm), cd / (n * jm), 0.0, -kd / (n * jm), 0.0],
        [cd / (n * jw2), -cd / jw2, 0.0, kd / jw2, -r / jw2],
        [0.0, 0.0, 0.0, 0.0, 1.0 / m],
        [1.0 / n, -1.0, 0.0, 0.0, 0.0],
        [0.0, k * r / tau, -k / tau, 0.0, -1.0 / tau],
    ];
    StateSpace {
        a,
        b: [1.0 / jm, 0.0, 0.0, 0.0, 0.0],
        c: [1.0, 0.0, 0.0, 0.0, 0.0],
    }
}

impl StateSpace {
    /// The same system after a diagonal similarity that makes the row and column norms of A
    /// comparable (Parlett–Reinsch balancing). The transfer function and the eigenvalues are
    /// unchanged; their computation becomes more accurate because the entries of A span
    /// eight orders of magnitude otherwise.
    pub fn balanced(&self) -> StateSpace {
        let scale = balance(&self.a);
        let mut out = self.clone();
        for i in 0..NLON {
            for j in 0..NLON {
                out.a[i][j] *= scale[j] / scale[i];
            }
            out.b[i] /= scale[i];
            out.c[i] *= scale[i];
        }
        out
    }

    /// Eigenvalues of `A` (computed on the balanced matrix).
    pub fn eigenvalues(&self) -> Result<Vec<Complex64>> {
        let bal = self.balanced();
        let a = faer::Mat::<f64>::from_fn(NLON, NLON, |i, j| bal.a[i][j]);
        let ev = a.eigenvalues().map_err(|e| ModelError::Eigen {
            what: "longitudinal state matrix".into(),
            message: format!("{e:?}"),
        })?;
        Ok(ev.into_iter().map(|z| Complex64::new(z.re, z.im)).collect())
    }

    /// The transfer function `C (sI − A)⁻¹ B` as (numerator, denominator), highest power
    /// first, denominator monic of degree 5.
    ///
    /// Faddeev–LeVerrier gives the characteristic polynomial and the adjugate's matrix
    /// coefficients in one recurrence; the numerator follows as `C M_k B`. It runs on the
    /// balanced system, which keeps the recurrence accurate.
    pub fn transfer_function(&self) -> (Vec<f64>, Vec<f64>) {
        let StateSpace { a, b, c } = self.balanced();
        let mut den = vec![1.0];
        let mut num = Vec::with_capacity(NLON);
        let mut mk = [[0.0; NLON]; NLON];
        let mut c_prev = 1.0;
        for k in 1..=NLON {
            // M_k = A M_{k−1} + c_{n−k+1} I
            let mut next = [[0.0; NLON]; NLON];
            for i in 0..NLON {
                for j in 0..NLON {
                    let mut acc = 0.0;
                    for l in 0..NLON {
                        acc += a[i][l] * mk[l][j];
                    }
                    next[i][j] = acc + if i == j { c_prev } else { 0.0 };
                }
            }
            mk = next;
            let cmb: f64 = (0..NLON)
                .map(|i| c[i] * (0..NLON).map(|j| mk[i][j] * b[j]).sum::<f64>())
                .sum();
            num.push(cmb);
            let mut tr = 0.0;
            for i in 0..NLON {
                for l in 0..NLON {
                    tr += a[i][l] * mk[l][i];
                }
            }
            c_prev = -tr / k as f64;
            den.push(c_prev);
        }
        (num, den)
    }
}

/// Diagonal scaling that makes row and column norms of A comparable (Parlett–Reinsch).
fn balance(a: &[[f64; NLON]; NLON]) -> [f64; NLON] {
    let mut d = [1.0; NLON];
    for _ in 0..20 {
        let mut converged = true;
        for i in 0..NLON {
            let (mut row, mut col) = (0.0, 0.0);
            for j in 0..NLON {
                if i != j {
                    col += (a[j][i] * d[i] / d[j]).abs();
                    row += (a[i][j] * d[j] / d[i]).abs();
                }
            }
            if row == 0.0 || col == 0.0 {
                continue;
            }
            let f = (row / col).sqrt();
            if !(0.95..=1.05).contains(&f) {
                converged = false;
                d[i] *= f;
            }
        }
        if converged {
            break;
        }
    }
    d
}

/// `G_p(s) = (1/s) β(s)/α(s)` with α, β of degree 4 (eq 11), highest power first.
#[derive(Debug, Clone, PartialEq)]
pub struct Gp {
    pub alpha: [f64; 5],
    pub beta: [f64; 5],
    /// Traction slope used, N s/m.
    pub slope: f64,
}

/// One second-order factor `s² + 2ζω s + ω²`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Mode {
    /// Natural frequency, rad/s.
    pub omega: f64,
    pub zeta: f64,
}

impl Mode {
    pub fn freq_hz(&self) -> f64 {
        self.omega / std::f64::consts::TAU
    }

    /// The factor's coefficients `[1, 2ζω, ω²]`.
    pub fn poly(&self) -> [f64; 3] {
        [1.0, 2.0 * self.zeta * self.omega, self.omega * self.omega]
    }
}

/// Eq (12): `G_p = (M_p/s) · Π zeros / Π poles`, factors in ascending frequency.
#[derive(Debug, Clone, PartialEq)]
pub struct Factored {
    pub m_p: f64,
    pub poles: [Mode; 2],
    pub zeros: [Mode; 2],
}

impl Factored {
    /// `M_p1 = M_p ω_z2² / ω_p2²` (eq 13).
    pub fn m_p1(&self) -> f64 {
        self.m_p * self.zeros[1].omega.powi(2) / self.poles[1].omega.powi(2)
    }
}

impl Gp {
    /// `G_p` of the full parameter set in `region`, from the state-space matrices.
    pub fn new(p: &Params, region: Region) -> Result<Gp> {
        let slope = region.slope(p);
        Self::from_state_space(&state_space(p, slope), p, slope)
    }

    fn from_state_space(ss: &StateSpace, p: &Params, slope: f64) -> Result<Gp> {
        let (num, den) = ss.transfer_function();
        // den = s · ᾱ(s): the rigid-body integrator of eq (11) shows as den's constant term 0.
        let scale = den.iter().map(|c| c.abs()).fold(0.0, f64::max);
        if den[5].abs() > 1e-9 * scale {
            return Err(ModelError::Degenerate {
                what: "G_p".into(),
                reason: format!(
                    "the state matrix has no integrator (constant term {:e})",
                    den[5]
                ),
            });
        }
        // Normalize to the paper's α_4 = 2 J_m J_w M τ_kt so the coefficients compare with eq (11).
        let v = &p.vehicle;
        let a4 = 2.0 * v.motor_inertia * v.wheel_inertia * v.mass * p.sand.tau_kt;
        let mut alpha = [0.0; 5];
        let mut beta = [0.0; 5];
        for i in 0..5 {
            alpha[i] = den[i] * a4;
            beta[i] = num[i] * a4;
        }
        Ok(Gp { alpha, beta, slope })
    }

    /// `M_p = β_4 / α_4`.
    pub fn m_p(&self) -> f64 {
        self.beta[0] / self.alpha[0]
    }

    /// All poles of `G_p`, the integrator included.
    pub fn poles(&self) -> Result<Vec<Complex64>> {
        let mut p = poly::roots(&self.alpha, "alpha(s)")?;
        p.push(Complex64::new(0.0, 0.0));
        Ok(p)
    }

    /// The factors of eq (12).
    pub fn factor(&self) -> Result<Factored> {
        let poles = pair(&poly::roots(&self.alpha, "alpha(s)")?, "poles of G_p")?;
        let zeros = pair(&poly::roots(&self.beta, "beta(s)")?, "zeros of G_p")?;
        Ok(Factored {
            m_p: self.m_p(),
            poles,
            zeros,
        })
    }

    /// `G_p(jω)` at each frequency in Hz.
    pub fn response(&self, freqs_hz: &[f64]) -> Vec<Complex64> {
        freqs_hz
            .iter()
            .map(|&f| {
                let s = Complex64::new(0.0, std::f64::consts::TAU * f);
                poly::eval(&self.beta, s) / (s * poly::eval(&self.alpha, s))
            })
            .collect()
    }
}

/// Groups four roots into two second-order factors, ascending in ω. Complex roots pair with
/// their conjugate; real roots pair among themselves by magnitude, `ω = √(r_a r_b)`,
/// `ζ = (r_a + r_b)/(2ω)` (SPEC §4).
fn pair(roots: &[Complex64], what: &str) -> Result<[Mode; 2]> {
    let degenerate = |reason: String| ModelError::Degenerate {
        what: what.to_string(),
        reason,
    };
    if roots.len() != 4 {
        return Err(degenerate(format!(
            "expected 4 roots, found {}",
            roots.len()
        )));
    }
    let scale = roots
        .iter()
        .map(|r| r.norm())
        .fold(0.0, f64::max)
        .max(1e-300);
    let (mut complex, mut real): (Vec<Complex64>, Vec<Complex64>) =
        roots.iter().partition(|r| r.im.abs() > 1e-10 * scale);
    complex.retain(|r| r.im > 0.0);
    real.sort_by(|a, b| a.re.abs().total_cmp(&b.re.abs()));
    let mut modes = Vec::with_capacity(2);
    for r in &complex {
        modes.push(Mode {
            omega: r.norm(),
            zeta: -r.re / r.norm(),
        });
    }
    for pair in real.chunks(2) {
        if pair.len() != 2 {
            return Err(degenerate(format!("unpaired real root {}", pair[0])));
        }
        // (s − r_a)(s − r_b) = s² − (r_a + r_b) s + r_a r_b.
        let prod = pair[0].re * pair[1].re;
        if prod <= 0.0 {
            return Err(degenerate(format!(
                "real roots {} and {} have no second-order factor with real ω",
                pair[0].re, pair[1].re
            )));
        }
        let omega = prod.sqrt();
        modes.push(Mode {
            omega,
            zeta: -(pair[0].re + pair[1].re) / (2.0 * omega),
        });
    }
    if modes.len() != 2 {
        return Err(degenerate(format!("roots {roots:?} do not form two pairs")));
    }
    modes.sort_by(|a, b| a.omega.total_cmp(&b.omega));
    Ok([modes[0], modes[1]])
}

/// Which `α_2` the closed form of eq (11) uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alpha2 {
    /// SPEC §4's erratum: `α_2 = K J_m (2J_w + r²M) + K_d M τ_kt (J_m + 2J_w/N²)`.
    Corrected,
    /// As printed in the paper: `α_2 = K J_m (2J_w + r²M)`.
    Printed,
}

/// The closed form of eq (11) for `c_d = 0` with traction slope `k`.
pub fn closed_form(p: &Params, k: f64, alpha2: Alpha2) -> Gp {
    let v = &p.vehicle;
    let (jm, jw, m, n, kd, r, tau) = (
        v.motor_inertia,
        v.wheel_inertia,
        v.mass,
        v.gear_ratio,
        v.shaft_stiffness,
        v.tire_radius,
        p.sand.tau_kt,
    );
    let mut a2 = k * jm * (2.0 * jw + r * r * m);
    if alpha2 == Alpha2::Corrected {
        a2 += kd * m * tau * (jm + 2.0 * jw / (n * n));
    }
    Gp {
        alpha: [
            2.0 * jm * jw * m * tau,
            2.0 * jm * jw * m,
            a2,
            kd * m * (jm + 2.0 * jw / (n * n)),
            kd * k * (jm + 2.0 * jw / (n * n) + r * r * m / (n * n)),
        ],
        beta: [
            2.0 * jw * m * tau,
            2.0 * jw * m,
            k * (2.0 * jw + r * r * m) + kd * m * tau,
            kd * m,
            kd * k,
        ],
        slope: k,
    }
}
