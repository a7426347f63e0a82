//! A bounded Levenberg–Marquardt least-squares solver as an argmin [`Solver`].
//!
//! argmin has no Levenberg–Marquardt and no bounds (PITFALLS). This one minimizes
//! `½‖r(x)‖²` for an operator that gives the residuals `r` and their Jacobian `J`: each
//! iteration solves `(JᵀJ + λ D) δ = −Jᵀr` (D the diagonal of JᵀJ, Marquardt's scaling) by
//! a faer Cholesky factorization over the parameters not held at a bound (one at a bound that
//! the descent direction or the solved step pushes out of the box is held, `solve_free`),
//! projects `x + δ` onto the box of
//! bounds (or, where that would turn the step uphill, shortens it to the first bound), and
//! accepts the step when the cost falls, adapting λ by the gain ratio (Nielsen's update).
//! Optionally each step adds the geodesic acceleration ([`LevenbergMarquardt::geodesic`]),
//! and a coordinate that is the logarithm of a parameter that may be zero is lowered in the
//! parameter itself ([`LevenbergMarquardt::linear_decrease`]).
//! It runs under argmin's `Executor`, so observers, iteration limits and timeouts apply as
//! to any solver.
//!
//! A problem may give the solver's linear model working residuals `w` instead of `r`
//! ([`WorkingResiduals`]): the model is then `½‖w + J δ‖²`, so that `Jᵀw` is the gradient
//! and `JᵀJ` the curvature, while steps are still accepted on the cost `½‖r‖²`. That is
//! how a likelihood whose residuals include variance terms gets Fisher scoring.

use crate::error::{IdentError, LmError};
use crate::settings::{Progress, ProgressFn};
use argmin::core::observers::{Observe, ObserverMode};
use argmin::core::{
    Error, Executor, IterState, Jacobian, KV, Operator, Problem, Solver, State, TerminationReason,
    TerminationStatus,
};
use faer::Mat;
use faer::linalg::solvers::Solve;

/// The argmin state this solver uses: parameters and residuals as `Vec<f64>`, the Jacobian
/// as a faer matrix (rows = residuals).
pub type LmState = IterState<Vec<f64>, (), Mat<f64>, (), Vec<f64>, f64>;

/// Solver settings and the damping it carries between iterations.
#[derive(Debug, Clone)]
pub struct LevenbergMarquardt {
    /// Lower and upper bound of every parameter.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Stop when the relative cost decrease of an accepted step is below this.
    pub ftol: f64,
    /// Stop when the step is below this relative to the parameters.
    pub xtol: f64,
    /// Stop when the Gauss–Newton model predicts that the cost can fall by less than this
    /// (absolute) from the current point, over the parameters that are not held at a bound
    /// ([`gauss_newton_decrement`]). Zero (the default) turns the test off. For a cost that
    /// is a negative log-likelihood, a remaining decrease `δ` puts the optimum within
    /// `√(2δ)` standard errors of the current point.
    pub decrement_tol: f64,
    /// Add the geodesic acceleration to the steps (Transtrum and Sethna, 2012): the second
    /// derivative of the model along the step, from one more evaluation at this fraction of
    /// it, bends the step along a curved valley of the cost. A step after one whose
    /// acceleration was of no use goes without. Zero (the default) turns it off.
    pub geodesic: f64,
    /// Coordinates that are the logarithm of a parameter `p` that may be zero (empty:
    /// none). A step `δ < 0` in one is solved in the coordinate, where the damping and the
    /// scale suit a positive parameter, but taken in `p` itself: `p ← p (1 + δ)`, so the
    /// coordinate moves by `ln(1 + δ)`, to its lower bound where `1 + δ ≤ 0`, and the step
    /// is judged by the linear model in `p`. A step up stays `p ← p e^δ`.
    ///
    /// Why: the model of a parameter whose best value is at zero, or below its lower bound,
    /// is linear in `p`, and in log steps `p` approaches the bound by a factor of at most
    /// about e per iteration; and a relation linear in the parameters, such as a static
    /// sinkage `a0 F_z + a1` that one load cannot split, is a straight valley in them and a
    /// curved one in their logarithms. Open-set run 01 alone (a1 to its lower bound): 29
    /// iterations in log steps, 9 so. Upward steps taken the same way cost iterations on
    /// generated test days, whose start has f0 at half its value (`examples/coverage`, ten
    /// days: 196 iterations against 162; with only the downward steps so, 164).
    pub linear_decrease: Vec<bool>,
    lambda: f64,
    nu: f64,
    last_rel_decrease: f64,
    last_step: f64,
    last_decrement: f64,
    /// The last acceleration computed was of no use: the next iteration goes without one
    /// ([`LevenbergMarquardt::geodesic`]).
    skip_acceleration: bool,
}

