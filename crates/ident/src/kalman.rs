//! The covariance arithmetic of the prediction-error filter ([`crate::pem`]): the time
//! step `P ← Φ P Φᵀ + Q_d` and the scalar Joseph-form measurement update, on fixed-size
//! arrays, compiled for the widest vector instructions the CPU has.
//!
//! Why a module of its own: these two functions are most of the fit's time (the covariance
//! step alone was 60 % of a filter pass under perf), and they are written so that every
//! inner loop runs along a row (`c[i][..] += a · b[k][..]`), which the compiler turns into
//! vector instructions. A release build targets the x86-64 baseline (SSE2, two lanes); the
//! filter pass that inlines these functions runs through [`pulp::Arch::dispatch`]
//! ([`crate::pem`]), which detects AVX2 once and runs the same loops compiled for four
//! lanes, with no `unsafe` of ours and no `target-cpu` flag that would make the binary
//! crash on an older CPU.
//!
//! The results are bit-identical to the plain scalar loops they replace and across CPUs:
//! every element is still summed in the same order (the vector lanes are different
//! elements, never parts of one sum), Rust does not contract `a * b + c` into a fused
//! multiply-add, and the symmetric results are computed in full and then mirrored from the
//! lower triangle, as the scalar version computed the lower triangle only.

/// Filter states: the eight model states without the distance, then the surface chain
/// (see [`crate::pem`]).
pub const NX: usize = 14;

pub type Vx = [f64; NX];
pub type Mx = [[f64; NX]; NX];

/// `c = a b`, skipping the zeros of `a` (the sparse `AΔ` on the left). Two rows of `c` at a
/// time, held in registers, so that each row of `b` is loaded once for both; every element
/// is still summed over `k` in order (adding a skipped `0 · b` would change no bit: a sum
/// that starts at +0 is never −0).
#[inline(always)]
fn matmul(a: &Mx, b: &Mx) -> Mx {
    let mut c = [[0.0; NX]; NX];
    for i in (0..NX).step_by(2) {
        let (mut c0, mut c1) = ([0.0; NX], [0.0; NX]);
        for k in 0..NX {
            let (x0, x1) = (a[i][k], a[i + 1][k]);
            if x0 != 0.0 || x1 != 0.0 {
                for j in 0..NX {
                    c0[j] += x0 * b[k][j];
                    c1[j] += x1 * b[k][j];
                }
            }
        }
        c[i] = c0;
        c[i + 1] = c1;
    }
    c
}

/// Copies the lower triangle onto the upper.
#[inline(always)]
fn mirror_lower(m: &mut Mx) {
    for i in 0..NX {
        for j in 0..i {
            m[j][i] = m[i][j];
        }
    }
}

/// `P ← Φ P Φᵀ + Q_d` over `dt` with `A` the Jacobian at the interval's start and `q` the
/// diagonal of the continuous process-noise intensity.
///
/// `Φ = I + AΔ(I + AΔ/2 + (AΔ)²/6)`, the third-order Taylor series of `exp(AΔ)` in Horner
/// form (two products with the sparse `AΔ` on the left instead of a dense cube), and `Q_d`
/// summed over the few states that carry process noise (the motor and the surface's
/// driving state): together a third less work per interval than the plain series.
#[inline(always)]
pub fn propagate(p: &mut Mx, a: &Mx, q: &Vx, dt: f64) {
    let mut ad = *a;
    for row in &mut ad {
        for v in row.iter_mut() {
            *v *= dt;
        }
    }
    let ad2 = matmul(&ad, &ad);
    let mut inner = [[0.0; NX]; NX];
    for i in 0..NX {
        for j in 0..NX {
            inner[i][j] = ad[i][j] / 2.0 + ad2[i][j] / 6.0;
        }
        inner[i][i] += 1.0;
    }
    let mut phi = matmul(&ad, &inner);
    for (i, row) in phi.iter_mut().enumerate() {
        row[i] += 1.0;
    }
    let pp = matmul(&phi, p);
    // (ΦP)Φᵀ along rows of Φᵀ: element (i, j) is Σ_k (ΦP)_ik Φ_jk summed over k in order.
    let mut phit = [[0.0; NX]; NX];
    for i in 0..NX {
        for j in 0..NX {
            phit[j][i] = phi[i][j];
        }
    }
    // The upper triangle is overwritten from the lower below, with Q_d added.
    let mut out = matmul(&pp, &phit);
    // Q_d = QΔ + (AQ + QAᵀ)Δ²/2 + AQAᵀΔ³/3 for diagonal Q.
    let mut aqa = [[0.0; NX]; NX];
    for k in (0..NX).filter(|&k| q[k] != 0.0) {
        for i in 0..NX {
            let w = ad[i][k] * q[k];
            if w != 0.0 {
                for j in 0..=i {
                    aqa[i][j] += w * ad[j][k];
                }
            }
        }
    }
    for i in 0..NX {
        for j in 0..=i {
            let mut v = aqa[i][j] * dt / 3.0;
            if i == j {
                v += q[i] * dt;
            }
            v += 0.5 * dt * (ad[i][j] * q[j] + q[i] * ad[j][i]);
            let x = out[i][j] + v;
            out[i][j] = x;
            out[j][i] = x;
        }
    }
    *p = out;
}

