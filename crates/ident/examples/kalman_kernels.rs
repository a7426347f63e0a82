//! Time per call of the prediction-error filter's covariance kernels ([`sandvib_ident::kalman`])
//! on a state Jacobian of the open set's run 01 (`data/state-jacobian-run01.txt`):
//! `SparseA::refresh` (finding the nonzeros), `propagate` (one 2 ms covariance step), the
//! same with the surface block discretized exactly (`BlockSeries::fill` and `propagate`
//! with its `ExactBlock`, the block's `B` taken from the Jacobian at the speed of the
//! independent runs' end, 27 m/s) and `update` (one scalar measurement, alternately a speed
//! channel's one-hot row and an accelerometer's dense one).
//!
//! Why: a whole fit on this shared machine varies by ±15 % from one run to the next, which
//! hides a kernel change of a few per cent; the minimum over many short batches of one
//! kernel does not. Run through `pulp::Arch::dispatch` like the filter pass, so the AVX2
//! build is what is timed where the CPU has it.
//!
//! `cargo run --release -p sandvib-ident --example kalman_kernels [batches]`

use sandvib_ident::kalman::{self, BLOCK, BlockSeries, ExactBlock, Mx, NB, NX, Scratch, SparseA};
use std::time::Instant;

/// Calls per timed batch.
const CALLS: usize = 20_000;

/// The Jacobian and the speed it was taken at (its `# V = ` line).
fn read_jacobian() -> Result<(Mx, f64), String> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/data/state-jacobian-run01.txt"
    );
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let speed = text
        .lines()
        .find_map(|l| l.strip_prefix("# V = "))
        .ok_or_else(|| format!("{path}: no `# V = ` line"))?;
    let speed: f64 = speed
        .trim()
        .parse()
        .map_err(|e| format!("{path}: `# V = {speed}`: {e}"))?;
    let mut a = [[0.0; NX]; NX];
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .collect();
    if rows.len() != NX {
        return Err(format!("{path}: {} rows, expected {NX}", rows.len()));
    }
    for (i, line) in rows.iter().enumerate() {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|x| {
                x.parse::<f64>()
                    .map_err(|e| format!("{path}, row {i}: `{x}`: {e}"))
            })
            .collect::<Result<_, _>>()?;
        if v.len() != NX {
            return Err(format!(
                "{path}, row {i}: {} values, expected {NX}",
                v.len()
            ));
        }
        a[i].copy_from_slice(&v);
    }
    Ok((a, speed))
}

#[derive(Clone, Copy)]
enum Kernel {
    Refresh,
    Propagate,
    PropagateExact,
    Fill,
    Update,
}

struct Batch<'a> {
    kernel: Kernel,
    a: &'a Mx,
    speed: f64,
}

impl pulp::WithSimd for Batch<'_> {
    type Output = f64;
    /// Nanoseconds per call over one batch.
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> f64 {
        let mut p = [[0.0; NX]; NX];
        for (i, row) in p.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = if i == j {
                    2.0
                } else {
                    0.1 / (1.0 + (i + j) as f64)
                };
            }
        }
        let mut q = [0.0; NX];
        q[0] = 2.5;
        q[8] = 1e-6;
        let sparse = SparseA::new(*self.a);
        let mut scratch = Scratch::default();
        let (one_hot, dense) = {
            let (mut h1, mut h2) = ([0.0; NX], [0.0; NX]);
            h1[0] = 1.0;
            for j in [3, 4, 5, 6, 7, 11, 13] {
                h2[j] = 0.3 * j as f64;
            }
            (h1, h2)
        };
        let mut s = [0.0; NX];
        let mut work = SparseA::default();
        // The Jacobian's surface block per unit speed; its series summed to as many terms as
        // where the independent runs end (27 m/s, a 0.6 m corner), the most a step sums.
        let b: [[f64; NB]; NB] = std::array::from_fn(|i| {
            std::array::from_fn(|j| self.a[BLOCK + i][BLOCK + j] / self.speed)
        });
        let mut q0 = [0.0; NB];
        q0[0] = 1e-6 / self.speed;
        let series = BlockSeries::new(&b, &q0, 2.0 * std::f64::consts::PI / 0.6);
        let speed = 27.0;
        let mut exact = ExactBlock::default();
        let (mut q_rest, none) = (q, ExactBlock::default());
        q_rest[BLOCK] = 0.0;
        let start = Instant::now();
        for k in 0..CALLS {
            match self.kernel {
                Kernel::Refresh => {
                    // Every 64th call adds a nonzero and the next removes it again, so that
                    // two calls in 64 rebuild a row's list, as a branch switching would, and
                    // the others find the pattern unchanged.
                    let vals = work.values_mut();
                    *vals = *std::hint::black_box(self.a);
                    if k % 64 == 0 {
                        vals[0][5] = 1.0;
                    }
                    work.refresh();
                    std::hint::black_box(&work);
                }
                Kernel::Propagate => {
                    kalman::propagate(
                        std::hint::black_box(&mut p),
                        &sparse,
                        &q,
                        2e-3,
                        &none,
                        &mut scratch,
                    );
                    // Keep P bounded over the batch.
                    for i in 0..NX {
                        p[i][i] = p[i][i].min(10.0);
                    }
                }
                Kernel::PropagateExact => {
                    series.fill(speed * 2e-3, 1.0, &mut exact);
                    kalman::propagate(
                        std::hint::black_box(&mut p),
                        &sparse,
                        &q_rest,
                        2e-3,
                        &exact,
                        &mut scratch,
                    );
                    for i in 0..NX {
                        p[i][i] = p[i][i].min(10.0);
                    }
                }
                Kernel::Fill => {
                    series.fill(std::hint::black_box(speed * 2e-3), 1.0, &mut exact);
                    std::hint::black_box(&exact);
                }
                Kernel::Update => {
                    let h = if k % 2 == 0 { &one_hot } else { &dense };
                    let sv = kalman::update(std::hint::black_box(&mut s), &mut p, h, 0.01, 1.0);
                    std::hint::black_box(sv);
                    for i in 0..NX {
                        p[i][i] += 0.5;
                    }
                }
            }
        }
        start.elapsed().as_nanos() as f64 / CALLS as f64
    }
}

fn main() {
    let batches: usize = match std::env::args().nth(1).map(|s| s.parse()) {
        None => 40,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("usage: kalman_kernels [batches > 0]");
            std::process::exit(2);
        }
    };
    let (a, speed) = match read_jacobian() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let kernels = [
        ("SparseA::refresh", Kernel::Refresh),
        ("propagate", Kernel::Propagate),
        ("propagate, exact block", Kernel::PropagateExact),
        ("BlockSeries::fill", Kernel::Fill),
        ("update", Kernel::Update),
    ];
    let mut best = [f64::INFINITY; 5];
    // Interleaved, so that a slow moment of the machine hits every kernel alike.
    for _ in 0..batches {
        for (b, (_, kernel)) in best.iter_mut().zip(&kernels) {
            let t = pulp::Arch::new().dispatch(Batch {
                kernel: *kernel,
                a: &a,
                speed,
            });
            *b = b.min(t);
        }
    }
    println!("minimum over {batches} batches of {CALLS} calls:");
    for ((name, _), b) in kernels.iter().zip(&best) {
        println!("  {name:<24} {b:7.0} ns");
    }
}
