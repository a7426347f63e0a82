//! Real polynomials (coefficients highest power first): evaluation, roots, products.

use crate::error::{ModelError, Result};
use num_complex::Complex64;

/// Evaluates `p(s)` by Horner's rule.
pub fn eval(p: &[f64], s: Complex64) -> Complex64 {
    p.iter()
        .fold(Complex64::new(0.0, 0.0), |acc, &c| acc * s + c)
}

/// The roots of `p` as the eigenvalues of its companion matrix (faer's QR algorithm).
/// Leading zero coefficients are dropped; `what` names the polynomial in errors.
pub fn roots(p: &[f64], what: &str) -> Result<Vec<Complex64>> {
    let start = p
        .iter()
        .position(|&c| c != 0.0)
        .ok_or_else(|| ModelError::Degenerate {
            what: what.to_string(),
            reason: "all coefficients are zero".into(),
        })?;
    let p = &p[start..];
    let n = p.len() - 1;
    if n == 0 {
        return Ok(Vec::new());
    }
    let lead = p[0];
    // Companion matrix in the form with the coefficients in the first row.
    let c = faer::Mat::<f64>::from_fn(n, n, |i, j| {
        if i == 0 {
            -p[j + 1] / lead
        } else if i == j + 1 {
            1.0
        } else {
            0.0
        }
    });
    let ev = c.eigenvalues().map_err(|e| ModelError::Eigen {
        what: what.to_string(),
        message: format!("{e:?}"),
    })?;
    Ok(ev.into_iter().map(|z| Complex64::new(z.re, z.im)).collect())
}

/// The monic polynomial with the given roots (conjugate pairs give real coefficients; the
/// imaginary parts left by rounding are dropped).
pub fn from_roots(roots: &[Complex64]) -> Vec<f64> {
    let mut p = vec![Complex64::new(1.0, 0.0)];
    for &r in roots {
        let mut next = vec![Complex64::new(0.0, 0.0); p.len() + 1];
        for (i, &c) in p.iter().enumerate() {
            next[i] += c;
            next[i + 1] -= c * r;
        }
        p = next;
    }
    p.into_iter().map(|c| c.re).collect()
}
