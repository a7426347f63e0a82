//! Vehicle values as uncertain as they really are: which of them the data determine, their
//! estimates with the tolerance as a Gaussian prior, and the others' tolerance carried into
//! the intervals of the model parameters.
//!
//! Why: every vehicle value used to be taken as exact. On the open set a motor inertia 5 %
//! off moved f0 by +7.9 % and e0 by +6.2 %, a damper rate 10 % off f0 by −19 % and c0 by
//! +24 %, all far outside their intervals (issue 33). The likelihood knows many of them
//! well: a tyre radius 1 % off cost 6 990 in the negative log-likelihood after the seven
//! were refitted, the damper 10 % off 28 750.
//!
//! How, in [`crate::pem::fit`]:
//! 1. The fit with every vehicle value at its file's value (as before), and at its estimate
//!    each toleranced value's information from the data with the free parameters profiled
//!    out (the Schur complement of the Fisher information, one filter pass per value):
//!    `information_ratio = I_profile σ²` in the value's log.
//! 2. The values whose ratio is at least [`DETERMINED_RATIO`], and at least
//!    [`JOINTLY_DETERMINED_RATIO`] with the values of larger ratios chosen before them
//!    profiled out too (the same information's joint block, `choose`), are estimated beside
//!    the model's parameters, maximum a posteriori with the tolerance as the prior's σ (a prior
//!    residual each), starting from the first fit's estimate, with its Jacobian and
//!    residuals there (`maximize::Screened`; with the corner's grid not searched again and
//!    no checks on the superseded screening fit, the open set's 235 passes became 206).
//! 3. The others stay at their file's value; the sensitivity of the estimate to each,
//!    `−I⁻¹ I_φh` (the Fisher information's regression), times its tolerance, adds
//!    `S σ² Sᵀ` to the covariance of the free parameters (`propagate`).
//! 4. Where the fit then estimates a surface parameter the data ask for (`estimate_asked`),
//!    1–3 again on that surface model, from the estimate: what the data say about the
//!    vehicle depends on the surface they are read against.
//!
//! A value is one factor on every fit run's file value (`f` times the file's, prior
//! `f ~ N(1, σ_rel)`): the fit runs are one car, at several loads perhaps, and what is not
//! known about it is common to every file (the car's own mass and the driver, not the
//! weighed ballast of the loaded runs). Why not one value per file: with the equivalent
//! mass free per load file on the open set, the data traded each load's mass against its
//! drag, and a0 went +40 %, a1 −49 % (f0 −2.3 %, k_slip out of its interval); with one
//! factor for the three files, as below.

use crate::estimates::{HeldInformation, VehicleEstimate};
use crate::settings::{FitRun, FitSettings};
use faer::Mat;
use sandvib_model::{ParamId, ToleranceOrigin};

/// An estimated vehicle value stays within this many tolerances of its file's value.
pub const PRIOR_SPAN: f64 = 6.0;

/// A vehicle value is estimated where the data's information about it is at least this
/// many times its tolerance's; below, it is held at its file's value and its tolerance
/// carried into the intervals.
///
/// Why 100 and not 1 (where the data start to know more than the tolerance): a value the
/// data know only that well is known along a direction that the model's small mismatches
/// with an independent implementation push. Measured on the open set (exact files; the
/// 20 perturbed cases of `crates/cli/tests/vehicle-cases`, truth inside the 95 % interval
/// of case × parameter pairs):
/// - 1: the rolling coefficient (ratio 3.6) estimated at −77 % of its file value (3.9
///   tolerances), a0 +37 %;
/// - 10: the unsprung mass (76) estimated −9 % (2.8 of its σ) and k_slip out of its
///   interval (+0.61 %, σ 0.25 %) in 17 of 20 cases: 123 of 140 pairs (87.9 %), the
///   determined vehicle values inside their intervals 280 of 321 (87.2 %);
/// - 100: 139 of 140 (99.3 %), vehicle values 274 of 286 (95.8 %);
/// - 1000 (the inertias and masses held too): estimates as close, but the intervals of
///   standard errors of the seven 1.5–31 times today's on the open set and the sample set,
///   against 1.1–9.9 at 100.
pub const DETERMINED_RATIO: f64 = 100.0;

