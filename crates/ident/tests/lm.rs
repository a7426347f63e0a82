//! The Levenberg–Marquardt solver on problems with known answers, under argmin's Executor.

use argmin::core::{Error, Executor, Jacobian, Operator, State};
use faer::Mat;
use sandvib_ident::lm::{LevenbergMarquardt, fd_jacobian};

/// `y = a exp(−b t) + c` sampled at 50 points; residuals against data from `truth`.
struct Decay {
    t: Vec<f64>,
    y: Vec<f64>,
    upper: Vec<f64>,
}

impl Decay {
    fn new(truth: [f64; 3], upper: Vec<f64>) -> Decay {
        let t: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
        let y = t
            .iter()
            .map(|t| truth[0] * (-truth[1] * t).exp() + truth[2])
            .collect();
        Decay { t, y, upper }
    }
    fn residuals(&self, p: &[f64]) -> Result<Vec<f64>, Error> {
        Ok(self
            .t
            .iter()
            .zip(&self.y)
            .map(|(t, y)| p[0] * (-p[1] * t).exp() + p[2] - y)
            .collect())
    }
}

impl Operator for Decay {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    fn apply(&self, p: &Vec<f64>) -> Result<Vec<f64>, Error> {
        self.residuals(p)
    }
}

impl Jacobian for Decay {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, p: &Vec<f64>) -> Result<Mat<f64>, Error> {
        let r0 = self.residuals(p)?;
        fd_jacobian(&|x: &[f64]| self.residuals(x), p, &r0, &self.upper, 1e-7)
    }
}

impl sandvib_ident::lm::WorkingResiduals for Decay {}

/// Runs the solver from `x0` within the bounds and returns the best parameters and cost.
fn solve(problem: Decay, x0: Vec<f64>, lower: Vec<f64>) -> (Vec<f64>, f64) {
    let upper = problem.upper.clone();
    let (p, cost, _) = run(problem, LevenbergMarquardt::new(lower, upper), x0);
    (p, cost)
}

/// Runs `lm` on `problem` from `x0`: the best point, its cost and the iterations taken.
fn run<O>(problem: O, lm: LevenbergMarquardt, x0: Vec<f64>) -> (Vec<f64>, f64, u64)
where
    O: Operator<Param = Vec<f64>, Output = Vec<f64>>
        + Jacobian<Param = Vec<f64>, Jacobian = Mat<f64>>
        + sandvib_ident::lm::WorkingResiduals,
{
    let res = Executor::new(problem, lm)
        .configure(|s| s.param(x0).max_iters(200))
        .run()
        .unwrap();
    (
        res.state.get_best_param().unwrap().clone(),
        res.state.get_best_cost(),
        res.state.get_iter(),
    )
}

#[test]
fn recovers_an_exponential_decay_from_far_away() {
    let truth = [3.0, 0.8, 0.5];
    let upper = vec![10.0, 10.0, 10.0];
    let (p, cost) = solve(
        Decay::new(truth, upper),
        vec![1.0, 3.0, -1.0],
        vec![-10.0, 0.0, -10.0],
    );
    for i in 0..3 {
        assert!(
            (p[i] - truth[i]).abs() < 1e-6,
            "p[{i}] = {} vs {}",
            p[i],
            truth[i]
        );
    }
    assert!(cost < 1e-12, "cost {cost}");
}

#[test]
fn bounds_are_respected() {
    // The true rate 0.8 lies above the upper bound 0.5: the answer sits on the bound.
    let truth = [3.0, 0.8, 0.5];
    let upper = vec![10.0, 0.5, 10.0];
    let (p, _) = solve(
        Decay::new(truth, upper.clone()),
        vec![1.0, 0.1, 0.0],
        vec![-10.0, 0.0, -10.0],
    );
    assert!(p[1] <= 0.5 && (p[1] - 0.5).abs() < 1e-9, "rate {}", p[1]);
    assert!(p.iter().zip(&upper).all(|(v, u)| v <= u));
}

