//! What a fit takes: the runs with the vehicles that drove them, the settings both
//! estimators share, and the progress they report while they run.

use crate::error::IdentError;
use sandvib_model::sim::Sampled;
use sandvib_model::{ParamId, Params, RunData, Tolerances};
use std::sync::Arc;

/// One measured run with the parameters of the vehicle that drove it.
#[derive(Debug, Clone)]
pub struct FitRun {
    pub data: RunData,
    /// The vehicle's parameters; the sand part is the starting point and is replaced by the fit.
    pub params: Params,
    /// How well each vehicle value is known (`Tolerances::exact()` takes the file as exact).
    pub tolerances: Tolerances,
}

impl FitRun {
    /// The measured motor torque on the run's grid, the model's input.
    pub fn torque_input(&self) -> Result<Sampled, IdentError> {
        let d = &self.data;
        let tq = d
            .signal("motor_torque")
            .ok_or_else(|| IdentError::MissingChannel {
                run: d.name.clone(),
                channel: "motor_torque".into(),
            })?;
        Ok(Sampled::new(0.0, 1.0 / d.rate, tq.to_vec())?)
    }
}

/// Fit settings (the pipeline's `[fit]` table).
#[derive(Debug, Clone)]
pub struct FitSettings {
    pub free: Vec<ParamId>,
    /// Initial value and bounds per free parameter.
    pub initial: Vec<f64>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Window length and burn-in, s.
    pub window: f64,
    pub burn_in: f64,
    /// Rate at which residuals are taken, Hz.
    pub residual_rate: f64,
    /// Output channels compared, and their weights.
    pub channels: Vec<(String, f64)>,
    pub max_iters: u64,
    /// Loss applied to every scaled residual.
    pub loss: Loss,
    /// Scaled residual at which a robust loss turns linear (`δ` of [`Loss`]).
    pub loss_scale: f64,
    /// Number of starting points (the first is `initial`); the best result is kept.
    pub starts: usize,
}

impl FitSettings {
    /// These settings with the start at an earlier fit's `estimate` (one value per free
    /// parameter), clamped into the bounds: an estimate at a bound comes back from the
    /// optimizer's log a rounding outside it (a0 at 1e-7 m/N as 9.99999…e-8 on the fault
    /// variant `m01_body_late40ms`), and a start outside the bounds is refused.
    pub fn starting_at(&self, estimate: &[f64]) -> FitSettings {
        let initial = (estimate.iter().enumerate())
            .take(self.free.len())
            .map(|(i, x)| x.clamp(self.lower[i], self.upper[i]))
            .collect();
        FitSettings {
            initial,
            ..self.clone()
        }
    }
}

/// The loss on each scaled residual `r`: least squares, or a robust loss that grows only
/// linearly for large residuals so that outliers (a dropped GNSS sample, a spike) do not
/// pull the fit. Each is applied as the residual `r̃` with `r̃²/2 = ρ(r)`, so the same
/// least-squares solver minimizes `Σ ρ(r)`.
/// The pipeline's `[fit] loss` names it directly (`"linear"`, `"huber"`, `"soft_l1"`);
/// its scale `δ` is `loss_scale`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Loss {
    #[default]
    Linear,
    /// `ρ = r²/2` for `|r| ≤ δ`, `δ (|r| − δ/2)` beyond.
    Huber,
    /// `ρ = δ² (√(1 + (r/δ)²) − 1)`.
    SoftL1,
}

impl Loss {
    /// The residual `r̃` with `r̃²/2 = ρ(r)` for the scale `d` (δ).
    pub fn apply(self, r: f64, d: f64) -> f64 {
        match self {
            Loss::Linear => r,
            Loss::Huber if r.abs() <= d => r,
            Loss::Huber => r.signum() * (d * (2.0 * r.abs() - d)).sqrt(),
            // Written without the difference `√(1 + x²) − 1`, which cancels for small r.
            Loss::SoftL1 => r * (2.0 / ((1.0 + (r / d).powi(2)).sqrt() + 1.0)).sqrt(),
        }
    }
}

