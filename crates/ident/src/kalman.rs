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
//! The time step never forms `Φ`: `A` has about 55 nonzeros of 256, but `Φ`, its
//! third-order Taylor series, is dense (`(AΔ)³` fills in), so `Φ P Φᵀ = Φ (Φ P)ᵀ` is taken as
//! two Horner series of sparse products with `A` ([`SparseA`]). Every function here writes
//! into arrays it is given, as a returned 14 × 14 array was copied (1.5 kB) at each return.
//! Measured on run 01 of the open set (callgrind, 1 thread, one iteration): 6.32e9
//! instructions before, 5.01e9 after; the sample fit 17 % faster, run 01 alone 28 %
//! (BENCHMARKS.md).
//!
//! The products and the update are written with explicit fused multiply-adds
//! ([`f64::mul_add`]): one instruction in the AVX2 build (x86-64-v3 has FMA) where `a * b + c`
//! took two, as Rust never contracts them on its own. Run 01 of the open set, 1 thread, two
//! iterations, median ms per filter pass over three alternating rounds of five fits: 44.3,
//! 44.0, 42.1 before, 40.7, 40.6, 41.1 after (valgrind cannot run the FMA build).
//!
//! The surface chain, the last eight states, is a linear block whose rate is the car's
//! speed: there the third-order `Φ` and a second-order `Q_d` are not exact enough at speed
//! (`βVΔ` 0.54 where the independent runs end), and [`BlockSeries`] adds the rest of
//! `exp(A_bΔ)` and the block's exact `Q_d`, both polynomials in the distance `VΔ` whose
//! matrix coefficients are computed once per pass.
//!
//! The results do not depend on the CPU: the vector lanes are different elements, never
//! parts of one sum, and a fused multiply-add is rounded once, exactly, whether it is the
//! instruction or (in the baseline build, on a CPU without AVX2) the C library's `fma`,
//! which is slower but gives the same bits. The symmetric results are computed in full and
//! then mirrored from the lower triangle, so `P` stays exactly symmetric.

/// Filter states: the eight model states without the distance, then the surface chain
/// (see [`crate::pem`]).
pub const NX: usize = 16;

pub type Vx = [f64; NX];
pub type Mx = [[f64; NX]; NX];

/// The state Jacobian `A` of one covariance interval with the columns of each row's
/// nonzeros: about 55 of its 256 elements are nonzero (the model's states couple to few
/// others, the surface chain is a line), and every product of the covariance step has `A`
/// on the left.
#[derive(Debug, Clone)]
pub struct SparseA {
    a: Mx,
    /// Per row a bit mask of the nonzeros, and its set bits in order.
    mask: [u16; NX],
    len: [u8; NX],
    col: [[u8; NX]; NX],
}

impl Default for SparseA {
    /// All zeros.
    fn default() -> Self {
        SparseA {
            a: [[0.0; NX]; NX],
            mask: [0; NX],
            len: [0; NX],
            col: [[0; NX]; NX],
        }
    }
}

impl SparseA {
    pub fn new(a: Mx) -> Self {
        let mut s = SparseA::default();
        *s.values_mut() = a;
        s.refresh();
        s
    }

    /// The values, to be overwritten in place (then [`SparseA::refresh`]): the filter keeps
    /// one `SparseA` for a whole pass and writes each interval's Jacobian into it.
    #[inline(always)]
    pub fn values_mut(&mut self) -> &mut Mx {
        &mut self.a
    }

    /// Finds the nonzeros of the values last written. The pattern is the model's structure,
    /// the same from one interval to the next unless a branch switches (a wheel lifting,
    /// the vehicle stopping), so a row's column list is rebuilt only when its mask changed:
    /// the masks alone took 83 ns, building the lists as well 198 ns per interval
    /// (`examples/kalman_kernels.rs`).
    #[inline(always)]
    pub fn refresh(&mut self) {
        for i in 0..NX {
            // Compares without branches.
            let m = self.a[i]
                .iter()
                .enumerate()
                .fold(0u16, |m, (k, v)| m | (u16::from(*v != 0.0) << k));
            if m != self.mask[i] {
                self.mask[i] = m;
                let (mut bits, mut n) = (m, 0);
                while bits != 0 {
                    self.col[i][n] = bits.trailing_zeros() as u8;
                    bits &= bits - 1;
                    n += 1;
                }
                self.len[i] = n as u8;
            }
        }
    }