impl LevenbergMarquardt {
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Self {
        LevenbergMarquardt {
            lower,
            upper,
            ftol: 1e-10,
            xtol: 1e-10,
            decrement_tol: 0.0,
            geodesic: 0.0,
            linear_decrease: Vec::new(),
            lambda: 1e-3,
            nu: 2.0,
            last_rel_decrease: f64::INFINITY,
            last_step: f64::INFINITY,
            last_decrement: f64::INFINITY,
            skip_acceleration: false,
        }
    }

    /// The geodesic acceleration `a = −(JᵀJ + λD)⁻¹ Jᵀ r_vv` for the velocity `v`, with
    /// `r_vv ≈ (2/h) ((r(x + h v) − r(x))/h − J v)`; `None` when `x + h v` leaves the box
    /// or its evaluation fails.
    fn acceleration<O: Operator<Param = Vec<f64>, Output = Vec<f64>> + WorkingResiduals>(
        &self,
        problem: &mut Problem<O>,
        at: &At<'_>,
        v: &[f64],
        damped: &Damped<'_>,
    ) -> Option<Vec<f64>> {
        let At { x, r, j } = *at;
        let Damped { free, llt } = *damped;
        let h = self.geodesic;
        let xh: Vec<f64> = (0..x.len())
            .map(|i| self.advance(i, x[i], h * v[i]))
            .collect();
        if xh
            .iter()
            .enumerate()
            .any(|(i, v)| *v < self.lower[i] || *v > self.upper[i])
        {
            return None;
        }
        let rh = problem.apply(&xh).ok()?;
        if rh.len() != r.len() {
            return None;
        }
        let moved = problem.problem.as_ref()?.model_change(r, &rh);
        let n = x.len();
        let rvv = Mat::<f64>::from_fn(r.len(), 1, |k, _| {
            let jv: f64 = (0..n).map(|i| j[(k, i)] * v[i]).sum();
            2.0 / h * (moved[k] / h - jv)
        });
        let rhs = j.transpose() * &rvv;
        let neg = Mat::<f64>::from_fn(free.len(), 1, |p, _| -rhs[(free[p], 0)]);
        let sol = llt.solve(&neg);
        let mut acc = vec![0.0; n];
        for (p, &i) in free.iter().enumerate() {
            acc[i] = sol[(p, 0)];
        }
        acc.iter().all(|a| a.is_finite()).then_some(acc)
    }

    /// The decrease of the quadratic model `½‖w + J δ‖²` from `½‖w‖²` for the step `δ`.
    fn model_decrease(&self, w: &[f64], j: &Mat<f64>, step: &[f64]) -> f64 {
        let n = step.len();
        let moved: Vec<f64> = (0..w.len())
            .map(|k| w[k] + (0..n).map(|i| j[(k, i)] * step[i]).sum::<f64>())
            .collect();
        cost_of(w) - cost_of(&moved)
    }

    /// Whether a step `s` in coordinate `i` is taken in the parameter itself
    /// ([`LevenbergMarquardt::linear_decrease`]).
    fn in_parameter(&self, i: usize, s: f64) -> bool {
        s < 0.0 && self.linear_decrease.get(i).copied().unwrap_or(false)
    }

    /// Coordinate `i` at `x` after the step `s`, not yet projected onto the box.
    fn advance(&self, i: usize, x: f64, s: f64) -> f64 {
        if !self.in_parameter(i, s) {
            x + s
        } else if s > -1.0 {
            x + s.ln_1p()
        } else {
            self.lower[i]
        }
    }

