//! The prediction-error problem for the solver: the parameter vector (the model's free
//! parameters, then the surface's), the residuals whose squares sum to the negative
//! log-likelihood, and their Jacobian in Fisher-scoring form.

use super::filter::{Innov, filter_run};
use super::prepare::{CHANNELS, Meas, PemSettings, PreparedRun, prepare};
use super::vehicle::{PRIOR_SPAN, VehicleSplit, VehicleValue};
use crate::error::{IdentError, named_values};
use crate::estimates::SurfaceModel;
use crate::lm::{ResidualCache, WorkingResiduals};
use crate::settings::{FitRun, FitSettings};
use crate::uncertainty::{from_log, to_log};
use argmin::core::{Error, Jacobian, Operator};
use faer::Mat;
use sandvib_model::Params;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A surface parameter estimated beside the model's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum SurfaceParam {
    Rms,
    WavelengthMin,
    WavelengthMax,
    SteepRms,
    SteepWavelength,
    RmsGrowth,
}

impl SurfaceParam {
    /// Every surface parameter, in the order the parameter vector takes the free ones.
    pub(super) const ALL: [SurfaceParam; 6] = [
        SurfaceParam::Rms,
        SurfaceParam::WavelengthMin,
        SurfaceParam::WavelengthMax,
        SurfaceParam::SteepRms,
        SurfaceParam::SteepWavelength,
        SurfaceParam::RmsGrowth,
    ];

    pub(super) fn name(self) -> &'static str {
        match self {
            SurfaceParam::Rms => "surface_rms",
            SurfaceParam::WavelengthMin => "surface_wavelength_min",
            SurfaceParam::WavelengthMax => "surface_wavelength_max",
            SurfaceParam::SteepRms => "surface_steep_rms",
            SurfaceParam::SteepWavelength => "surface_steep_wavelength",
            SurfaceParam::RmsGrowth => "surface_rms_growth",
        }
    }

    /// A part's RMS, whose lower bound means that the course has none of it.
    pub(super) fn is_part_rms(self) -> bool {
        matches!(self, SurfaceParam::Rms | SurfaceParam::SteepRms)
    }

    /// Bounds wide enough for any course: 10 µm to 10 cm of height, corners from 2 cm to
    /// 200 m.
    pub(super) fn bounds(self) -> (f64, f64) {
        match self {
            SurfaceParam::Rms => (1e-5, 0.1),
            SurfaceParam::WavelengthMin => (0.02, 20.0),
            SurfaceParam::WavelengthMax => (0.5, 200.0),
            SurfaceParam::SteepRms => (1e-5, 0.1),
            SurfaceParam::SteepWavelength => (0.3, 12.0),
            SurfaceParam::RmsGrowth => (0.1, 10.0),
        }
    }

    /// Whether `s` estimates it.
    pub(super) fn is_free(self, s: &SurfaceModel) -> bool {
        match self {
            SurfaceParam::Rms => s.rms_free,
            SurfaceParam::WavelengthMin => s.wavelength_min_free,
            SurfaceParam::WavelengthMax => s.wavelength_max_free,
            SurfaceParam::SteepRms => s.steep_rms_free,
            SurfaceParam::SteepWavelength => s.steep_wavelength_free,
            SurfaceParam::RmsGrowth => s.rms_growth_free,
        }
    }

    pub(super) fn get(self, s: &SurfaceModel) -> f64 {
        match self {
            SurfaceParam::Rms => s.rms,
            SurfaceParam::WavelengthMin => s.wavelength_min,
            SurfaceParam::WavelengthMax => s.wavelength_max,
            SurfaceParam::SteepRms => s.steep_rms,
            SurfaceParam::SteepWavelength => s.steep_wavelength,
            SurfaceParam::RmsGrowth => s.rms_growth,
        }
    }

    pub(super) fn set(self, s: &mut SurfaceModel, v: f64) {
        match self {
            SurfaceParam::Rms => s.rms = v,
            SurfaceParam::WavelengthMin => s.wavelength_min = v,
            SurfaceParam::WavelengthMax => s.wavelength_max = v,
            SurfaceParam::SteepRms => s.steep_rms = v,
            SurfaceParam::SteepWavelength => s.steep_wavelength = v,
            SurfaceParam::RmsGrowth => s.rms_growth = v,
        }
    }
}