#[test]
fn jacobian_does_not_depend_on_the_thread_count() {
    let d = Decay::new([3.0, 0.8, 0.5], vec![10.0; 3]);
    let p = vec![2.0, 1.0, 0.1];
    let j_with = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| d.jacobian(&p).unwrap())
    };
    let (a, b) = (j_with(1), j_with(2));
    for k in 0..a.nrows() {
        for i in 0..a.ncols() {
            assert_eq!(a[(k, i)].to_bits(), b[(k, i)].to_bits());
        }
    }
}

/// On a linear problem `r = J x − b` the Gauss–Newton model is exact: the decrement at any
/// point is the cost there less the least-squares minimum, and with one parameter pressed
/// against its bound it is the gain of the others alone.
#[test]
fn gauss_newton_decrement_is_the_remaining_gain_of_a_linear_problem() {
    use faer::linalg::solvers::Solve;
    use sandvib_ident::lm::gauss_newton_decrement;
    // Columns 1, t and t² at ten points; b from x = (1, −2, 0.5) plus a deterministic wiggle,
    // so the minimum cost is not zero.
    let t: Vec<f64> = (0..10).map(|i| i as f64 * 0.3).collect();
    let j = Mat::<f64>::from_fn(10, 3, |k, c| t[k].powi(c as i32));
    let b: Vec<f64> = t
        .iter()
        .enumerate()
        .map(|(k, t)| 1.0 - 2.0 * t + 0.5 * t * t + 0.01 * (k as f64 * 1.7).sin())
        .collect();
    let cost = |x: &[f64]| -> f64 {
        0.5 * (0..10)
            .map(|k| ((0..3).map(|c| j[(k, c)] * x[c]).sum::<f64>() - b[k]).powi(2))
            .sum::<f64>()
    };
    let res = |x: &[f64]| -> Vec<f64> {
        (0..10)
            .map(|k| (0..3).map(|c| j[(k, c)] * x[c]).sum::<f64>() - b[k])
            .collect()
    };
    let wide = (vec![-1e3; 3], vec![1e3; 3]);
    let x = [3.0, 1.0, -1.0];
    let d = gauss_newton_decrement(&x, &res(&x), &j, &wide.0, &wide.1);
    // The minimum by the normal equations.
    let jtj = j.transpose() * &j;
    let rv = Mat::<f64>::from_fn(10, 1, |k, _| b[k]);
    let xs = jtj
        .llt(faer::Side::Lower)
        .unwrap()
        .solve(&(j.transpose() * &rv));
    let xs: Vec<f64> = (0..3).map(|c| xs[(c, 0)]).collect();
    let want = cost(&x) - cost(&xs);
    assert!(
        (d - want).abs() < 1e-9 * want,
        "decrement {d}, remaining gain {want}"
    );
    assert!(gauss_newton_decrement(&xs, &res(&xs), &j, &wide.0, &wide.1) < 1e-20);

    // x₀ held at a lower bound of 3 (the minimum wants it near 1, so the gradient pushes it
    // out of the box): the gain is that of x₁, x₂ with x₀ = 3.
    let lower = vec![3.0, -1e3, -1e3];
    assert!(
        res(&x).iter().sum::<f64>() > 0.0,
        "∂cost/∂x₀ must push x₀ below 3"
    );
    let d_held = gauss_newton_decrement(&x, &res(&x), &j, &lower, &wide.1);
    let j12 = Mat::<f64>::from_fn(10, 2, |k, c| j[(k, c + 1)]);
    let b12 = Mat::<f64>::from_fn(10, 1, |k, _| b[k] - 3.0 * j[(k, 0)]);
    let x12 = (j12.transpose() * &j12)
        .llt(faer::Side::Lower)
        .unwrap()
        .solve(&(j12.transpose() * &b12));
    let want_held = cost(&x) - cost(&[3.0, x12[(0, 0)], x12[(1, 0)]]);
    assert!(
        (d_held - want_held).abs() < 1e-9 * want_held && d_held < want,
        "held decrement {d_held}, remaining gain {want_held} (free {want})"
    );
}

/// Rosenbrock's valley as least squares, `r = (10 (y − x²), 1 − x)`: a curved valley where
/// plain Levenberg–Marquardt creeps.
struct Valley;

