//! What a fit says about the vehicle values ([`super::vehicle`]): each as estimated or
//! held, the warning for one the data put far from its file, and where each model
//! parameter's uncertainty comes from.

use super::covariance::Intervals;
use super::problem::PemProblem;
use super::vehicle::{Propagation, VehicleValue};
use crate::estimates::{HeldInformation, UncertaintyParts, VehicleEstimate};
use faer::Mat;
use sandvib_model::{ToleranceOrigin, Warning, WarningCode};

/// An estimated vehicle value this many tolerances or more from its file's value is said
/// to be off: the file is probably wrong there.
pub const OFF_TOLERANCES: f64 = 3.0;

/// What a fit says about the vehicle values: each value as estimated or held, and where
/// each model parameter's uncertainty comes from.
pub(super) struct VehicleReport {
    pub(super) values: Vec<VehicleEstimate>,
    pub(super) parts: Option<UncertaintyParts>,
    /// The labels of the held values (in `parts`).
    held_labels: Vec<String>,
    /// The data's joint information about the held values (`propagate`).
    pub(super) held_information: Option<HeldInformation>,
}

/// A model parameter whose variance is more than this share held vehicle values'
/// tolerance is said to be held by them: its interval is theirs more than the data's.
pub const HELD_SHARE: f64 = 0.5;

/// The warnings of [`HELD_SHARE`]: per model parameter, the held values behind it, the
/// largest first.
fn held_dominated(p: &UncertaintyParts, names: &[&str], held: &[String]) -> Vec<Warning> {
    let mut out = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let mut shares: Vec<(&str, f64)> = p
            .labels
            .iter()
            .zip(&p.from_vehicle)
            .filter(|(l, _)| held.contains(l))
            .map(|(l, row)| (l.as_str(), row[i] * row[i]))
            .collect();
        let held_var: f64 = shares.iter().map(|s| s.1).sum();
        let total = held_var
            + p.from_data[i].powi(2)
            + p.labels
                .iter()
                .zip(&p.from_vehicle)
                .filter(|(l, _)| !held.contains(l))
                .map(|(_, row)| row[i] * row[i])
                .sum::<f64>();
        if !(total > 0.0 && held_var / total > HELD_SHARE) {
            continue;
        }
        shares.sort_by(|a, b| b.1.total_cmp(&a.1));
        let named: Vec<String> = shares
            .iter()
            .take(3)
            .map(|(l, v)| format!("{l} {:.0} %", 100.0 * v / total))
            .collect();
        out.push(
            Warning::new(
                WarningCode::VehicleValue,
                format!(
                    "{name}: {:.0} % of its variance is vehicle values' tolerance, not the data ({}): its interval is theirs, and a better value of them narrows it",
                    100.0 * held_var / total,
                    named.join(", ")
                ),
            )
            .parameters(std::iter::once(*name).chain(shares.iter().take(3).map(|s| s.0))),
        );
    }
    out
}

impl VehicleReport {
    /// The report at the estimate (`estimate` in physical values, a vehicle value's factor
    /// among them): an entry per distinct file value of each vehicle value, the free values
    /// first, then the held ones, in the problem's order.
    pub(super) fn of(problem: &PemProblem, iv: &Intervals, estimate: &[f64]) -> Self {
        let off = problem.vehicle_offset();
        let mut values = Vec::new();
        for (k, v) in problem.vehicle.iter().enumerate() {
            let ci = iv.unc.ci95[off + k];
            let factor = Factor {
                value: estimate[off + k],
                std: iv.unc.std_error[off + k],
                ci,
                determined: true,
                ratio: v.information_ratio,
                ratio_given: v.information_ratio_given,
            };
            values.extend(entries(problem, v, &factor));
        }
        for (k, v) in problem.held.iter().enumerate() {
            let computed = iv
                .held
                .as_ref()
                .map_or(f64::NAN, |p| p.information_ratio[k]);
            // A value not screened yet (the screening fit itself) has the ratio computed here,
            // and none of the others chosen before it.
            let or_computed = |x: f64| if x.is_finite() { x } else { computed };
            let factor = Factor {
                value: 1.0,
                std: v.sigma,
                ci: (1.0 - 1.96 * v.sigma, 1.0 + 1.96 * v.sigma),
                determined: false,
                ratio: or_computed(v.information_ratio),
                ratio_given: or_computed(v.information_ratio_given),
            };
            values.extend(entries(problem, v, &factor));
        }
        let parts = match (&iv.sandwich, &iv.inverse_information) {
            (Some(sw), Some(ii)) => Some(parts(problem, (sw, ii), iv.held.as_ref(), estimate)),
            _ => None,
        };
        let held_labels = problem.held.iter().map(|v| v.label()).collect();
        let held_information = iv.held.as_ref().map(|p| HeldInformation {
            names: problem.held.iter().map(|v| v.id.name()).collect(),
            matrix: p.joint.clone(),
        });
        VehicleReport {
            values,
            parts,
            held_labels,
            held_information,
        }
    }

