//! A bounded Levenberg–Marquardt least-squares solver as an argmin [`Solver`].
//!
//! argmin has no Levenberg–Marquardt and no bounds (PITFALLS). This one minimizes
//! `½‖r(x)‖²` for an operator that gives the residuals `r` and their Jacobian `J`: each
//! iteration solves `(JᵀJ + λ D) δ = −Jᵀr` (D the diagonal of JᵀJ, Marquardt's scaling) by
//! a faer Cholesky factorization, projects `x + δ` onto the box of bounds, and accepts the
//! step when the cost falls, adapting λ by the gain ratio (Nielsen's update). It runs under
//! argmin's `Executor`, so observers, iteration limits and timeouts apply as to any solver.

use argmin::core::{
    Error, IterState, Jacobian, KV, Operator, Problem, Solver, TerminationReason, TerminationStatus,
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
    lambda: f64,
    nu: f64,
    last_rel_decrease: f64,
    last_step: f64,
    last_decrement: f64,
}

impl LevenbergMarquardt {
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Self {
        LevenbergMarquardt {
            lower,
            upper,
            ftol: 1e-10,
            xtol: 1e-10,
            decrement_tol: 0.0,
            lambda: 1e-3,
            nu: 2.0,
            last_rel_decrease: f64::INFINITY,
            last_step: f64::INFINITY,
            last_decrement: f64::INFINITY,
        }
    }

    fn project(&self, x: &mut [f64]) {
        for (i, v) in x.iter_mut().enumerate() {
            *v = v.clamp(self.lower[i], self.upper[i]);
        }
    }
}

fn cost_of(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

impl<O> Solver<O, LmState> for LevenbergMarquardt
where
    O: Operator<Param = Vec<f64>, Output = Vec<f64>>
        + Jacobian<Param = Vec<f64>, Jacobian = Mat<f64>>,
{
    fn name(&self) -> &str {
        "Levenberg-Marquardt (bounded)"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        mut state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let mut x = state
            .take_param()
            .ok_or_else(|| Error::msg("Levenberg-Marquardt needs an initial parameter vector"))?;
        if x.len() != self.lower.len() || x.len() != self.upper.len() {
            return Err(Error::msg(format!(
                "{} parameters but {} lower and {} upper bounds",
                x.len(),
                self.lower.len(),
                self.upper.len()
            )));
        }
        self.project(&mut x);
        let r = problem.apply(&x)?;
        let j = problem.jacobian(&x)?;
        let cost = cost_of(&r);
        if self.decrement_tol > 0.0 {
            self.last_decrement = gauss_newton_decrement(&x, &r, &j, &self.lower, &self.upper);
        }
        Ok((state.param(x).residuals(r).jacobian(j).cost(cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        mut state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let x = state
            .take_param()
            .ok_or_else(|| Error::msg("no parameters"))?;
        let r = state
            .take_residuals()
            .ok_or_else(|| Error::msg("no residuals"))?;
        let j = state
            .take_jacobian()
            .ok_or_else(|| Error::msg("no Jacobian"))?;
        let cost = state.get_cost();
        let n = x.len();
        let jtj = j.transpose() * &j;
        let rv = Mat::<f64>::from_fn(r.len(), 1, |i, _| r[i]);
        let g = j.transpose() * &rv;
        let mut a = jtj.clone();
        for i in 0..n {
            // Marquardt's scaling, floored so that a parameter the data do not see still moves.
            a[(i, i)] += self.lambda * jtj[(i, i)].max(1e-12);
        }
        let neg_g = Mat::<f64>::from_fn(n, 1, |i, _| -g[(i, 0)]);
        let delta = match a.llt(faer::Side::Lower) {
            Ok(llt) => llt.solve(&neg_g),
            Err(_) => {
                // Not positive definite at this λ: damp harder and try again next iteration.
                self.lambda *= self.nu;
                self.nu *= 2.0;
                return Ok((state.param(x).residuals(r).jacobian(j).cost(cost), None));
            }
        };
        let mut x_new: Vec<f64> = (0..n).map(|i| x[i] + delta[(i, 0)]).collect();
        self.project(&mut x_new);
        let step: Vec<f64> = (0..n).map(|i| x_new[i] - x[i]).collect();
        // Predicted decrease of the quadratic model for the projected step.
        let jd: Vec<f64> = (0..r.len())
            .map(|k| (0..n).map(|i| j[(k, i)] * step[i]).sum())
            .collect();
        let predicted = cost - cost_of(&r.iter().zip(&jd).map(|(a, b)| a + b).collect::<Vec<_>>());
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
                self.last_decrement =
                    gauss_newton_decrement(&x_new, &r_new, &j_new, &self.lower, &self.upper);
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

/// The decrease of `½‖r‖²` that the full Gauss–Newton step from `x` predicts,
/// `½ gᵀ (JᵀJ)⁻¹ g` with `g = Jᵀr`, over the parameters free to move: one at a bound whose
/// descent direction `−g` points out of the box is held. Infinite when `JᵀJ` over the free
/// parameters is singular (the model cannot say how far the optimum is).
pub fn gauss_newton_decrement(
    x: &[f64],
    r: &[f64],
    j: &Mat<f64>,
    lower: &[f64],
    upper: &[f64],
) -> f64 {
    let n = x.len();
    let rv = Mat::<f64>::from_fn(r.len(), 1, |i, _| r[i]);
    let g = j.transpose() * &rv;
    let free: Vec<usize> = (0..n)
        .filter(|&i| {
            let gi = g[(i, 0)];
            !((x[i] <= lower[i] && gi > 0.0) || (x[i] >= upper[i] && gi < 0.0))
        })
        .collect();
    if free.is_empty() {
        return 0.0;
    }
    let jtj = j.transpose() * j;
    let m = free.len();
    let a = Mat::<f64>::from_fn(m, m, |p, q| jtj[(free[p], free[q])]);
    let gf = Mat::<f64>::from_fn(m, 1, |p, _| g[(free[p], 0)]);
    match a.llt(faer::Side::Lower) {
        Ok(llt) => {
            let d = llt.solve(&gf);
            0.5 * (0..m).map(|p| gf[(p, 0)] * d[(p, 0)]).sum::<f64>()
        }
        Err(_) => f64::INFINITY,
    }
}

/// Forward-difference Jacobian of `f` at `x`, columns evaluated in parallel with rayon.
/// The step of parameter i is `h_rel · max(|x_i|, 1)`, taken backwards at an upper bound so
/// that no evaluation leaves the box. Column order is fixed, so the result does not depend
/// on the number of threads.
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

    /// The forward-difference Jacobian of `f` at `z` ([`fd_jacobian`]), with the cached
    /// residuals as its base when they are for `z`. The perturbed points do not replace the
    /// cache.
    pub fn jacobian<F>(&self, z: &[f64], f: &F, upper: &[f64]) -> Result<Mat<f64>, Error>
    where
        F: Fn(&[f64]) -> Result<Vec<f64>, Error> + Sync,
    {
        let cached = self.0.lock().expect("no panic holds this lock").clone();
        let r0 = match cached {
            Some((zc, r)) if zc == z => r,
            _ => self.residuals(z, f)?,
        };
        fd_jacobian(f, z, &r0, upper, 1e-5)
    }
}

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
            Ok(r.iter().zip(r0).map(|(a, b)| (a - b) / h).collect())
        })
        .collect::<Result<_, Error>>()?;
    Ok(Mat::from_fn(r0.len(), x.len(), |k, i| cols[i][k]))
}