impl Operator for Valley {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    fn apply(&self, p: &Vec<f64>) -> Result<Vec<f64>, Error> {
        Ok(vec![10.0 * (p[1] - p[0] * p[0]), 1.0 - p[0]])
    }
}

impl Jacobian for Valley {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, p: &Vec<f64>) -> Result<Mat<f64>, Error> {
        let j = [[-20.0 * p[0], 10.0], [-1.0, 0.0]];
        Ok(Mat::from_fn(2, 2, |k, i| j[k][i]))
    }
}

impl sandvib_ident::lm::WorkingResiduals for Valley {}

/// From Rosenbrock's start (−1.2, 1): 34 iterations plain, 30 with the acceleration
/// (2026-12-17).
#[test]
fn geodesic_acceleration_follows_a_curved_valley() {
    let bounds = || (vec![-5.0; 2], vec![5.0; 2]);
    let (lo, hi) = bounds();
    let (p, _, plain) = run(Valley, LevenbergMarquardt::new(lo, hi), vec![-1.2, 1.0]);
    assert!(
        (p[0] - 1.0).abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-6,
        "{p:?}"
    );
    let (lo, hi) = bounds();
    let mut lm = LevenbergMarquardt::new(lo, hi);
    lm.geodesic = 0.1;
    let (p, _, accelerated) = run(Valley, lm, vec![-1.2, 1.0]);
    assert!(
        (p[0] - 1.0).abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-6,
        "{p:?}"
    );
    assert!(
        accelerated < plain,
        "{accelerated} iterations with the acceleration, {plain} without"
    );
}

/// The variance of Gaussian samples by maximum likelihood, in the prediction-error fit's
/// residuals `y/σ` and `√ln(σ²/R)` (their squares sum to the negative log-likelihood up to a
/// constant), parameter `ln σ`. With `fisher` the Jacobian and working residuals are those
/// of Fisher scoring (rows `∂y/σ = 0` and `∂ln σ²/√2`, working residuals `y/σ` and
/// `(1 − y²/σ²)/√2`); without, plain Gauss–Newton on the residuals.
struct Variance {
    y: Vec<f64>,
    r: f64,
    fisher: bool,
}

impl Operator for Variance {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    fn apply(&self, p: &Vec<f64>) -> Result<Vec<f64>, Error> {
        let s = (2.0 * p[0]).exp();
        let mut r: Vec<f64> = self.y.iter().map(|y| y / s.sqrt()).collect();
        r.extend(self.y.iter().map(|_| (s / self.r).ln().max(0.0).sqrt()));
        Ok(r)
    }
}

impl Jacobian for Variance {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, p: &Vec<f64>) -> Result<Mat<f64>, Error> {
        let n = self.y.len();
        if self.fisher {
            return Ok(Mat::from_fn(2 * n, 1, |k, _| {
                if k < n { 0.0 } else { std::f64::consts::SQRT_2 }
            }));
        }
        let r0 = self.apply(p)?;
        fd_jacobian(&|x: &[f64]| self.apply(&x.to_vec()), p, &r0, &[10.0], 1e-7)
    }
}

impl sandvib_ident::lm::WorkingResiduals for Variance {
    fn working(&self, r: &[f64]) -> Option<Vec<f64>> {
        if !self.fisher {
            return None;
        }
        let n = self.y.len();
        let mut w = r.to_vec();
        for k in 0..n {
            w[n + k] = (1.0 - r[k] * r[k]) / std::f64::consts::SQRT_2;
        }
        Some(w)
    }
}