/// The prediction-error problem in the optimizer's coordinates (logs of the positive
/// parameters) for argmin. Its parameter vector is the model's free parameters, then the
/// surface's free ones.
pub struct PemProblem<'a> {
    pub(super) runs: Vec<PreparedRun>,
    pub(super) fit: &'a FitSettings,
    pub(super) pem: &'a PemSettings,
    pub(super) extra: Vec<SurfaceParam>,
    /// Start and bounds of the whole parameter vector, physical values.
    pub(super) initial: Vec<f64>,
    pub(super) lower: Vec<f64>,
    pub(super) upper: Vec<f64>,
    pub(super) log: Vec<bool>,
    pub evaluations: AtomicUsize,
    pub(super) last: ResidualCache,
    /// Vehicle values estimated with their tolerance as a prior (after the surface's
    /// parameters in the vector; one prior residual each at the end of the residuals), and
    /// those held at their file's value whose tolerance goes into the intervals.
    pub(super) vehicle: Vec<VehicleValue>,
    pub(super) held: Vec<VehicleValue>,
    /// A Jacobian known at a point before the solver asks for it there (a fit that
    /// continues a screening fit's estimate, [`super::maximize::Stage::after`]).
    seeded: std::sync::Mutex<Option<(Vec<f64>, Mat<f64>)>>,
}

impl std::fmt::Debug for PemProblem<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PemProblem({} runs)", self.runs.len())
    }
}

impl<'a> PemProblem<'a> {
    pub fn new(
        runs: &[FitRun],
        fit: &'a FitSettings,
        pem: &'a PemSettings,
    ) -> Result<Self, IdentError> {
        let prepared = runs
            .iter()
            .map(|run| prepare(run, pem))
            .collect::<Result<Vec<_>, IdentError>>()?;
        let extra: Vec<SurfaceParam> = SurfaceParam::ALL
            .into_iter()
            .filter(|p| p.is_free(&pem.surface))
            .collect();
        let mut initial = fit.initial.clone();
        let (mut lower, mut upper) = (fit.lower.clone(), fit.upper.clone());
        for p in &extra {
            initial.push(p.get(&pem.surface));
            lower.push(p.bounds().0);
            upper.push(p.bounds().1);
        }
        // Every parameter that cannot be negative is fitted in log space, also those that
        // may be zero (f0, c0, a0, a1): a sand parameter of exactly zero is not a sand, and
        // an interval computed in log space never crosses zero. The surface's are positive.
        let mut log: Vec<bool> = fit
            .free
            .iter()
            .zip(&fit.lower)
            .map(|(id, lo)| id.info().positive || (id.info().min >= 0.0 && *lo > 0.0))
            .collect();
        log.resize(initial.len(), true);
        Ok(PemProblem {
            runs: prepared,
            fit,
            pem,
            extra,
            initial,
            lower,
            upper,
            log,
            evaluations: AtomicUsize::new(0),
            last: ResidualCache::default(),
            vehicle: Vec::new(),
            held: Vec::new(),
            seeded: std::sync::Mutex::new(None),
        })
    }

    /// Remembers `j` as the Jacobian at `z`, for the solver's first request there.
    pub(super) fn seed_jacobian(&self, z: &[f64], j: Mat<f64>) {
        *self.seeded.lock().expect("no panic holds this lock") = Some((z.to_vec(), j));
    }