/// The estimator: `prediction_error` (the default; [`crate::pem`]) or the windowed
/// `output_error` fit ([`crate::output_error`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    #[default]
    PredictionError,
    OutputError,
}

/// One line of progress: which start, which iteration, the cost and the relative step.
#[derive(Debug, Clone)]
pub struct Progress {
    pub start: usize,
    pub starts: usize,
    /// Which of a fit's stages the iteration is of (a prediction-error fit runs several,
    /// each from the one before: [`crate::pem::fit`]); empty where there is one.
    pub stage: &'static str,
    /// Parameters held at these values in a refit after the fit (for example the split of
    /// the static sinkage at one load, `pem::fit`); empty in the fit itself.
    pub held: Vec<(&'static str, f64)>,
    pub iteration: u64,
    pub cost: f64,
    pub step: f64,
}

impl Progress {
    /// What the line's iteration belongs to, for the user: the start of several, the
    /// stage, the values a refit holds (empty for a fit of one start and one stage).
    /// Why: each stage counts its iterations from 0 again, which without it looks like a
    /// fit starting over.
    pub fn context(&self) -> String {
        let mut out = if self.starts > 1 {
            format!("start {}/{} ", self.start + 1, self.starts)
        } else {
            String::new()
        };
        if !self.stage.is_empty() {
            out += &format!("[{}] ", self.stage);
        }
        if !self.held.is_empty() {
            let held: Vec<String> = (self.held.iter())
                .map(|(n, v)| format!("{n} = {v:.4e}"))
                .collect();
            out += &format!("refit with {} held: ", held.join(", "));
        }
        out
    }
}

/// Receives the progress of a fit; called from the solver threads.
pub type ProgressFn = Arc<dyn Fn(&Progress) + Send + Sync>;

#[cfg(test)]
mod tests {
    use super::{Loss, Progress};

    /// A progress line says which start, stage and held values its iteration is of, and
    /// nothing where there is one start and one stage.
    #[test]
    fn progress_says_what_its_iteration_belongs_to() {
        let mut p = Progress {
            start: 0,
            starts: 1,
            stage: "",
            held: Vec::new(),
            iteration: 3,
            cost: 1.0,
            step: 0.1,
        };
        assert_eq!(p.context(), "");
        p.stage = "the surface the data ask for";
        assert_eq!(p.context(), "[the surface the data ask for] ");
        p.starts = 3;
        p.start = 1;
        p.held = vec![("a0", 2e-6)];
        assert_eq!(
            p.context(),
            "start 2/3 [the surface the data ask for] refit with a0 = 2.0000e-6 held: "
        );
    }

    /// `r̃²/2` must equal the loss `ρ(r)` and keep the sign of `r`.
    fn check((loss, d): (Loss, f64), r: f64, rho: f64) {
        let t = loss.apply(r, d);
        assert!(
            (0.5 * t * t - rho).abs() <= 1e-12 * rho.max(1.0),
            "{loss:?} at {r}: {t}"
        );
        assert_eq!(t.signum(), r.signum());
    }

    #[test]
    fn robust_losses_match_their_definitions() {
        check((Loss::Linear, 1.0), -2.5, 3.125);
        check((Loss::Huber, 1.0), 0.5, 0.125);
        check((Loss::Huber, 1.0), -4.0, 3.5);
        check(
            (Loss::SoftL1, 2.0),
            3.0,
            4.0 * ((1.0f64 + 2.25).sqrt() - 1.0),
        );
        // Small residuals behave as least squares, without cancellation.
        check((Loss::SoftL1, 2.0), 1e-9, 0.5e-18);
        assert!((Loss::SoftL1.apply(1e-9, 2.0) - 1e-9).abs() < 1e-20);
    }
}