/// From σ = 2: 5 iterations by Fisher scoring, 12 by Gauss–Newton (2026-12-17).
#[test]
fn fisher_scoring_finds_a_variance_where_gauss_newton_creeps() {
    // Twenty deterministic samples, mean square 1.0 exactly after scaling; R well below it.
    let raw: Vec<f64> = (0..20).map(|k| (k as f64 * 2.3).sin() + 0.1).collect();
    let ms = raw.iter().map(|v| v * v).sum::<f64>() / raw.len() as f64;
    let y: Vec<f64> = raw.iter().map(|v| v / ms.sqrt()).collect();
    let fit = |fisher: bool| {
        let mut lm = LevenbergMarquardt::new(vec![-10.0], vec![10.0]);
        lm.decrement_tol = 1e-10;
        let (p, _, iterations) = run(
            Variance {
                y: y.clone(),
                r: 0.5,
                fisher,
            },
            lm,
            vec![2.0_f64.ln()],
        );
        (iterations, p)
    };
    // The maximum-likelihood σ² is the mean square, 1.
    let (scoring, p) = fit(true);
    assert!(p[0].abs() < 1e-6, "ln σ = {}", p[0]);
    let (gauss_newton, p) = fit(false);
    assert!(p[0].abs() < 1e-4, "ln σ = {}", p[0]);
    assert!(
        scoring < gauss_newton,
        "{scoring} iterations by Fisher scoring, {gauss_newton} by Gauss–Newton"
    );
}

/// A static sinkage `a0 W + a1` at one load `W`, which the data pin down (weight 100), and a
/// weak pull of `a0` towards 1.5 (weight 0.1), whose sinkage leaves `a1 = −0.5`: the
/// answer holds `a1` at its lower bound 10⁻³ and `a0 = 1 − 10⁻³`. Fitted in the logarithms
/// of both, as the prediction-error fit does, so that the valley `a0 + a1 = 1` is curved.
struct Sinkage;

impl Sinkage {
    fn values(p: &[f64]) -> (f64, f64) {
        (p[0].exp(), p[1].exp())
    }
}

impl Operator for Sinkage {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    fn apply(&self, p: &Vec<f64>) -> Result<Vec<f64>, Error> {
        let (a0, a1) = Sinkage::values(p);
        Ok(vec![100.0 * (a0 + a1 - 1.0), 0.1 * (a0 - 1.5)])
    }
}

impl Jacobian for Sinkage {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, p: &Vec<f64>) -> Result<Mat<f64>, Error> {
        let (a0, a1) = Sinkage::values(p);
        let j = [[100.0 * a0, 100.0 * a1], [0.1 * a0, 0.0]];
        Ok(Mat::from_fn(2, 2, |k, i| j[k][i]))
    }
}

impl sandvib_ident::lm::WorkingResiduals for Sinkage {}

/// From a0 = a1 = 0.5: 126 iterations with every step in the logarithms, 46 with the
/// decreases taken in the parameters themselves (2026-12-18); both end with `a1` on its
/// bound.
#[test]
fn linear_decreases_reach_a_bound_along_a_linear_valley() {
    let bounds = || (vec![1e-3f64.ln(); 2], vec![10f64.ln(); 2]);
    let solve = |linear: bool| {
        let (lo, hi) = bounds();
        let mut lm = LevenbergMarquardt::new(lo, hi);
        lm.decrement_tol = 1e-12;
        if linear {
            lm.linear_decrease = vec![true; 2];
        }
        let (p, _, iterations) = run(Sinkage, lm, vec![0.5f64.ln(); 2]);
        let (a0, a1) = Sinkage::values(&p);
        assert!(
            (a1 - 1e-3).abs() < 1e-12 && (a0 - (1.0 - 1e-3)).abs() < 1e-6,
            "a0 {a0}, a1 {a1} (linear decreases: {linear})"
        );
        iterations
    };
    let (logarithmic, linear) = (solve(false), solve(true));
    assert!(
        linear < logarithmic,
        "{linear} iterations with linear decreases, {logarithmic} in the logarithms"
    );
}

/// A model that returns fewer residuals at a perturbed point than at the base is an error
/// that names the parameter, not an index out of range.
#[test]
fn a_perturbed_point_with_fewer_residuals_is_an_error() {
    let f = |x: &[f64]| -> Result<Vec<f64>, Error> {
        Ok(if x[1] == 2.0 {
            vec![x[0], x[1], 1.0]
        } else {
            vec![x[0], x[1]]
        })
    };
    let x = [1.0, 2.0];
    let r0 = f(&x).unwrap();
    let err = fd_jacobian(&f, &x, &r0, &[10.0, 10.0], 1e-7).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("parameter 1") && msg.contains("2 residuals where the base has 3"),
        "{msg}"
    );
}