    /// The step of the linear model that moved coordinate `i` by `dx`: `dx`, or the
    /// relative change of the parameter `e^dx − 1` where the step is taken in it.
    fn model_coordinate(&self, i: usize, dx: f64) -> f64 {
        if self.in_parameter(i, dx) {
            dx.exp_m1()
        } else {
            dx
        }
    }

    /// The fraction `t` of the step `s` from `x` at which coordinate `i` reaches `bound`.
    fn fraction_to(&self, i: usize, x: f64, s: f64, bound: f64) -> f64 {
        self.model_coordinate(i, bound - x) / s
    }

    fn project(&self, x: &mut [f64]) {
        for (i, v) in x.iter_mut().enumerate() {
            *v = v.clamp(self.lower[i], self.upper[i]);
        }
    }
}

/// The point a step starts from: parameters, residuals and their Jacobian.
#[derive(Clone, Copy)]
struct At<'a> {
    x: &'a [f64],
    r: &'a [f64],
    j: &'a Mat<f64>,
}

/// The damped normal equations a step was solved from, over the free parameters.
#[derive(Clone, Copy)]
struct Damped<'a> {
    free: &'a [usize],
    llt: &'a faer::linalg::solvers::Llt<f64>,
}

/// What the solver's linear model works on: by default the residuals themselves
/// (Gauss–Newton). A problem whose Jacobian is not `∂r` but the rows of another quadratic
/// model of the same cost (such as the Fisher information of a likelihood) returns the
/// matching working residuals `w`: `Jᵀw` must be the gradient of `½‖r‖²`.
pub trait WorkingResiduals {
    /// The working residuals at residuals `r` (`None`: `r` itself).
    fn working(&self, _r: &[f64]) -> Option<Vec<f64>> {
        None
    }

    /// How far the model's coordinates moved from residuals `r` to `r_new`, in the
    /// coordinates whose derivative the Jacobian is at `r`'s point (by default the
    /// residuals: `r_new − r`). The geodesic acceleration takes its second derivative from
    /// it.
    fn model_change(&self, r: &[f64], r_new: &[f64]) -> Vec<f64> {
        r_new.iter().zip(r).map(|(a, b)| a - b).collect()
    }
}