/// A vehicle value is estimated only where the data's information about it is also at
/// least this many times its tolerance's with the values already chosen free (those of
/// larger ratios) profiled out: what two or more values explain together is not known of
/// each of them (`conditional_ratio`).
///
/// Why 30: the ratios given the values before them fall into two groups on every set
/// measured. On the open set, the sample set and the independent `open-surfaces` `dunes`
/// day 2 the spring rate (8.3, 11.3, 7.3: the body knows `k₁/m₂` and `c₁/m₂`, and the
/// damper rate and sprung mass go free before it), the unsprung mass (1.8, 8.6, 1.4) and
/// the rolling coefficient (3.2, 7.8, 6.0) are at most 11.3; every other value is at least
/// 98.5 (the vehicle mass on the open set; on the sample 377, on `dunes` 141). 30 lies
/// between them, near their geometric mean (33); at 100 the open set's mass (98.5) is held
/// and f0's 95 % half-width goes 2.5 → 8.0 %. Against the values' own ratios alone, with the
/// spring rate held: the sample's a0 +7.7 → +0.6 % (the sprung mass, spring and damper
/// rates had gone −4.5 % together, with the peak traction +5.0 %), `dunes` day 2's static
/// sinkage +10.3 / +12.0 → +6.2 / +7.1 % (BENCHMARKS.md, "The vehicle values screened
/// together").
pub const JOINTLY_DETERMINED_RATIO: f64 = 30.0;

/// A vehicle value with a tolerance, as one factor on the file value of each fit run that
/// has it, with its relative tolerance (1σ).
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleValue {
    pub id: ParamId,
    /// The fit runs (indices) and each one's file value.
    pub nominal: Vec<(usize, f64)>,
    /// The factor's σ: the largest relative tolerance of the runs' files (also its σ in the
    /// log of the factor, the problem's coordinate, to first order).
    pub sigma: f64,
    pub origin: ToleranceOrigin,
    /// The data's information over the tolerance's, from the screening fit.
    pub information_ratio: f64,
    /// The same with the values chosen free before it profiled out (`choose`,
    /// [`JOINTLY_DETERMINED_RATIO`]).
    pub information_ratio_given: f64,
}

impl VehicleValue {
    /// The name in the parameter vector: the parameter's (its factor).
    pub fn label(&self) -> String {
        self.id.name().to_string()
    }

    /// Run `i`'s file value, if it has this value.
    pub(crate) fn nominal_of(&self, i: usize) -> Option<f64> {
        self.nominal.iter().find(|(r, _)| *r == i).map(|(_, v)| *v)
    }
}

/// Which vehicle values a fit estimates and which it holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VehicleSplit {
    pub free: Vec<VehicleValue>,
    pub held: Vec<VehicleValue>,
}

/// Every vehicle value of the fit runs with a tolerance above zero that the fit does not
/// already estimate as a model parameter: one factor each over the runs that have it.
pub fn candidates(runs: &[FitRun], fit: &FitSettings) -> Vec<VehicleValue> {
    let mut out: Vec<VehicleValue> = Vec::new();
    for info in sandvib_model::params::PARAMS
        .iter()
        .filter(|p| p.group == sandvib_model::params::Group::Vehicle)
    {
        if fit.free.contains(&info.id) {
            continue;
        }
        let mut value: Option<VehicleValue> = None;
        for (i, run) in runs.iter().enumerate() {
            let (v, s) = (run.params.get(info.id), run.tolerances.sigma(info.id));
            if !(s > 0.0 && v > 0.0) {
                continue;
            }
            let c = value.get_or_insert_with(|| VehicleValue {
                id: info.id,
                nominal: Vec::new(),
                sigma: 0.0,
                origin: run.tolerances.origin(info.id),
                information_ratio: f64::NAN,
                information_ratio_given: f64::NAN,
            });
            c.nominal.push((i, v));
            c.sigma = c.sigma.max(s / v);
        }
        out.extend(value);
    }
    out
}

/// What the held vehicle values do to the estimate: per held value, the sensitivity of the
/// free parameters (optimizer coordinates) to its log, and its information ratio.
#[derive(Debug, Clone)]
pub(super) struct Propagation {
    /// `n_free × n_held`.
    pub(super) sensitivity: Mat<f64>,
    pub(super) information_ratio: Vec<f64>,
    /// `n_held × n_held`: the data's joint information about the held values with the free
    /// parameters profiled out, in their tolerances' units (`σ_a σ_b` times it in the
    /// logs); its diagonal `information_ratio`.
    pub(super) joint: Mat<f64>,
}