    /// A warning per estimated value beyond [`OFF_TOLERANCES`] of its file's value, and per
    /// model parameter (named in `names`) whose variance is mostly held vehicle values'
    /// tolerance ([`HELD_SHARE`]).
    pub(super) fn warnings(&self, names: &[&str]) -> Vec<Warning> {
        let mut out = self.off_file();
        if let Some(p) = &self.parts {
            out.extend(held_dominated(p, names, &self.held_labels));
        }
        out
    }

    fn off_file(&self) -> Vec<Warning> {
        self.values
            .iter()
            .filter(|v| v.determined && (v.estimate - v.prior).abs() > OFF_TOLERANCES * v.tolerance)
            .map(|v| {
                Warning::new(
                    WarningCode::VehicleValue,
                    format!(
                        "{} of {}: the data put it at {:.5e}, {:.1} tolerances ({:.3e}) from the vehicle file's {:.5e}: check the vehicle file",
                        v.name,
                        v.runs.join(", "),
                        v.estimate,
                        (v.estimate - v.prior) / v.tolerance,
                        v.tolerance,
                        v.prior
                    ),
                )
                .parameters([v.name])
            })
            .collect()
    }
}

/// A vehicle value's factor on its file values as the fit has it.
struct Factor {
    value: f64,
    std: f64,
    ci: (f64, f64),
    determined: bool,
    ratio: f64,
    ratio_given: f64,
}

/// An entry per distinct file value of `v` (held values at the runs' current values, which
/// are the file's).
fn entries(problem: &PemProblem, v: &VehicleValue, f: &Factor) -> Vec<VehicleEstimate> {
    let mut out: Vec<VehicleEstimate> = Vec::new();
    for (i, nominal) in &v.nominal {
        let run = problem.runs[*i].name.clone();
        if let Some(e) = out.iter_mut().find(|e| e.prior == *nominal) {
            e.runs.push(run);
            continue;
        }
        let base = match f.determined {
            true => *nominal,
            false => problem.runs[*i].params.get(v.id),
        };
        out.push(VehicleEstimate {
            name: v.id.name(),
            runs: vec![run],
            prior: *nominal,
            tolerance: v.sigma * nominal,
            tolerance_from_file: v.origin == ToleranceOrigin::File,
            estimate: base * f.value,
            std_error: base * f.std,
            ci95: (base * f.ci.0, base * f.ci.1),
            determined: f.determined,
            information_ratio: f.ratio,
            information_ratio_given: f.ratio_given,
        });
    }
    out
}

/// Per model parameter, its standard error from the data and from each vehicle value (the
/// report's order: free, then held), in the parameter's unit (first order in the log); a
/// vehicle value's part signed, so that its row is the covariance's part from it.
///
/// The maximum a posteriori estimate errs by `H⁻¹` times the score, the score being the
/// data's plus each prior's (its file value off by its tolerance), so the covariance is
/// the data's `H⁻¹ B H⁻¹` plus, per estimated value k, `(H⁻¹)ₖ (H⁻¹)ₖᵀ / σₖ²`: additive.
/// A held value adds `(S σ)²`. The data's part is the rest of the sandwich.
fn parts(
    problem: &PemProblem,
    (sw, ii): (&Mat<f64>, &Mat<f64>),
    held: Option<&Propagation>,
    estimate: &[f64],
) -> UncertaintyParts {
    let n_model = problem.fit.free.len();
    let off = problem.vehicle_offset();
    let scale = |i: usize| {
        if problem.log[i] {
            estimate[i].abs()
        } else {
            1.0
        }
    };
    let mut from_vehicle = Vec::new();
    let mut explained = vec![0.0; n_model];
    for (k, v) in problem.vehicle.iter().enumerate() {
        let f = off + k;
        let row: Vec<f64> = (0..n_model)
            .map(|i| {
                let part = ii[(i, f)] / v.sigma;
                explained[i] += part * part;
                scale(i) * part
            })
            .collect();
        from_vehicle.push(row);
    }
    for (h, v) in problem.held.iter().enumerate() {
        let row = (0..n_model)
            .map(|i| {
                let s = held.map_or(0.0, |p| p.sensitivity[(i, h)]);
                scale(i) * s * v.sigma
            })
            .collect();
        from_vehicle.push(row);
    }
    let from_data = (0..n_model)
        .map(|i| scale(i) * (sw[(i, i)] - explained[i]).max(0.0).sqrt())
        .collect();
    let labels = problem
        .vehicle
        .iter()
        .chain(&problem.held)
        .map(|v| v.label())
        .collect();
    UncertaintyParts {
        from_data,
        labels,
        from_vehicle,
    }
}