    /// The problem with the vehicle values `free` estimated (each as a factor on the file
    /// values, within ±[`PRIOR_SPAN`] tolerances of 1, starting from the runs' values) and
    /// `held` at their runs' values, their tolerance carried into the intervals.
    pub(super) fn with_vehicle(mut self, split: &VehicleSplit) -> Self {
        for v in &split.free {
            let (i, nominal) = v.nominal[0];
            let start = self.runs[i].params.get(v.id) / nominal;
            let lo = (1.0 - PRIOR_SPAN * v.sigma).max(0.05);
            let hi = 1.0 + PRIOR_SPAN * v.sigma;
            self.initial.push(start.clamp(lo, hi));
            self.lower.push(lo);
            self.upper.push(hi);
            self.log.push(true);
        }
        self.vehicle = split.free.clone();
        self.held = split.held.clone();
        self
    }

    /// The surface parameters (indices in the full vector) that a vanished part leaves
    /// without meaning at `estimate`: a part's RMS at its lower bound (the course has none of
    /// it), and the steeper part's corner with it. They are held there for the intervals and
    /// draw no warning.
    pub(super) fn vanished(&self, estimate: &[f64]) -> Vec<usize> {
        let n = self.fit.free.len();
        let at_lower = |p: SurfaceParam| {
            self.extra
                .iter()
                .position(|e| *e == p)
                .is_some_and(|i| estimate[n + i] <= self.lower[n + i] * (1.0 + 1e-6))
        };
        self.extra
            .iter()
            .enumerate()
            .filter(|(_, p)| {
                (p.is_part_rms() && at_lower(**p))
                    || (**p == SurfaceParam::SteepWavelength && at_lower(SurfaceParam::SteepRms))
            })
            .map(|(i, _)| n + i)
            .collect()
    }

    /// Index of the first vehicle value in the parameter vector.
    pub(super) fn vehicle_offset(&self) -> usize {
        self.fit.free.len() + self.extra.len()
    }

    /// Run `i`'s parameters at the full parameter vector `values`, with `over` (a held
    /// vehicle value and a factor on the run's value) applied.
    pub(super) fn params_for(
        &self,
        i: usize,
        values: &[f64],
        over: Option<(&VehicleValue, f64)>,
    ) -> Params {
        let mut p = self.runs[i].params;
        for (id, v) in self.fit.free.iter().zip(values) {
            p.set(*id, *v);
        }
        let off = self.vehicle_offset();
        for (vv, f) in self.vehicle.iter().zip(values.get(off..).unwrap_or(&[])) {
            if let Some(nominal) = vv.nominal_of(i) {
                p.set(vv.id, nominal * f);
            }
        }
        if let Some((vv, f)) = over
            && vv.nominal_of(i).is_some()
        {
            p.set(vv.id, p.get(vv.id) * f);
        }
        p
    }

    pub fn to_opt(&self, v: &[f64]) -> Vec<f64> {
        to_log(v, &self.log)
    }
    pub fn from_opt(&self, z: &[f64]) -> Vec<f64> {
        from_log(z, &self.log)
    }

    /// The surface model for a full parameter vector.
    pub(super) fn surface_of(&self, values: &[f64]) -> SurfaceModel {
        let mut s = self.pem.surface;
        for (p, v) in self.extra.iter().zip(&values[self.fit.free.len()..]) {
            p.set(&mut s, *v);
        }
        s
    }

    /// Runs the filter over every run: per run, the innovations in the likelihood in time
    /// order. Runs go in parallel and are put together in order (thread-count independent).
    pub(super) fn innovations(&self, values: &[f64]) -> Result<Vec<Vec<Innov>>, IdentError> {
        self.innovations_with(values, None)
    }

    /// [`PemProblem::innovations`] with `over` in place of a vehicle value.
    fn innovations_with(
        &self,
        values: &[f64],
        over: Option<(&VehicleValue, f64)>,
    ) -> Result<Vec<Vec<Innov>>, IdentError> {
        self.innovations_on(values, over, &self.surface_of(values))
    }