/// The held values' sensitivities and information ratios from the Fisher information `info`
/// of the free parameters (prior rows included), its inverse `ii`, the free parameters'
/// Jacobian `j` and the held values' columns `jh` (both in Fisher-scoring form).
pub(super) fn propagate(
    held: &[VehicleValue],
    ii: &Mat<f64>,
    j: &Mat<f64>,
    jh: &Mat<f64>,
) -> Propagation {
    let (n, m, rows) = (j.ncols(), jh.ncols(), j.nrows().min(jh.nrows()));
    // I_φh = Jᵀ J_h and I_hh = J_hᵀ J_h.
    let mut ifh = Mat::<f64>::zeros(n, m);
    let mut ihh = Mat::<f64>::zeros(m, m);
    for k in 0..rows {
        for b in 0..m {
            let x = jh[(k, b)];
            if x == 0.0 {
                continue;
            }
            for c in 0..m {
                ihh[(b, c)] += x * jh[(k, c)];
            }
            for a in 0..n {
                ifh[(a, b)] += j[(k, a)] * x;
            }
        }
    }
    let mut sensitivity = Mat::<f64>::zeros(n, m);
    let mut information_ratio = vec![0.0; m];
    for b in 0..m {
        let mut explained = 0.0;
        for a in 0..n {
            let mut s = 0.0;
            for c in 0..n {
                s += ii[(a, c)] * ifh[(c, b)];
            }
            sensitivity[(a, b)] = -s;
            explained += ifh[(a, b)] * s;
        }
        let profile = (ihh[(b, b)] - explained).max(0.0);
        information_ratio[b] = profile * held[b].sigma.powi(2);
    }
    let joint = Mat::from_fn(m, m, |b, c| {
        if b == c {
            return information_ratio[b];
        }
        let explained: f64 = (0..n).map(|a| -ifh[(a, b)] * sensitivity[(a, c)]).sum();
        (ihh[(b, c)] - explained) * held[b].sigma * held[c].sigma
    });
    Propagation {
        sensitivity,
        information_ratio,
        joint,
    }
}

impl Propagation {
    /// `Σ_h S_h σ_h² S_hᵀ`, the covariance the held values add (optimizer coordinates).
    pub(super) fn covariance(&self, held: &[VehicleValue]) -> Mat<f64> {
        let n = self.sensitivity.nrows();
        Mat::from_fn(n, n, |a, b| {
            held.iter()
                .enumerate()
                .map(|(h, v)| self.sensitivity[(a, h)] * self.sensitivity[(b, h)] * v.sigma.powi(2))
                .sum()
        })
    }
}

/// The runs with every vehicle value at what the fit used (`values`, by run name).
pub fn apply(runs: &[FitRun], values: &[VehicleEstimate]) -> Vec<FitRun> {
    runs.iter()
        .map(|r| {
            let mut r = r.clone();
            apply_to(&mut r.params, &r.data.name, values);
            r
        })
        .collect()
}

/// `params` of the run named `run` with every vehicle value of `values` that is that run's
/// at what the fit used.
pub fn apply_to(params: &mut sandvib_model::Params, run: &str, values: &[VehicleEstimate]) {
    for v in values.iter().filter(|v| v.runs.iter().any(|n| n == run)) {
        if let Some(id) = ParamId::from_name(v.name) {
            params.set(id, v.estimate);
        }
    }
}

/// The screening fit's values split by their information ratios, from `joint`, the data's
/// joint information about them there (its diagonal their own ratios; `None` where the fit
/// has no covariance, and then every value is held). Taking them by their own ratios, the
/// largest first, a value is estimated where its own ratio reaches [`DETERMINED_RATIO`] and
/// its ratio with the values already chosen free profiled out ([`conditional_ratio`])
/// reaches [`JOINTLY_DETERMINED_RATIO`]; the split keeps the candidates' order.
pub(super) fn choose(
    candidates: Vec<VehicleValue>,
    joint: Option<&HeldInformation>,
) -> VehicleSplit {
    let mut candidates = candidates;
    for c in &mut candidates {
        c.information_ratio = joint.map_or(f64::NAN, |j| {
            j.names
                .iter()
                .position(|n| *n == c.id.name())
                .map_or(0.0, |i| j.matrix[(i, i)])
        });
    }
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    order.sort_by(|a, b| {
        (candidates[*b].information_ratio).total_cmp(&candidates[*a].information_ratio)
    });
    let mut free: Vec<&'static str> = Vec::new();
    for &i in &order {
        let (name, own) = (candidates[i].id.name(), candidates[i].information_ratio);
        let given = joint.and_then(|j| conditional_ratio(j, name, &free));
        candidates[i].information_ratio_given = given.unwrap_or(own);
        let c = &candidates[i];
        if c.information_ratio >= DETERMINED_RATIO
            && c.information_ratio_given >= JOINTLY_DETERMINED_RATIO
        {
            free.push(c.id.name());
        }
    }
    let mut split = VehicleSplit::default();
    for c in candidates {
        match free.contains(&c.id.name()) {
            true => split.free.push(c),
            false => split.held.push(c),
        }
    }
    split
}

