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