    /// [`PemProblem::innovations_with`] on `surface` instead of the one of `values`.
    pub(super) fn innovations_on(
        &self,
        values: &[f64],
        over: Option<(&VehicleValue, f64)>,
        surface: &SurfaceModel,
    ) -> Result<Vec<Vec<Innov>>, IdentError> {
        use rayon::prelude::*;
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        self.runs
            .par_iter()
            .enumerate()
            .map(|(i, run)| {
                let p = self.params_for(i, values, over);
                filter_run(run, &p, surface, None).map_err(|source| IdentError::Filter {
                    run: run.name.clone(),
                    parameters: named_values(&self.names(), values),
                    source,
                })
            })
            .collect()
    }

    /// Residuals whose squares sum to the negative log-likelihood (up to a constant): per
    /// run, first every `e/√S`, then every `√ln(S/R)`; then, per estimated vehicle value,
    /// its factor's prior `(f − 1)/σ` (so the sum is the negative log-posterior).
    pub(super) fn residuals_of(&self, outs: &[Vec<Innov>], values: &[f64]) -> Vec<f64> {
        let mut r = Vec::with_capacity(2 * outs.iter().map(Vec::len).sum::<usize>());
        for (run, innov) in self.runs.iter().zip(outs) {
            r.extend(innov.iter().map(|i| i.e / i.s.sqrt()));
            r.extend(
                innov
                    .iter()
                    .map(|i| (i.s / run.r[i.ch as usize]).ln().max(0.0).sqrt()),
            );
        }
        let off = self.vehicle_offset();
        for (vv, v) in self.vehicle.iter().zip(values.get(off..).unwrap_or(&[])) {
            r.push((v - 1.0) / vv.sigma);
        }
        r
    }

    pub(super) fn residuals(&self, values: &[f64]) -> Result<Vec<f64>, IdentError> {
        Ok(self.residuals_of(&self.innovations(values)?, values))
    }

    /// The rows of the prior residuals, at the end of the residual vector.
    pub(super) fn prior_rows(&self, len: usize) -> std::ops::Range<usize> {
        len - self.vehicle.len()..len
    }

    /// Per innovation in the likelihood, the indices of its two residuals: run after run,
    /// the residuals are the run's `e/√S` and then as many `√ln(S/R)`.
    fn row_pairs(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let mut offset = 0;
        self.runs.iter().flat_map(move |run| {
            let n = run.meas.len() - run.first.min(run.meas.len());
            let start = offset;
            offset += 2 * n;
            (start..start + n).map(move |a| (a, a + n))
        })
    }

    /// What the Jacobian is taken of: the residuals with `ln(S/R)` in place of its root,
    /// which is smooth where `S` approaches `R`.
    fn log_variances(&self, values: &[f64]) -> Result<Vec<f64>, IdentError> {
        let mut r = self.residuals(values)?;
        self.square_the_roots(&mut r);
        Ok(r)
    }

    /// `√ln(S/R)` → `ln(S/R)` in a residual vector.
    fn square_the_roots(&self, r: &mut [f64]) {
        for (_, b) in self.row_pairs() {
            r[b] *= r[b];
        }
    }

    /// The working residuals of Fisher scoring that go with the Jacobian's rows: `e/√S`
    /// and `(1 − e²/S)/√2`, so that `Jᵀw` is the gradient of the negative log-likelihood.
    pub(super) fn working_residuals(&self, r: &[f64]) -> Vec<f64> {
        let mut w = r.to_vec();
        for (a, b) in self.row_pairs() {
            w[b] = (1.0 - r[a] * r[a]) / std::f64::consts::SQRT_2;
        }
        w
    }