/// The data's information about `name` with the values `given` free beside it (profiled
/// out), in its tolerance's units: `P_cc − P_cS P_SS⁻¹ P_Sc` of the joint information
/// `joint`. `None` where `name` is not in it; its own ratio where `given` is empty or its
/// block singular.
///
/// Why: the ratio of each value alone misses what two or more of them explain together.
/// The body's vertical motion knows the spring and damper rates over the sprung mass
/// (`k₁/m₂`, `c₁/m₂`) very well, so each alone has a ratio in the thousands, but the three
/// together only through the static load, which the static sinkage and the course's mean
/// height under each run also set. Screened one by one, on the independent
/// `open-surfaces` `dunes` day 2 the three were estimated together at −5.1, −5.2, −5.1 % of
/// their (exact) file values and the static sinkage was +10.3 / +12.0 % off, on the sample
/// set at −4.5 % each, with a0 +7.7 %; with the spring rate held given the other two
/// (ratio 7.3 and 11.3) the sprung mass and damper rate stay within 0.2 % there, the
/// sinkage is +6.2 / +7.1 % and a0 +0.6 %.
pub(super) fn conditional_ratio(
    joint: &HeldInformation,
    name: &str,
    given: &[&str],
) -> Option<f64> {
    let at = |n: &str| joint.names.iter().position(|x| *x == n);
    let c = at(name)?;
    let s: Vec<usize> = given
        .iter()
        .filter_map(|g| at(g))
        .filter(|i| *i != c)
        .collect();
    let own = joint.matrix[(c, c)];
    if s.is_empty() {
        return Some(own);
    }
    let pss = Mat::from_fn(s.len(), s.len(), |a, b| joint.matrix[(s[a], s[b])]);
    let Some(inv) = crate::uncertainty::invert(&pss) else {
        return Some(own);
    };
    let mut explained = 0.0;
    for a in 0..s.len() {
        for b in 0..s.len() {
            explained += joint.matrix[(c, s[a])] * inv[(a, b)] * joint.matrix[(s[b], c)];
        }
    }
    Some((own - explained).max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file of `tests/screening-cases/`: the data's joint information about some vehicle
    /// values (in their tolerances' units, its diagonal their own ratios) and which of them
    /// the screening must estimate.
    #[derive(serde::Deserialize)]
    struct Case {
        names: Vec<String>,
        information: Vec<Vec<f64>>,
        free: Vec<String>,
    }

    #[test]
    fn the_screening_estimates_what_the_data_know_beyond_the_values_before() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/screening-cases");
        let mut paths: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        paths.sort();
        assert!(
            paths.len() >= 4,
            "{} cases in {}",
            paths.len(),
            dir.display()
        );
        for path in paths {
            let case: Case = toml::from_str(&std::fs::read_to_string(&path).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let ids: Vec<ParamId> = case
                .names
                .iter()
                .map(|n| ParamId::from_name(n).unwrap_or_else(|| panic!("{n}")))
                .collect();
            let candidates = ids
                .iter()
                .map(|id| VehicleValue {
                    id: *id,
                    nominal: vec![(0, 1.0)],
                    sigma: 0.05,
                    origin: ToleranceOrigin::Default,
                    information_ratio: f64::NAN,
                    information_ratio_given: f64::NAN,
                })
                .collect();
            let n = ids.len();
            let joint = HeldInformation {
                names: ids.iter().map(|id| id.name()).collect(),
                matrix: Mat::from_fn(n, n, |a, b| case.information[a][b]),
            };
            let split = choose(candidates, Some(&joint));
            let free: Vec<&str> = split.free.iter().map(|v| v.id.name()).collect();
            assert_eq!(free, case.free, "{}", path.display());
            for v in split.free.iter().chain(&split.held) {
                assert!(
                    v.information_ratio_given.is_finite()
                        && v.information_ratio_given <= v.information_ratio + 1e-9,
                    "{}: {} given {} against its own {}",
                    path.display(),
                    v.id.name(),
                    v.information_ratio_given,
                    v.information_ratio
                );
            }
        }
    }
}