/// Scalar measurement update with the Joseph form, written in O(n²):
/// `P' = (I − K H) P (I − K H)ᵀ + K R Kᵀ = P − K uᵀ − u Kᵀ + S K Kᵀ` with `u = P Hᵀ`,
/// `S = H u + R`, `K = u / S`, and the state moved by `K e`. Returns `S`.
#[inline(always)]
pub fn update(s: &mut Vx, p: &mut Mx, hrow: &Vx, e: f64, r: f64) -> f64 {
    // u = P hᵀ along rows: P is exactly symmetric, so row j of P is its column j and every
    // u_i is summed over j in order. A speed channel's row is one-hot.
    let mut u = [0.0; NX];
    for j in 0..NX {
        let h = hrow[j];
        if h != 0.0 {
            for i in 0..NX {
                u[i] += p[j][i] * h;
            }
        }
    }
    let hu: f64 = (0..NX).map(|i| hrow[i] * u[i]).sum();
    let sv = hu.max(0.0) + r;
    let mut k = [0.0; NX];
    for i in 0..NX {
        k[i] = u[i] / sv;
        s[i] += k[i] * e;
    }
    for i in 0..NX {
        let (ki, ui, ski) = (k[i], u[i], sv * k[i]);
        for j in 0..NX {
            p[i][j] = p[i][j] - ki * u[j] - ui * k[j] + ski * k[j];
        }
    }
    mirror_lower(p);
    sv
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic, symmetric positive definite covariance and a sparse Jacobian with
    /// the filter's sizes of numbers.
    fn case() -> (Mx, Mx, Vx) {
        let mut x = 0.37_f64;
        let mut next = || {
            x = (x * 3.9 * (1.0 - x)).clamp(1e-3, 1.0 - 1e-3);
            x - 0.5
        };
        let mut l = [[0.0; NX]; NX];
        for i in 0..NX {
            for j in 0..=i {
                l[i][j] = next();
            }
            l[i][i] += 2.0;
        }
        let mut p = [[0.0; NX]; NX];
        for i in 0..NX {
            for j in 0..NX {
                p[i][j] = (0..NX).map(|k| l[i][k] * l[j][k]).sum();
            }
        }
        let mut a = [[0.0; NX]; NX];
        for i in 0..NX {
            for j in 0..NX {
                let v = next();
                if v.abs() < 0.2 {
                    a[i][j] = 300.0 * v;
                }
            }
        }
        let mut q = [0.0; NX];
        q[0] = 2.5;
        q[8] = 1e-4;
        (p, a, q)
    }

    /// The step against the textbook formula in plain loops (Φ as the full series
    /// `I + AΔ + (AΔ)²/2 + (AΔ)³/6`, `ΦPΦᵀ` as a triple sum), and symmetric exactly.
    #[test]
    fn propagation_matches_the_plain_formula() {
        let (p0, a, q) = case();
        let dt = 1e-3;
        let mut p = p0;
        propagate(&mut p, &a, &q, dt);
        let ad: Vec<Vec<f64>> = a
            .iter()
            .map(|r| r.iter().map(|v| v * dt).collect())
            .collect();
        let mul = |x: &Vec<Vec<f64>>, y: &Vec<Vec<f64>>| -> Vec<Vec<f64>> {
            (0..NX)
                .map(|i| {
                    (0..NX)
                        .map(|j| (0..NX).map(|k| x[i][k] * y[k][j]).sum())
                        .collect()
                })
                .collect()
        };
        let ad2 = mul(&ad, &ad);
        let ad3 = mul(&ad2, &ad);
        let phi: Vec<Vec<f64>> = (0..NX)
            .map(|i| {
                (0..NX)
                    .map(|j| {
                        f64::from(u8::from(i == j)) + ad[i][j] + ad2[i][j] / 2.0 + ad3[i][j] / 6.0
                    })
                    .collect()
            })
            .collect();
        let pv: Vec<Vec<f64>> = p0.iter().map(|r| r.to_vec()).collect();
        let phit: Vec<Vec<f64>> = (0..NX)
            .map(|i| (0..NX).map(|j| phi[j][i]).collect())
            .collect();
        let fpf = mul(&mul(&phi, &pv), &phit);
        for i in 0..NX {
            for j in 0..NX {
                let qd = f64::from(u8::from(i == j)) * q[i] * dt
                    + 0.5 * dt * (ad[i][j] * q[j] + q[i] * ad[j][i])
                    + (0..NX).map(|k| ad[i][k] * q[k] * ad[j][k]).sum::<f64>() * dt / 3.0;
                let want = fpf[i][j] + qd;
                assert!(
                    (p[i][j] - want).abs() <= 1e-12 * (1.0 + want.abs()),
                    "P[{i}][{j}] = {} against {want}",
                    p[i][j]
                );
                assert_eq!(
                    p[i][j].to_bits(),
                    p[j][i].to_bits(),
                    "P[{i}][{j}] not symmetric"
                );
            }
        }
    }

    /// The O(n²) Joseph form against `(I − KH) P (I − KH)ᵀ + K R Kᵀ` in plain loops.
    #[test]
    fn update_matches_the_joseph_form() {
        let (p0, _, _) = case();
        let mut h = [0.0; NX];
        h[2] = 1.0;
        h[5] = -0.3;
        h[11] = 40.0;
        let (e, r) = (0.7, 0.05);
        let (mut s, mut p) = ([1.0; NX], p0);
        let sv = update(&mut s, &mut p, &h, e, r);
        let u: Vec<f64> = (0..NX)
            .map(|i| (0..NX).map(|j| p0[i][j] * h[j]).sum())
            .collect();
        let want_s = (0..NX).map(|i| h[i] * u[i]).sum::<f64>() + r;
        assert!((sv - want_s).abs() <= 1e-12 * want_s);
        let k: Vec<f64> = u.iter().map(|v| v / want_s).collect();
        let ikh: Vec<Vec<f64>> = (0..NX)
            .map(|i| {
                (0..NX)
                    .map(|j| f64::from(u8::from(i == j)) - k[i] * h[j])
                    .collect()
            })
            .collect();
        for i in 0..NX {
            assert!((s[i] - (1.0 + k[i] * e)).abs() < 1e-12);
            for j in 0..NX {
                let m: f64 = (0..NX)
                    .map(|a| {
                        (0..NX)
                            .map(|b| ikh[i][a] * p0[a][b] * ikh[j][b])
                            .sum::<f64>()
                    })
                    .sum();
                let want = m + k[i] * r * k[j];
                assert!(
                    (p[i][j] - want).abs() <= 1e-10 * (1.0 + want.abs()),
                    "P[{i}][{j}] = {} against {want}",
                    p[i][j]
                );
                assert_eq!(p[i][j].to_bits(), p[j][i].to_bits());
            }
        }
    }
}