    /// The negative log-likelihood of run `run` alone at `values` (`½ Σ e²/S + ln S`), with
    /// the measurements of `shifted` (channel names) moved earlier by `offset` s, as if
    /// their source lagged by that much. Only the shifted channels' measurements whose own
    /// instants lie in `window` (s) are kept, at every offset, and no measurement after
    /// the window's end, so that likelihoods at different offsets sum the same terms and
    /// compare, and the pass stops at the window's end ([`crate::clock`]).
    pub fn run_nll_shifted(
        &self,
        values: &[f64],
        run: usize,
        shifted: &[&str],
        offset: f64,
        window: (f64, f64),
    ) -> Result<f64, IdentError> {
        let base = self
            .runs
            .get(run)
            .ok_or(IdentError::NoFitRun { index: run })?;
        let which: Vec<u8> = CHANNELS
            .iter()
            .enumerate()
            .filter(|(_, c)| shifted.contains(c))
            .map(|(i, _)| i as u8)
            .collect();
        let mut r = base.clone();
        r.meas = base
            .meas
            .iter()
            .filter_map(|m| {
                if !which.contains(&m.ch) {
                    return (m.t <= window.1).then_some(*m);
                }
                (m.t >= window.0 && m.t <= window.1).then_some(Meas {
                    t: m.t - offset,
                    ..*m
                })
            })
            .collect();
        r.meas.sort_by(|a, b| a.t.total_cmp(&b.t));
        r.first = r.meas.partition_point(|m| m.t < self.pem.burn_in);
        let p = self.params_for(run, values, None);
        let innov = filter_run(&r, &p, &self.surface_of(values), None).map_err(|source| {
            IdentError::Filter {
                run: r.name.clone(),
                parameters: named_values(&self.names(), values),
                source,
            }
        })?;
        Ok(innov
            .iter()
            .map(|i| 0.5 * (i.e * i.e / i.s + i.s.ln()))
            .sum())
    }

    /// Names of the full parameter vector (a vehicle value's factor by the value's name).
    pub fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = self.fit.free.iter().map(|id| id.name().into()).collect();
        n.extend(self.extra.iter().map(|p| p.name().into()));
        n.extend(self.vehicle.iter().map(|v| v.label()));
        n
    }

    /// Per held vehicle value, the Jacobian column (Fisher-scoring form, as
    /// [`Jacobian::jacobian`]'s) of the residuals at `values` (`base`, as
    /// [`PemProblem::residuals`] gives them there) with respect to the log of that value: one
    /// filter pass each, in parallel.
    pub(super) fn held_columns(
        &self,
        values: &[f64],
        base: &[f64],
    ) -> Result<Mat<f64>, IdentError> {
        let h: f64 = 1e-5;
        self.difference_columns(values, base, &self.held, |vv| {
            Ok((self.innovations_with(values, Some((vv, h.exp())))?, h))
        })
    }

    /// Per surface model of `alternatives`, with the step `h` it lies at in a coordinate of
    /// its own, the Jacobian column (Fisher-scoring form) of the residuals at `values`
    /// (`base`, as [`PemProblem::residuals`] gives them there) towards it, `(r(alt) − r)/h`:
    /// one filter pass each, in parallel.
    pub(super) fn surface_columns(
        &self,
        values: &[f64],
        base: &[f64],
        alternatives: &[(SurfaceModel, f64)],
    ) -> Result<Mat<f64>, IdentError> {
        self.difference_columns(values, base, alternatives, |(surface, h)| {
            Ok((self.innovations_on(values, None, surface)?, *h))
        })
    }

    /// Per item, a forward-difference Jacobian column in Fisher-scoring form: `pass` gives
    /// the innovations at the item's point and the step to it from `values` (where `base`
    /// are the residuals).
    fn difference_columns<T: Sync>(
        &self,
        values: &[f64],
        base: &[f64],
        items: &[T],
        pass: impl Fn(&T) -> Result<(Vec<Vec<Innov>>, f64), IdentError> + Sync,
    ) -> Result<Mat<f64>, IdentError> {
        use rayon::prelude::*;
        let n = base.len();
        let mut r0 = base.to_vec();
        self.square_the_roots(&mut r0);
        let cols: Vec<Vec<f64>> = items
            .par_iter()
            .map(|item| {
                let (outs, h) = pass(item)?;
                let mut r = self.residuals_of(&outs, values);
                self.square_the_roots(&mut r);
                Ok(r.iter().zip(&r0).map(|(a, b)| (a - b) / h).collect())
            })
            .collect::<Result<_, IdentError>>()?;
        let mut j = Mat::from_fn(n, items.len(), |k, i| cols[i][k]);
        self.fisher_form(&mut j, base);
        Ok(j)
    }

    /// A Jacobian of [`PemProblem::log_variances`] turned into Fisher-scoring form, `r0` the
    /// residuals (with the roots) where it was taken.
    fn fisher_form(&self, j: &mut Mat<f64>, r0: &[f64]) {
        for (a, b) in self.row_pairs() {
            for c in 0..j.ncols() {
                let dln = j[(b, c)];
                j[(a, c)] += 0.5 * r0[a] * dln;
                j[(b, c)] = dln / std::f64::consts::SQRT_2;
            }
        }
    }
}