    /// `out = b + w A t`, along rows.
    #[inline(always)]
    fn horner_stage(&self, b: &Mx, t: &Mx, w: f64, out: &mut Mx) {
        for i in 0..NX {
            let mut acc = [0.0; NX];
            for n in 0..self.len[i] as usize {
                let k = self.col[i][n] as usize;
                let (v, tk) = (self.a[i][k], &t[k]);
                for j in 0..NX {
                    acc[j] = v.mul_add(tk[j], acc[j]);
                }
            }
            for j in 0..NX {
                out[i][j] = acc[j].mul_add(w, b[i][j]);
            }
        }
    }

    /// `out = Φ b` for `Φ = I + AΔ(I + AΔ/2 (I + AΔ/3))`, the third-order Taylor series of
    /// `exp(AΔ)` in Horner form: three sparse products along rows (`tmp` is scratch).
    #[inline(always)]
    fn phi_times(&self, b: &Mx, dt: f64, tmp: &mut Mx, out: &mut Mx) {
        self.horner_stage(b, b, dt / 3.0, out);
        self.horner_stage(b, out, dt / 2.0, tmp);
        self.horner_stage(b, tmp, dt, out);
    }
}

/// The first state of the block whose own dynamics are discretized exactly (the surface
/// chain of [`crate::pem`]), and its size.
pub const BLOCK: usize = 8;
pub const NB: usize = NX - BLOCK;
type Mb = [[f64; NB]; NB];

/// The highest power of the block's series ([`BlockSeries`]): its last term `x³¹/31!` is
/// below 1e-17 for a rate times distance `x` up to 3.5; the filter's largest is 1.7 (the
/// steeper part's 0.3 m corner at 40 m/s over 2 ms), 3.4 in the noise's series (twice it).
const MAX_ORDER: usize = 30;

/// The exact discretization of a linear block `ẋ_b = r B x_b + w`, `w` white of intensity
/// `r Q₀`, whose rate `r` changes from one step to the next but whose `B` and `Q₀` do not:
/// the surface chain, linear in distance, at the car's speed `r = |V|`. Over a step of `Δ`
/// the block's `exp(r B Δ)` and noise `∫₀^Δ e^{rBs} r Q₀ e^{rBᵀs} ds` depend on the distance
/// `d = r Δ` alone:
///
/// `exp(B d) = Σ Bᵏ dᵏ/k!` and `Q_d = Σ L_k d^{k+1}/(k+1)!`, `L₀ = Q₀`, `L_k = B L_{k−1} + L_{k−1} Bᵀ`
///
/// (the Taylor series of the integrand, `dQ_d/dd = e^{Bd} Q₀ e^{Bᵀd}`), so the matrix
/// coefficients are computed once per filter pass and each step sums two polynomials in
/// `d` ([`BlockSeries::fill`]).
///
/// Why: the third-order `Φ` of [`propagate`] and its `Q_d`, second-order accurate, are
/// exact enough for the car's own modes (about 100 rad/s, `|λ|Δ` = 0.2) but not for the
/// surface chain, whose rate `β V` grows with the speed: about 270 rad/s at the end of the
/// independent runs (26–27 m/s, a 0.63 m corner), `βVΔ` = 0.54, where that `Q_d` is 9 %
/// short of the exact one (scalar: `1 − x + x²/3` against `(1 − e^{−2x})/2x`). The fit read
/// the deficit, which grows along every run as the car speeds up, as a falling RMS: 0.94
/// per 100 m on courses drawn from the filter's own surface model (BENCHMARKS.md, "The
/// covariance step's error grows with the speed").
#[derive(Debug, Clone)]
pub struct BlockSeries {
    /// `Bᵏ/k!` for `k = 4 ..= MAX_ORDER` (index `k − 4`): what `exp(Bd)` has beyond the
    /// third-order `Φ` of [`propagate`].
    beyond: Vec<Mb>,
    /// `L_k/(k+1)!` for `k = 0 ..= MAX_ORDER`.
    noise: Vec<Mb>,
    /// A bound on `B`'s eigenvalues' moduli, 1/m: it sets how many terms a step sums.
    rate: f64,
    /// Per row of the block the columns where a power beyond the third is nonzero.
    len: [u8; NB],
    col: [[u8; NB]; NB],
}

