//! Our bounded Levenberg–Marquardt against argmin's Nelder–Mead on the sample fit runs.
//!
//! `cargo run --release -p sandvib-ident --example compare_solvers`
//!
//! Both start from the identification issue's factors (0.5, 1.6, 0.7, 1.4, 0.6, 1.8, 0.75)
//! in the same optimizer coordinates (log space) and minimize the same scaled cost.

#[path = "../tests/common/mod.rs"]
mod common;

use argmin::core::{CostFunction, Executor, Operator, State};
use argmin::solver::neldermead::NelderMead;
use sandvib_ident::output_error::{FitProblem, fit};
use sandvib_model::ParamId;
use std::time::Instant;

/// ½‖r‖² of the fit problem, for a derivative-free solver.
struct Cost<'a>(FitProblem<'a>);

impl CostFunction for Cost<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, z: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        // A diverging simulation is an infinitely bad point for Nelder–Mead.
        Ok(self
            .0
            .apply(z)
            .map(|r| 0.5 * r.iter().map(|v| v * v).sum::<f64>())
            .unwrap_or(f64::INFINITY))
    }
}

fn main() {
    let runs = common::sample_runs();
    let truth = common::params("vehicles/ev-csuv.toml");
    let free = ParamId::SAND.to_vec();
    let settings = common::settings_from(&truth, &[0.5, 1.6, 0.7, 1.4, 0.6, 1.8, 0.75], 30);
    let initial = settings.initial.clone();
    let worst = |est: &[f64]| {
        free.iter()
            .zip(est)
            .map(|(id, v)| (v / truth.get(*id) - 1.0).abs())
            .fold(0.0, f64::max)
    };

    let t = Instant::now();
    let lm = fit(&runs, &settings).unwrap();
    println!(
        "| Levenberg-Marquardt (ours) | {:.3e} | {} | {:.2} s | {:.1} % |",
        lm.cost_final,
        lm.simulations,
        t.elapsed().as_secs_f64(),
        100.0 * worst(&lm.estimate)
    );

    let problem = FitProblem::new(&runs, &settings).unwrap();
    let z0 = problem.to_opt(&initial);
    // The usual simplex: the start and one vertex per coordinate, 0.2 further in log space.
    let mut simplex = vec![z0.clone()];
    for i in 0..z0.len() {
        let mut v = z0.clone();
        v[i] += 0.2;
        simplex.push(v);
    }
    for iters in [200u64, 1000] {
        let problem = FitProblem::new(&runs, &settings).unwrap();
        let t = Instant::now();
        let nm = NelderMead::new(simplex.clone())
            .with_sd_tolerance(1e-10)
            .unwrap();
        let res = Executor::new(Cost(problem), nm)
            .configure(|s| s.max_iters(iters))
            .run()
            .unwrap();
        let z = res.state.get_best_param().unwrap().clone();
        let sims = res
            .problem
            .problem
            .as_ref()
            .unwrap()
            .0
            .simulations
            .load(std::sync::atomic::Ordering::Relaxed);
        let est = res.problem.problem.as_ref().unwrap().0.from_opt(&z);
        println!(
            "| argmin Nelder-Mead, {iters} iterations | {:.3e} | {} | {:.2} s | {:.1} % |",
            res.state.get_best_cost(),
            sims,
            t.elapsed().as_secs_f64(),
            100.0 * worst(&est)
        );
    }
}