/// A linear valley `r = x₀ c₁ + x₁ c₂ − b` with nearly parallel columns (`c₂ = c₁ + 0.05 t`)
/// whose unconstrained minimum `(2, −1)` lies below `x₁`'s lower bound 0. From `(0, 0)` the
/// gradient pushes `x₁` into the box, but the step, which follows the valley, pushes it out:
/// the situation of a0 and a1 at one static load with a1 on its bound. Every trial point's
/// cost is recorded.
struct BoundValley {
    t: Vec<f64>,
    tried: std::sync::Mutex<Vec<f64>>,
}

impl BoundValley {
    fn new() -> Self {
        BoundValley {
            t: (0..30).map(|i| i as f64 * 0.1).collect(),
            tried: std::sync::Mutex::new(Vec::new()),
        }
    }
    fn residuals(&self, x: &[f64]) -> Vec<f64> {
        self.t
            .iter()
            .map(|t| {
                let c2 = 1.0 + 0.05 * t;
                x[0] + x[1] * c2 - (2.0 - c2)
            })
            .collect()
    }
}

impl Operator for BoundValley {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    fn apply(&self, x: &Vec<f64>) -> Result<Vec<f64>, Error> {
        let r = self.residuals(x);
        let cost = sandvib_ident::lm::cost_of(&r);
        self.tried.lock().unwrap().push(cost);
        Ok(r)
    }
}

impl Jacobian for BoundValley {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, _: &Vec<f64>) -> Result<Mat<f64>, Error> {
        Ok(Mat::from_fn(self.t.len(), 2, |k, i| {
            if i == 0 { 1.0 } else { 1.0 + 0.05 * self.t[k] }
        }))
    }
}

impl sandvib_ident::lm::WorkingResiduals for BoundValley {}

/// A parameter on its bound that the step (not only the gradient) pushes out of the box is
/// held, and the step solved over the others: every trial point is downhill, and the
/// decrement counts only the gain that can be had with it held. Before (2026-12-18) the
/// clipped step left the valley, uphill, and was rejected until the damping had grown
/// enough; on open-set run 01 alone that was four trial points in a row.
#[test]
fn a_parameter_the_step_pushes_out_of_the_box_is_held() {
    use sandvib_ident::lm::gauss_newton_decrement;
    let problem = BoundValley::new();
    let (lower, upper) = (vec![-10.0, 0.0], vec![10.0, 10.0]);
    let x = vec![0.0, 0.0];
    let r = problem.residuals(&x);
    let j = problem.jacobian(&x).unwrap();
    let g1: f64 = (0..r.len()).map(|k| j[(k, 1)] * r[k]).sum();
    assert!(g1 < 0.0, "the gradient must push x₁ into the box: {g1}");
    // With x₁ held at 0 the best x₀ is the mean of b = 2 − c₂.
    let b: Vec<f64> = problem.t.iter().map(|t| 1.0 - 0.05 * t).collect();
    let x0_held = b.iter().sum::<f64>() / b.len() as f64;
    let cost_held = sandvib_ident::lm::cost_of(&problem.residuals(&[x0_held, 0.0]));
    let start = sandvib_ident::lm::cost_of(&r);
    let d = gauss_newton_decrement(&x, &r, &j, &lower, &upper);
    assert!(
        (d - (start - cost_held)).abs() < 1e-9 * start,
        "decrement {d}, gain with x₁ held {}",
        start - cost_held
    );

    let mut lm = LevenbergMarquardt::new(lower, upper);
    lm.decrement_tol = 1e-12;
    let res = Executor::new(problem, lm)
        .configure(|s| s.param(x).max_iters(50))
        .run()
        .unwrap();
    let best = res.state.get_best_param().unwrap();
    assert!(
        (best[0] - x0_held).abs() < 1e-9 && best[1] == 0.0,
        "ended at {best:?}, the constrained minimum is ({x0_held}, 0)"
    );
    let tried = res.problem.problem.unwrap().tried.into_inner().unwrap();
    for w in tried.windows(2) {
        assert!(
            w[1] <= w[0] + 1e-12,
            "a trial point went uphill: costs {tried:?}"
        );
    }
}
