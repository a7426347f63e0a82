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

/// Runs the solver from `x0` within the bounds and returns the best parameters.
fn solve(problem: Decay, x0: Vec<f64>, lower: Vec<f64>) -> (Vec<f64>, f64) {
    let upper = problem.upper.clone();
    let res = Executor::new(problem, LevenbergMarquardt::new(lower, upper))
        .configure(|s| s.param(x0).max_iters(200))
        .run()
        .unwrap();
    (
        res.state.get_best_param().unwrap().clone(),
        res.state.get_best_cost(),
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