impl BlockSeries {
    /// `b` the block's `B` (its `A` per unit rate), `q0` the diagonal of `Q₀`, `rate` the
    /// largest modulus of `B`'s eigenvalues (an upper bound will do: more terms are summed).
    pub fn new(b: &Mb, q0: &[f64; NB], rate: f64) -> Self {
        let mul = |x: &Mb, y: &Mb| -> Mb {
            let mut o = [[0.0; NB]; NB];
            for i in 0..NB {
                for k in 0..NB {
                    if x[i][k] != 0.0 {
                        for j in 0..NB {
                            o[i][j] = x[i][k].mul_add(y[k][j], o[i][j]);
                        }
                    }
                }
            }
            o
        };
        let scaled = |x: &Mb, w: f64| -> Mb { x.map(|r| r.map(|v| v * w)) };
        // Bᵏ/k! by Bᵏ/k! = B (B^{k−1}/(k−1)!) / k.
        let mut power: Mb =
            std::array::from_fn(|i| std::array::from_fn(|j| f64::from(u8::from(i == j))));
        let mut beyond = Vec::with_capacity(MAX_ORDER - 3);
        for k in 1..=MAX_ORDER {
            power = scaled(&mul(b, &power), 1.0 / k as f64);
            if k >= 4 {
                beyond.push(power);
            }
        }
        // L_k/(k+1)! = (B M + M Bᵀ)/(k+1) for M = L_{k−1}/k!, symmetric exactly (the lower
        // triangle mirrored).
        let mut l: Mb =
            std::array::from_fn(|i| std::array::from_fn(|j| if i == j { q0[i] } else { 0.0 }));
        let mut noise = vec![l];
        for k in 1..=MAX_ORDER {
            let bm = mul(b, &l);
            let mut next = [[0.0; NB]; NB];
            for i in 0..NB {
                for j in 0..=i {
                    let v = (bm[i][j] + bm[j][i]) / (k + 1) as f64;
                    next[i][j] = v;
                    next[j][i] = v;
                }
            }
            l = next;
            noise.push(l);
        }
        // The nonzeros of `exp(Bd)` beyond the third order, per row: the states each reaches
        // through `B` (36 of 64 for the surface chain).
        let (mut len, mut col) = ([0u8; NB], [[0u8; NB]; NB]);
        for i in 0..NB {
            for k in 0..NB {
                if beyond.iter().any(|m| m[i][k] != 0.0) {
                    col[i][len[i] as usize] = k as u8;
                    len[i] += 1;
                }
            }
        }
        BlockSeries {
            beyond,
            noise,
            rate,
            len,
            col,
        }
    }

    /// The block's part of one step over the distance `d` (`rate × Δ`), its noise scaled by
    /// `scale` (the RMS growth's factor), written into `out`.
    #[inline(always)]
    pub fn fill(&self, d: f64, scale: f64, out: &mut ExactBlock) {
        out.active = d > 0.0;
        (out.len, out.col) = (self.len, self.col);
        // Horner over the flat 64 elements, `Σ_{k=4}^{n} C_k d^k = d⁴ (C_4 + d (C_5 + …))`, in
        // local arrays: into `out`'s the loops stayed scalar (loads and stores per element,
        // 914 ns a call; `examples/kalman_kernels.rs`).
        let n = Self::terms(self.rate * d);
        let mut e = [0.0f64; NB * NB];
        for c in self.beyond[..n.saturating_sub(3)].iter().rev() {
            for (x, c) in e.iter_mut().zip(c.as_flattened()) {
                *x = x.mul_add(d, *c);
            }
        }
        let d4 = d * d * d * d;
        for (o, x) in out.beyond.as_flattened_mut().iter_mut().zip(&e) {
            *o = x * d4;
        }
        // The noise's series at twice the rate (B on both sides).
        let n = Self::terms(2.0 * self.rate * d);
        let mut q = [0.0f64; NB * NB];
        for c in self.noise[..=n].iter().rev() {
            for (x, c) in q.iter_mut().zip(c.as_flattened()) {
                *x = x.mul_add(d, *c);
            }
        }
        let w = d * scale;
        for (o, x) in out.noise.as_flattened_mut().iter_mut().zip(&q) {
            *o = x * w;
        }
    }