/// The least-squares cost `½‖r‖²` (for the prediction-error fit, the negative
/// log-likelihood up to a constant).
pub fn cost_of(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

impl<O> Solver<O, LmState> for LevenbergMarquardt
where
    O: Operator<Param = Vec<f64>, Output = Vec<f64>>
        + Jacobian<Param = Vec<f64>, Jacobian = Mat<f64>>
        + WorkingResiduals,
{
    fn name(&self) -> &str {
        "Levenberg-Marquardt (bounded)"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        mut state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let mut x = state.take_param().ok_or(LmError::NoStart)?;
        if x.len() != self.lower.len() || x.len() != self.upper.len() {
            return Err(LmError::Bounds {
                params: x.len(),
                lower: self.lower.len(),
                upper: self.upper.len(),
            }
            .into());
        }
        self.project(&mut x);
        self.skip_acceleration = false;
        let r = problem.apply(&x)?;
        let j = problem.jacobian(&x)?;
        let cost = cost_of(&r);
        if self.decrement_tol > 0.0 {
            let w = working(problem, &r);
            self.last_decrement = gauss_newton_decrement(&x, &w, &j, &self.lower, &self.upper);
        }
        Ok((state.param(x).residuals(r).jacobian(j).cost(cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        mut state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let x = state.take_param().ok_or(LmError::State("parameters"))?;
        let r = state.take_residuals().ok_or(LmError::State("residuals"))?;
        let j = state.take_jacobian().ok_or(LmError::State("Jacobian"))?;
        let cost = state.get_cost();
        let n = x.len();
        let w = working(problem, &r);
        let jtj = j.transpose() * &j;
        let rv = Mat::<f64>::from_fn(w.len(), 1, |i, _| w[i]);
        let g = j.transpose() * &rv;
        // A parameter at a bound that the step pushes further out is held: the step is
        // solved over the others, the same parameters the decrement test counts.
        let Some(solved) = solve_free(&x, &jtj, &g, &self.lower, &self.upper, self.lambda) else {
            // Not positive definite at this λ: damp harder and try again next iteration.
            self.lambda *= self.nu;
            self.nu *= 2.0;
            return Ok((state.param(x).residuals(r).jacobian(j).cost(cost), None));
        };
        let Solved { free, llt, delta } = solved;
        if free.is_empty() {
            // Every parameter is held: nothing can move, whichever test is on.
            self.last_decrement = 0.0;
            self.last_step = 0.0;
            return Ok((state.param(x).residuals(r).jacobian(j).cost(cost), None));
        }
        let mut v = vec![0.0; n];
        for (p, &i) in free.iter().enumerate() {
            v[i] = delta[p];
        }
        // The quadratic model's decrease is judged on the velocity alone: the acceleration
        // follows the curvature that the model does not have.
        let velocity = v.clone();
        let at = At {
            x: &x,
            r: &r,
            j: &j,
        };
        let damped = Damped {
            free: &free,
            llt: &llt,
        };
        // An acceleration over Transtrum's bound (the quadratic model is not to be trusted
        // that far, as far from the optimum) or under 2 % of the velocity (the valley is
        // straight there) is of no use, and the next one mostly is not either: that
        // iteration goes without it, the one after it tries again. It saved 8 of the sample
        // fit's 175 filter passes, 6 of the open set's 162 and 21 of run 01's 285 (34 → 31
        // iterations), the optimum the same within the stopping test; a threshold of 10 %
        // saved as much on the two and less on run 01 (272), 30 % made run 01 take 50
        // iterations.
        let skip = std::mem::take(&mut self.skip_acceleration);
        if self.geodesic > 0.0
            && !skip
            && let Some(acc) = self.acceleration(problem, &at, &v, &damped)
        {
            let norm = |u: &[f64]| u.iter().map(|a| a * a).sum::<f64>().sqrt();
            // Transtrum's bound: an acceleration larger than this share of the velocity
            // means the quadratic model is not to be trusted that far.
            let ratio = 2.0 * norm(&acc) / norm(&v);
            if ratio <= 0.75 {
                for (vi, ai) in v.iter_mut().zip(&acc) {
                    *vi += 0.5 * ai;
                }
            }
            self.skip_acceleration = !(0.02..=0.75).contains(&ratio);
        }
        // Into the box: each coordinate clipped to its bound; when that turns the step
        // uphill in the quadratic model, the whole step is instead shortened to the first
        // bound it meets, which it then meets exactly, so that the next iteration holds that
        // parameter (run 01 of the open set alone: three steps rejected in a row as a1
        // reached its bound, before this; 43 iterations then, 34 now).
        let mut x_new: Vec<f64> = (0..n).map(|i| self.advance(i, x[i], v[i])).collect();
        self.project(&mut x_new);
        let model_step: Vec<f64> = (0..n)
            .map(|i| {
                let moved = self.advance(i, x[i], velocity[i]);
                self.model_coordinate(i, moved.clamp(self.lower[i], self.upper[i]) - x[i])
            })
            .collect();
        let mut predicted = self.model_decrease(&w, &j, &model_step);
        if predicted <= 0.0 {
            // A parameter already at a bound that the step would push out stays there.
            for i in 0..n {
                if (x[i] <= self.lower[i] && v[i] < 0.0) || (x[i] >= self.upper[i] && v[i] > 0.0) {
                    v[i] = 0.0;
                }
            }
            let mut t = 1.0;
            let mut hit = None;
            for i in 0..n {
                let bound = if v[i] < 0.0 {
                    self.lower[i]
                } else {
                    self.upper[i]
                };
                if v[i] != 0.0 {
                    let ti = self.fraction_to(i, x[i], v[i], bound);
                    if ti < t {
                        t = ti.max(0.0);
                        hit = Some((i, bound));
                    }
                }
            }
            x_new = (0..n).map(|i| self.advance(i, x[i], t * v[i])).collect();
            if let Some((i, bound)) = hit {
                x_new[i] = bound;
            }
            self.project(&mut x_new);
            let model_step: Vec<f64> = (0..n)
                .map(|i| if v[i] == 0.0 { 0.0 } else { t * velocity[i] })
                .collect();
            predicted = self.model_decrease(&w, &j, &model_step);
        }
        let step: Vec<f64> = (0..n).map(|i| x_new[i] - x[i]).collect();
        // A trial point whose simulation fails (diverges) is a rejected step, not the end of
        // the fit: the damping grows and the step shrinks back towards where it worked.
        let r_new = problem.apply(&x_new).unwrap_or_default();
        let cost_new = if r_new.len() == r.len() {
            cost_of(&r_new)
        } else {
            f64::INFINITY
        };
        let rho = if predicted > 0.0 {
            (cost - cost_new) / predicted
        } else {
            -1.0
        };
        let xnorm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        self.last_step = step.iter().map(|v| v * v).sum::<f64>().sqrt() / (xnorm + 1e-12);
        let kv = argmin::kv!("lambda" => self.lambda; "rho" => rho; "step" => self.last_step;);
        if cost_new.is_finite() && rho > 1e-4 {
            self.last_rel_decrease = (cost - cost_new) / cost.max(f64::MIN_POSITIVE);
            self.lambda *= (1.0 / 3.0f64).max(1.0 - (2.0 * rho - 1.0).powi(3));
            self.nu = 2.0;
            let j_new = problem.jacobian(&x_new)?;
            if self.decrement_tol > 0.0 {
                let w_new = working(problem, &r_new);
                self.last_decrement =
                    gauss_newton_decrement(&x_new, &w_new, &j_new, &self.lower, &self.upper);
            }
            Ok((
                state
                    .param(x_new)
                    .residuals(r_new)
                    .jacobian(j_new)
                    .cost(cost_new),
                Some(kv),
            ))
        } else {
            self.lambda *= self.nu;
            self.nu *= 2.0;
            Ok((state.param(x).residuals(r).jacobian(j).cost(cost), Some(kv)))
        }
    }

    fn terminate(&mut self, _state: &LmState) -> TerminationStatus {
        if self.last_rel_decrease < self.ftol
            || self.last_step < self.xtol
            || self.last_decrement < self.decrement_tol
        {
            return TerminationStatus::Terminated(TerminationReason::SolverConverged);
        }
        if self.lambda > 1e16 {
            return TerminationStatus::Terminated(TerminationReason::SolverExit(
                "damping grew without a cost decrease".into(),
            ));
        }
        TerminationStatus::NotTerminated
    }
}

/// A step solved over the parameters free to move, with the factorization it was solved by.
struct Solved {
    free: Vec<usize>,
    llt: faer::linalg::solvers::Llt<f64>,
    delta: Vec<f64>,
}

/// The step `δ = −(JᵀJ + λD)⁻¹ g` over the parameters free to move at `x`: first all but
/// those at a bound whose descent direction `−g` points out of the box; then, as long as
/// the solved step pushes a parameter at a bound out of the box, that one is held too and
/// the step solved again over the rest. `None` when the damped matrix is not positive
/// definite; `free` empty when every parameter is held.
///
/// Why the second rule: where two parameters lie along a valley (a0 and a1 at one static
/// load, correlated at −0.99), the gradient of one at its bound can point into the box while
/// the step, which moves both along the valley, points out. The step clipped at the bound
/// then leaves the valley: on open-set run 01 alone four trial points in a row (iterations
/// 7–10) were uphill by 2 … 2700 in the quadratic model itself and were rejected, each a
/// filter pass, the damping growing 60-fold; and the decrement test kept counting the gain
/// of the step that could not be taken (0.51, where 0.01 stops).
fn solve_free(
    x: &[f64],
    jtj: &Mat<f64>,
    g: &Mat<f64>,
    lower: &[f64],
    upper: &[f64],
    lambda: f64,
) -> Option<Solved> {
    // Whether moving coordinate `i` by `d` leaves the box from a bound it is on.
    let pushes_out =
        |i: usize, d: f64| (x[i] <= lower[i] && d < 0.0) || (x[i] >= upper[i] && d > 0.0);
    let mut free: Vec<usize> = (0..x.len())
        .filter(|&i| !pushes_out(i, -g[(i, 0)]))
        .collect();
    loop {
        let m = free.len();
        let mut a = Mat::<f64>::from_fn(m, m, |p, q| jtj[(free[p], free[q])]);
        if lambda > 0.0 {
            for (p, &i) in free.iter().enumerate() {
                // Marquardt's scaling, floored so that a parameter the data do not see
                // still moves.
                a[(p, p)] += lambda * jtj[(i, i)].max(1e-12);
            }
        }
        let neg_g = Mat::<f64>::from_fn(m, 1, |p, _| -g[(free[p], 0)]);
        let llt = a.llt(faer::Side::Lower).ok()?;
        let sol = llt.solve(&neg_g);
        let delta: Vec<f64> = (0..m).map(|p| sol[(p, 0)]).collect();
        let kept: Vec<usize> = free
            .iter()
            .zip(&delta)
            .filter(|&(&i, &d)| !pushes_out(i, d))
            .map(|(&i, _)| i)
            .collect();
        if kept.len() == m {
            return Some(Solved { free, llt, delta });
        }
        free = kept;
    }
}

/// The problem's working residuals at `r` ([`WorkingResiduals`]), or `r`.
fn working<O: WorkingResiduals>(problem: &Problem<O>, r: &[f64]) -> Vec<f64> {
    problem
        .problem
        .as_ref()
        .and_then(|p| p.working(r))
        .unwrap_or_else(|| r.to_vec())
}

/// The decrease of `½‖r‖²` that the full Gauss–Newton step from `x` predicts,
/// `½ gᵀ (JᵀJ)⁻¹ g` with `g = Jᵀr` (`r` the working residuals, [`WorkingResiduals`]), over
/// the parameters free to move: one at a bound whose descent direction `−g` points out of
/// the box, or that the step itself pushes out, is held (`solve_free`). Infinite when
/// `JᵀJ` over the free parameters is singular (the model cannot say how far the optimum
/// is).
pub fn gauss_newton_decrement(
    x: &[f64],
    r: &[f64],
    j: &Mat<f64>,
    lower: &[f64],
    upper: &[f64],
) -> f64 {
    let rv = Mat::<f64>::from_fn(r.len(), 1, |i, _| r[i]);
    let g = j.transpose() * &rv;
    let jtj = j.transpose() * j;
    match solve_free(x, &jtj, &g, lower, upper, 0.0) {
        Some(Solved { free, delta, .. }) => {
            -0.5 * free
                .iter()
                .zip(&delta)
                .map(|(&i, d)| g[(i, 0)] * d)
                .sum::<f64>()
        }
        None => f64::INFINITY,
    }
}

/// The residuals a problem evaluated last, so that the forward-difference Jacobian the
/// solver asks for right after them at the same point reuses them as its base. Shared by
/// every problem type that implements argmin's `Operator` and `Jacobian` by differences.
#[derive(Debug, Default)]
pub struct ResidualCache(std::sync::Mutex<Option<(Vec<f64>, Vec<f64>)>>);

impl ResidualCache {
    /// `f(z)`, remembered as the base of a Jacobian at `z`.
    pub fn residuals<F>(&self, z: &[f64], f: F) -> Result<Vec<f64>, Error>
    where
        F: Fn(&[f64]) -> Result<Vec<f64>, Error>,
    {
        let r = f(z)?;
        *self.0.lock().expect("no panic holds this lock") = Some((z.to_vec(), r.clone()));
        Ok(r)
    }

    /// The residuals at `z` as the base of a Jacobian: the remembered ones when they are
    /// for `z`, else `f(z)`, then remembered.
    pub fn base<F>(&self, z: &[f64], f: F) -> Result<Vec<f64>, Error>
    where
        F: Fn(&[f64]) -> Result<Vec<f64>, Error>,
    {
        let cached = match &*self.0.lock().expect("no panic holds this lock") {
            Some((zc, r)) if zc == z => Some(r.clone()),
            _ => None,
        };
        match cached {
            Some(r) => Ok(r),
            None => self.residuals(z, f),
        }
    }

    /// The forward-difference Jacobian of `f` at `z` ([`fd_jacobian`]), with the cached
    /// residuals as its base when they are for `z`. The perturbed points do not replace the
    /// cache.
    pub fn jacobian<F>(&self, z: &[f64], f: &F, upper: &[f64]) -> Result<Mat<f64>, Error>
    where
        F: Fn(&[f64]) -> Result<Vec<f64>, Error> + Sync,
    {
        let r0 = self.base(z, f)?;
        fd_jacobian(f, z, &r0, upper, 1e-5)
    }
}

/// Forward-difference Jacobian of `f` at `x`, columns evaluated in parallel with rayon.
/// The step of parameter i is `h_rel · max(|x_i|, 1)`, taken backwards at an upper bound so
/// that no evaluation leaves the box. Column order is fixed, so the result does not depend
/// on the number of threads.
pub fn fd_jacobian<F>(
    f: &F,
    x: &[f64],
    r0: &[f64],
    upper: &[f64],
    h_rel: f64,
) -> Result<Mat<f64>, Error>
where
    F: Fn(&[f64]) -> Result<Vec<f64>, Error> + Sync,
{
    use rayon::prelude::*;
    let cols: Vec<Vec<f64>> = (0..x.len())
        .into_par_iter()
        .map(|i| {
            let mut h = h_rel * x[i].abs().max(1.0);
            if x[i] + h > upper[i] {
                h = -h;
            }
            let mut xp = x.to_vec();
            xp[i] += h;
            let r = f(&xp)?;
            if r.len() != r0.len() {
                return Err(LmError::Residuals {
                    index: i,
                    step: h,
                    got: r.len(),
                    base: r0.len(),
                }
                .into());
            }
            Ok(r.iter().zip(r0).map(|(a, b)| (a - b) / h).collect())
        })
        .collect::<Result<_, Error>>()?;
    Ok(Mat::from_fn(r0.len(), x.len(), |k, i| cols[i][k]))
}
/// Passes argmin's per-iteration state to a [`ProgressFn`].
pub(crate) struct ProgressObserver {
    pub(crate) start: usize,
    pub(crate) starts: usize,
    pub(crate) stage: &'static str,
    pub(crate) held: Vec<(&'static str, f64)>,
    pub(crate) report: ProgressFn,
}

impl Observe<LmState> for ProgressObserver {
    fn observe_iter(&mut self, state: &LmState, kv: &KV) -> Result<(), Error> {
        (self.report)(&Progress {
            start: self.start,
            starts: self.starts,
            stage: self.stage,
            held: self.held.clone(),
            iteration: state.get_iter(),
            cost: state.get_cost(),
            step: kv
                .get("step")
                .and_then(|v| v.get_float())
                .unwrap_or(f64::NAN),
        });
        Ok(())
    }
}

/// What [`solve`] ends with.
pub(crate) struct Solution<P> {
    /// The best point and its cost.
    pub z: Vec<f64>,
    pub cost: f64,
    pub iterations: u64,
    /// The problem back (for its counters and caches).
    pub problem: P,
    /// The Jacobian the solver holds at `z` (`None` when it ended elsewhere), so that the
    /// uncertainty need not difference the model once more.
    pub jacobian: Option<Mat<f64>>,
}

/// Runs the Levenberg–Marquardt solver on `problem` from `z0` under argmin's executor, with
/// progress when an observer is given.
pub(crate) fn solve<P>(
    problem: P,
    lm: LevenbergMarquardt,
    z0: Vec<f64>,
    max_iters: u64,
    observer: Option<ProgressObserver>,
) -> Result<Solution<P>, IdentError>
where
    P: Operator<Param = Vec<f64>, Output = Vec<f64>>
        + Jacobian<Param = Vec<f64>, Jacobian = Mat<f64>>
        + WorkingResiduals,
{
    let mut exec = Executor::new(problem, lm).configure(|s| s.param(z0).max_iters(max_iters));
    if let Some(obs) = observer {
        exec = exec.add_observer(obs, ObserverMode::Always);
    }
    let mut res = exec.run().map_err(IdentError::from_solver)?;
    let z = res
        .state
        .get_best_param()
        .ok_or(IdentError::NoParameters)?
        .clone();
    // The solver only ever moves to a point of lower cost, so its current point is the best
    // one; the check keeps that an assumption that cannot go wrong silently.
    let jacobian = if res.state.get_param() == Some(&z) {
        res.state.take_jacobian()
    } else {
        None
    };
    let problem = res.problem.problem.ok_or(IdentError::ProblemLost)?;
    Ok(Solution {
        z,
        cost: res.state.get_best_cost(),
        iterations: res.state.get_iter(),
        problem,
        jacobian,
    })
}
