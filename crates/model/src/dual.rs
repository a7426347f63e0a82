//! Forward-mode automatic differentiation: the right-hand side written once, generic over
//! [`Scalar`], gives values (`f64`) and exact Jacobians ([`Dual`]) from the same code.
//!
//! Why our own 150 lines instead of `num-dual`: the extended Kalman filter of identification
//! needs `∂f/∂x` of the model at every measurement instant, tens of thousands of times per
//! likelihood evaluation, so the derivative type must be a fixed-size `Copy` value that never
//! allocates. `num-dual`'s statically sized duals are built on `nalgebra`, which this
//! workspace does not otherwise compile; the model needs only `+ − × ÷`, `tanh`, `abs`,
//! `exp` and a clamp at zero, which are below. The derivatives are exact (no step size):
//! a test checks them against central differences.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The operations the model's equations use. Implemented for `f64` (values) and [`Dual`]
/// (values with a gradient).
pub trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// A constant (zero gradient).
    fn cst(v: f64) -> Self;
    /// The value without its gradient.
    fn re(self) -> f64;
    fn tanh(self) -> Self;
    fn exp(self) -> Self;
    /// `|x|`; its derivative at 0 is taken as 0.
    fn abs(self) -> Self {
        if self.re() < 0.0 { -self } else { self }
    }
    /// `max(x, floor)` with the gradient of the branch taken.
    fn max_f(self, floor: f64) -> Self {
        if self.re() >= floor {
            self
        } else {
            Self::cst(floor)
        }
    }
}

impl Scalar for f64 {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        tanh(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn max_f(self, floor: f64) -> Self {
        self.max(floor)
    }
}

/// A value with its gradient with respect to `N` seeded inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<const N: usize> {
    pub v: f64,
    pub d: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// Input number `i` with value `v`: gradient `e_i`.
    #[inline(always)]
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = [0.0; N];
        d[i] = 1.0;
        Dual { v, d }
    }

    #[inline(always)]
    fn chain(self, v: f64, dv: f64) -> Self {
        let mut d = self.d;
        for x in &mut d {
            *x *= dv;
        }
        Dual { v, d }
    }
}

impl<const N: usize> Scalar for Dual<N> {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        Dual { v, d: [0.0; N] }
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self.v
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        let t = tanh(self.v);
        self.chain(t, 1.0 - t * t)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        let e = self.v.exp();
        self.chain(e, e)
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: Self) -> Self {
        self.v += o.v;
        for i in 0..N {
            self.d[i] += o.d[i];
        }
        self
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: Self) -> Self {
        self.v -= o.v;
        for i in 0..N {
            self.d[i] -= o.d[i];
        }
        self
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut d = [0.0; N];
        for i in 0..N {
            d[i] = self.d[i] * o.v + self.v * o.d[i];
        }
        Dual { v: self.v * o.v, d }
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.v;
        let q = self.v * inv;
        let mut d = [0.0; N];
        for i in 0..N {
            d[i] = (self.d[i] - q * o.d[i]) * inv;
        }
        Dual { v: q, d }
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.chain(-self.v, -1.0)
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: f64) -> Self {
        self.v += o;
        self
    }
}

impl<const N: usize> Sub<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: f64) -> Self {
        self.v -= o;
        self
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        self.chain(self.v * o, o)
    }
}

impl<const N: usize> Div<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: f64) -> Self {
        let inv = 1.0 / o;
        self.chain(self.v * inv, inv)
    }
}

/// `tanh` through one `exp`, about twice as fast as the library's `expm1`-based one, which
/// dominates the cost of a simulation step. Its absolute error is below 1e-15, and it is
/// exactly ±1 beyond |x| = 20, where `tanh` rounds to ±1 in f64 anyway.
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    if x.abs() >= 20.0 {
        return x.signum();
    }
    let e = (2.0 * x).exp();
    (e - 1.0) / (e + 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f<T: Scalar>(x: T, y: T) -> T {
        (x * y + x / (y + 3.0)).tanh() * (x - y * 2.0).abs() + (x * 0.1).exp() - y.max_f(0.0)
    }

    #[test]
    fn gradient_matches_central_differences() {
        for &(x, y) in &[(0.3, 0.7), (-1.2, 0.4), (2.0, -0.5)] {
            let d = f(Dual::<2>::var(x, 0), Dual::<2>::var(y, 1));
            let h = 1e-6;
            let gx = (f(x + h, y) - f(x - h, y)) / (2.0 * h);
            let gy = (f(x, y + h) - f(x, y - h)) / (2.0 * h);
            assert!((d.v - f(x, y)).abs() < 1e-15);
            assert!((d.d[0] - gx).abs() < 1e-7, "{} vs {gx}", d.d[0]);
            assert!((d.d[1] - gy).abs() < 1e-7, "{} vs {gy}", d.d[1]);
        }
    }
}