    /// The highest power to sum for `x` (rate × distance): the first whose term `xᵏ/k!` is
    /// below 1e-13 of the series' first. Summed to 1e-16 and to 1e-10 the open set's
    /// likelihood at its optimum differed by 2e-8 and no estimate by a digit printed.
    #[inline(always)]
    fn terms(x: f64) -> usize {
        let (mut n, mut term) = (0, 1.0);
        while n < MAX_ORDER && term > 1e-13 {
            n += 1;
            term *= x / n as f64;
        }
        n
    }
}

/// One step's exact part for the block ([`BlockSeries::fill`]): `exp(B d)` less its
/// third-order Taylor series, and the block's `Q_d`.
#[derive(Debug, Clone)]
pub struct ExactBlock {
    beyond: Mb,
    noise: Mb,
    active: bool,
    /// The nonzeros of `beyond` per row ([`BlockSeries`]).
    len: [u8; NB],
    col: [[u8; NB]; NB],
}

impl Default for ExactBlock {
    /// None: the step is [`propagate`]'s Taylor series alone.
    fn default() -> Self {
        ExactBlock {
            beyond: [[0.0; NB]; NB],
            noise: [[0.0; NB]; NB],
            active: false,
            len: [0; NB],
            col: [[0; NB]; NB],
        }
    }
}

impl ExactBlock {
    /// `out[BLOCK..] += E b[BLOCK..]`, along rows, over `E`'s nonzeros: a step with the
    /// block took 1 485 ns over all 64, 1 084 ns over the 36 (`examples/kalman_kernels.rs`;
    /// `propagate` without it 701 ns, `BlockSeries::fill` 174 ns).
    #[inline(always)]
    fn add_beyond_times(&self, b: &Mx, out: &mut Mx) {
        for i in 0..NB {
            let mut acc = [0.0; NX];
            for n in 0..self.len[i] as usize {
                let k = self.col[i][n] as usize;
                let (v, bk) = (self.beyond[i][k], &b[BLOCK + k]);
                for j in 0..NX {
                    acc[j] = v.mul_add(bk[j], acc[j]);
                }
            }
            for j in 0..NX {
                out[BLOCK + i][j] += acc[j];
            }
        }
    }
}

/// Working arrays of [`propagate`], kept by the caller across steps: every element is
/// written before it is read, and zeroing three 14 × 14 arrays at every step showed as
/// 2–3 % of a filter pass in `memset` (perf, run 01).
#[derive(Debug, Clone)]
pub struct Scratch {
    tmp: Mx,
    phi_p: Mx,
    pphit: Mx,
}