impl Operator for PemProblem<'_> {
    type Param = Vec<f64>;
    type Output = Vec<f64>;
    /// The residuals at `z`: the remembered ones when they are for `z` (the solver starts
    /// where the fit evaluated the initial likelihood), else evaluated and remembered.
    fn apply(&self, z: &Vec<f64>) -> Result<Vec<f64>, Error> {
        self.last
            .base(z, |x: &[f64]| Ok(self.residuals(&self.from_opt(x))?))
    }
}

/// The Jacobian in Fisher-scoring form: per innovation the rows `∂e/√S` (that is
/// `∂(e/√S) + ½ (e/√S) ∂ln S`) and `∂ln S/√2`, whose `JᵀJ` is the Fisher information of the
/// Gaussian likelihood. The rows of plain Gauss–Newton, `∂(e/√S)` and `∂√ln(S/R)`, put
/// `(∂ln S)²/(4 ln(S/R))` in place of `½(∂ln S)²`: where `S` is mostly measurement noise
/// (`S/R` near 1) that overstates the curvature along everything that moves `S` many times
/// over. On the open set Fisher scoring took 18 iterations and 156 evaluations where
/// Gauss–Newton took 22 and 187.
impl Jacobian for PemProblem<'_> {
    type Param = Vec<f64>;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, z: &Vec<f64>) -> Result<Mat<f64>, Error> {
        {
            let mut seeded = self.seeded.lock().expect("no panic holds this lock");
            if seeded.as_ref().is_some_and(|(at, _)| at == z) {
                return Ok(seeded.take().expect("checked").1);
            }
        }
        let upper = self.to_opt(&self.upper);
        let r0 = self
            .last
            .base(z, |x: &[f64]| Ok(self.residuals(&self.from_opt(x))?))?;
        let mut base = r0.clone();
        self.square_the_roots(&mut base);
        let mut j = crate::lm::fd_jacobian(
            &|x: &[f64]| Ok(self.log_variances(&self.from_opt(x))?),
            z,
            &base,
            &upper,
            1e-5,
        )?;
        self.fisher_form(&mut j, &r0);
        Ok(j)
    }
}

/// Fisher scoring (the working residuals of `PemProblem::working_residuals`).
impl WorkingResiduals for PemProblem<'_> {
    fn working(&self, r: &[f64]) -> Option<Vec<f64>> {
        Some(self.working_residuals(r))
    }

    /// The Jacobian's rows are derivatives of `e/√S₀` (`S₀` held at `r`'s point) and
    /// `ln S/√2`.
    fn model_change(&self, r: &[f64], r_new: &[f64]) -> Vec<f64> {
        let mut d = vec![0.0; r.len()];
        for k in self.prior_rows(r.len()) {
            d[k] = r_new[k] - r[k];
        }
        for (a, b) in self.row_pairs() {
            let dln = r_new[b] * r_new[b] - r[b] * r[b];
            d[a] = r_new[a] * (0.5 * dln).exp() - r[a];
            d[b] = dln / std::f64::consts::SQRT_2;
        }
        d
    }
}