impl Default for Scratch {
    fn default() -> Self {
        let zero = [[0.0; NX]; NX];
        Scratch {
            tmp: zero,
            phi_p: zero,
            pphit: zero,
        }
    }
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

/// `P ← Φ P Φᵀ + Q_d` over `dt` with `A` the Jacobian at the interval's start, `q` the
/// diagonal of the continuous process-noise intensity, and `block` the exact part of the
/// block's own dynamics and noise (`Φ` plus what `exp` has beyond the third order there,
/// `Q_d` plus the block's; [`BlockSeries`]), or none ([`ExactBlock::default`]).
///
/// `Φ` is the third-order Taylor series of `exp(AΔ)`, never formed: `ΦPΦᵀ = Φ (ΦP)ᵀ` (P is
/// symmetric), and each of the two products with `Φ` is three sparse products with `A` in
/// Horner form: by count 6 × 14 × (about 50 nonzeros) ≈ 4200 multiply-adds, where forming
/// `Φ` (dense: `(AΔ)³` fills in) and multiplying by it took about 6500. `Q_d` is summed over
/// the nonzeros it has: the few states that carry process noise (the motor and the
/// surface's driving state) and those `A` couples them to. The time is in BENCHMARKS.md.
#[inline(always)]
pub fn propagate(
    p: &mut Mx,
    a: &SparseA,
    q: &Vx,
    dt: f64,
    block: &ExactBlock,
    scratch: &mut Scratch,
) {
    let Scratch { tmp, phi_p, pphit } = scratch;
    a.phi_times(p, dt, tmp, phi_p);
    if block.active {
        block.add_beyond_times(p, phi_p);
    }
    for i in 0..NX {
        for j in 0..NX {
            pphit[j][i] = phi_p[i][j];
        }
    }
    a.phi_times(pphit, dt, tmp, p);
    if block.active {
        block.add_beyond_times(pphit, p);
    }
    // Symmetric exactly: the lower triangle onto the upper.
    mirror_lower(p);
    add_process_noise(p, a, q, dt);
    if block.active {
        for i in 0..NB {
            for j in 0..NB {
                p[BLOCK + i][BLOCK + j] += block.noise[i][j];
            }
        }
    }
}

/// `P += Q_d = QΔ + (AQ + QAᵀ)Δ²/2 + AQAᵀΔ³/3` for diagonal `Q`: per state `k` with noise
/// and `v` column `k` of `AΔ`, `q_k Δ (e_k e_kᵀ + (v e_kᵀ + e_k vᵀ)/2 + v vᵀ/3)`, over the
/// nonzeros of `v` only, each value added to both of its mirrored elements (P stays exactly
/// symmetric).
///
/// Not the whole third-order term: `(A²Q + QA²ᵀ)Δ³/6` is left out, so the noise is
/// second-order accurate. That is enough for the noise left here, the motor's (its modes
/// about 100 rad/s, `|λ|Δ` = 0.2); the surface chain's, whose rate grows with the speed, is
/// the exact block's ([`BlockSeries`]).
#[inline(always)]
fn add_process_noise(p: &mut Mx, a: &SparseA, q: &Vx, dt: f64) {
    for k in (0..NX).filter(|&k| q[k] != 0.0) {
        let qk = q[k] * dt;
        let (mut nz, mut v, mut n) = ([0usize; NX], [0.0; NX], 0);
        for i in 0..NX {
            if a.a[i][k] != 0.0 {
                nz[n] = i;
                v[n] = a.a[i][k] * dt;
                n += 1;
            }
        }
        p[k][k] += qk;
        for m in 0..n {
            let (i, vi) = (nz[m], v[m]);
            let half = 0.5 * qk * vi;
            p[i][k] += half;
            p[k][i] += half;
            for l in 0..=m {
                let j = nz[l];
                let x = qk * vi * v[l] / 3.0;
                p[i][j] += x;
                if i != j {
                    p[j][i] += x;
                }
            }
        }
    }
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
                u[i] = p[j][i].mul_add(h, u[i]);
            }
        }
    }
    let hu: f64 = (0..NX).fold(0.0, |acc, i| hrow[i].mul_add(u[i], acc));
    let sv = hu.max(0.0) + r;
    let mut k = [0.0; NX];
    for i in 0..NX {
        k[i] = u[i] / sv;
        s[i] = k[i].mul_add(e, s[i]);
    }
    for i in 0..NX {
        let (ki, ui, ski) = (k[i], u[i], sv * k[i]);
        for j in 0..NX {
            p[i][j] = ski.mul_add(k[j], (-ui).mul_add(k[j], (-ki).mul_add(u[j], p[i][j])));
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

    type Dense = Vec<Vec<f64>>;

    fn mul(x: &Dense, y: &Dense) -> Dense {
        (0..NX)
            .map(|i| {
                (0..NX)
                    .map(|j| (0..NX).map(|k| x[i][k] * y[k][j]).sum())
                    .collect()
            })
            .collect()
    }

    /// `AΔ` and the textbook `Φ = I + AΔ + (AΔ)²/2 + (AΔ)³/6` in plain loops.
    fn plain_phi(a: &Mx, dt: f64) -> (Dense, Dense) {
        let ad: Dense = a
            .iter()
            .map(|r| r.iter().map(|v| v * dt).collect())
            .collect();
        let ad2 = mul(&ad, &ad);
        let ad3 = mul(&ad2, &ad);
        let phi = (0..NX)
            .map(|i| {
                (0..NX)
                    .map(|j| {
                        f64::from(u8::from(i == j)) + ad[i][j] + ad2[i][j] / 2.0 + ad3[i][j] / 6.0
                    })
                    .collect()
            })
            .collect();
        (ad, phi)
    }

    /// The step against the textbook formula (`ΦPΦᵀ` as a triple sum), and symmetric
    /// exactly.
    #[test]
    fn propagation_matches_the_plain_formula() {
        let (p0, a, q) = case();
        let mut p = p0;
        propagate(
            &mut p,
            &SparseA::new(a),
            &q,
            1e-3,
            &ExactBlock::default(),
            &mut Scratch::default(),
        );
        assert_matches_plain_step(&p, &p0, &a, &q, 1e-3);
    }

    /// `Φ p0 Φᵀ + Q_d` for `A = a` by the textbook formula (a triple sum).
    fn plain_step(p0: &Mx, a: &Mx, q: &Vx, dt: f64) -> Mx {
        let (ad, phi) = plain_phi(a, dt);
        let pv: Dense = p0.iter().map(|r| r.to_vec()).collect();
        let phit: Dense = (0..NX)
            .map(|i| (0..NX).map(|j| phi[j][i]).collect())
            .collect();
        let fpf = mul(&mul(&phi, &pv), &phit);
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                let qd = f64::from(u8::from(i == j)) * q[i] * dt
                    + 0.5 * dt * (ad[i][j] * q[j] + q[i] * ad[j][i])
                    + (0..NX).map(|k| ad[i][k] * q[k] * ad[j][k]).sum::<f64>() * dt / 3.0;
                fpf[i][j] + qd
            })
        })
    }

    /// `p` against `Φ p0 Φᵀ + Q_d` for `A = a` by the textbook formula, and symmetric
    /// exactly.
    fn assert_matches_plain_step(p: &Mx, p0: &Mx, a: &Mx, q: &Vx, dt: f64) {
        let plain = plain_step(p0, a, q, dt);
        for i in 0..NX {
            for j in 0..NX {
                let want = plain[i][j];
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

    /// A `SparseA` refreshed in place after its pattern changed (a nonzero gone, one
    /// added), and again with the same pattern and new values, steps by the textbook
    /// formula each time.
    #[test]
    fn refreshed_pattern_steps_by_the_plain_formula() {
        let (p0, a, q) = case();
        let mut b = a;
        let zero = (0..NX).find(|&k| b[3][k] == 0.0).expect("row 3 has a zero");
        b[3][zero] = 12.5;
        let first = (0..NX)
            .find(|&k| b[0][k] != 0.0)
            .expect("row 0 has a nonzero");
        b[0][first] = 0.0;
        let mut c = b;
        for row in &mut c {
            for v in row.iter_mut() {
                *v *= 1.5;
            }
        }
        let mut kept = SparseA::new(a);
        for next in [b, c, a] {
            *kept.values_mut() = next;
            kept.refresh();
            let mut p = p0;
            propagate(
                &mut p,
                &kept,
                &q,
                1e-3,
                &ExactBlock::default(),
                &mut Scratch::default(),
            );
            assert_matches_plain_step(&p, &p0, &next, &q, 1e-3);
        }
    }

    /// A surface-like block (an OU height through two second-order sections, less its slow
    /// part, and a second OU through a first-order one), per unit rate, and its noise.
    fn chain_block() -> (Mb, [f64; NB]) {
        let (alpha, beta, alpha_g) = (1.0, 10.0, 2.0);
        let mut b = [[0.0; NB]; NB];
        b[0][0] = -alpha;
        b[1][2] = 1.0;
        b[2][0] = beta * beta;
        b[2][7] = beta * beta;
        b[2][1] = -beta * beta;
        b[2][2] = -1.85 * beta;
        b[3][4] = 1.0;
        b[4][1] = beta * beta;
        b[4][3] = -beta * beta;
        b[4][4] = -0.77 * beta;
        b[5][3] = alpha;
        b[5][5] = -alpha;
        b[6][6] = -alpha_g;
        b[7][6] = alpha_g;
        b[7][7] = -alpha_g;
        let mut q0 = [0.0; NB];
        q0[0] = 2.0 * alpha * 1e-5;
        q0[6] = 2.0 * alpha_g * 4e-6;
        (b, q0)
    }

    /// One step of `Δ` at rate `r` (the block's `A = r B`, its noise `r Q₀`, nothing else
    /// moving) three ways: [`propagate`] with the block's exact part, without it, and the
    /// plain formula over 1 000 sub-steps (its error `O((rβΔ/1000)²)`, about 1e-7).
    fn block_step(p0: &Mx, with_noise: bool) -> (Mx, Mx, Mx) {
        let (b, q0) = chain_block();
        let q0 = if with_noise { q0 } else { [0.0; NB] };
        let (rate, dt) = (25.0, 2e-3);
        let mut a = [[0.0; NX]; NX];
        let mut q = [0.0; NX];
        for i in 0..NB {
            q[BLOCK + i] = rate * q0[i];
            for j in 0..NB {
                a[BLOCK + i][BLOCK + j] = rate * b[i][j];
            }
        }
        let series = BlockSeries::new(&b, &q0, 10.0);
        let mut block = ExactBlock::default();
        series.fill(rate * dt, 1.0, &mut block);
        let sparse = SparseA::new(a);
        let mut exact = *p0;
        propagate(
            &mut exact,
            &sparse,
            &[0.0; NX],
            dt,
            &block,
            &mut Scratch::default(),
        );
        let mut taylor = *p0;
        propagate(
            &mut taylor,
            &sparse,
            &q,
            dt,
            &ExactBlock::default(),
            &mut Scratch::default(),
        );
        let mut fine = *p0;
        for _ in 0..1000 {
            fine = plain_step(&fine, &a, &q, dt / 1000.0);
        }
        (exact, taylor, fine)
    }

    /// The largest difference of the block's rows from `fine`, against its largest element.
    fn block_error(p: &Mx, fine: &Mx) -> f64 {
        let (mut diff, mut size) = (0.0f64, 0.0f64);
        for i in BLOCK..NX {
            for j in 0..NX {
                diff = diff.max((p[i][j] - fine[i][j]).abs());
                size = size.max(fine[i][j].abs());
            }
        }
        diff / size
    }

    /// At `βrΔ` = 0.5 (the surface chain where the independent runs end) the step with the
    /// block's exact part matches the fine reference: `Φ` (covariance, cross-covariances)
    /// and `Q_d` alike, and `P` stays exactly symmetric; the third-order step alone misses it.
    #[test]
    fn the_exact_block_steps_as_a_fine_reference_does() {
        let (p0, _, _) = case();
        let (exact, taylor, fine) = block_step(&p0, false);
        let (e, t) = (block_error(&exact, &fine), block_error(&taylor, &fine));
        assert!(e < 1e-8, "Φ: exact block {e:e} from the reference");
        assert!(
            t > 1e-4,
            "Φ: the third order alone {t:e}: the test sees no difference"
        );
        let (exact, taylor, fine) = block_step(&[[0.0; NX]; NX], true);
        let (e, t) = (block_error(&exact, &fine), block_error(&taylor, &fine));
        assert!(e < 1e-5, "Q_d: exact block {e:e} from the reference");
        assert!(
            t > 1e-2,
            "Q_d: the third order alone {t:e}: the test sees no difference"
        );
        for i in 0..NX {
            for j in 0..NX {
                assert_eq!(exact[i][j].to_bits(), exact[j][i].to_bits(), "P[{i}][{j}]");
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
