//! The refits of a static split: the other parameters fitted again with the split of the
//! static sinkage held at either end of its line, so that their intervals hold both.

use super::maximize::{Stage, fit_once};
use super::prepare::PemSettings;
use super::surface::pem_at_estimate;
use super::vehicle::VehicleSplit;
use crate::estimates::{FitResult, IntervalMethod};
use crate::settings::{FitRun, FitSettings, ProgressFn};
use sandvib_model::{ParamId, Warning, WarningCode};

/// The split's line: a0 and a1 by index among the free parameters, and the two ends
/// `(a0, a1)` of the line at the estimated sinkage.
#[derive(Debug, Clone, Copy)]
pub(super) struct Ends {
    pub(super) ia0: usize,
    pub(super) ia1: usize,
    pub(super) at: [(f64, f64); 2],
}

/// An end of the line whose a0 is within this fraction of the estimate's is the estimate
/// itself, and not refitted.
const SAME_SPLIT: f64 = 0.01;

/// What the refits at the ends of the split's line gave.
#[derive(Debug, Default)]
pub(super) struct Refits {
    /// The splits `(a0, a1)` refitted.
    pub(super) ends: Vec<(f64, f64)>,
    /// A `refit_failed` warning per end whose refit failed.
    pub(super) failed: Vec<Warning>,
}

/// The other parameters refitted with the split held at either end (S at its estimate), from
/// the estimate; an end within 1 % of the estimate's a0 is the estimate itself. Every
/// other parameter's interval (and the surface RMS's) is widened to hold the refits'.
pub(super) fn refit_at_ends(
    split: Ends,
    (runs, vehicle): (&[FitRun], &VehicleSplit),
    fit: &FitSettings,
    pem: &PemSettings,
    progress: Option<ProgressFn>,
    res: &mut FitResult,
) -> Refits {
    let (ia0, ia1) = (split.ia0, split.ia1);
    let keep: Vec<usize> = (0..fit.free.len())
        .filter(|i| *i != ia0 && *i != ia1)
        .collect();
    let pick = |v: &[f64]| keep.iter().map(|i| v[*i]).collect::<Vec<f64>>();
    let sub = FitSettings {
        free: keep.iter().map(|i| fit.free[*i]).collect(),
        initial: pick(&res.estimate),
        lower: pick(&fit.lower),
        upper: pick(&fit.upper),
        ..fit.clone()
    };
    let sub_pem = pem_at_estimate(pem, res);
    let mut out = Refits::default();
    for (a0, a1) in split.at {
        if ((a0 - res.estimate[ia0]) / res.estimate[ia0]).abs() < SAME_SPLIT {
            continue;
        }
        let held: Vec<FitRun> = runs
            .iter()
            .map(|r| {
                let mut r = r.clone();
                r.params.set(ParamId::A0, a0);
                r.params.set(ParamId::A1, a1);
                r
            })
            .collect();
        let (n0, n1) = (res.names[ia0], res.names[ia1]);
        let shown = vec![(n0, a0), (n1, a1)];
        // A refit that fails (the filter can diverge at an end of the line) leaves the
        // fit's own result and says which end its intervals do not hold.
        let stage = Stage {
            held: shown,
            from_estimate: true,
            ..Stage::start(vehicle)
        };
        let end = match fit_once(&held, &sub, &sub_pem, progress.clone(), &stage) {
            Ok(end) => end,
            Err(e) => {
                out.failed.push(
                    Warning::new(
                        WarningCode::RefitFailed,
                        format!(
                            "the refit with {n0} = {a0:.4e}, {n1} = {a1:.4e} failed ({}), so the intervals do not hold that end of the line",
                            crate::error::chain(&e)
                        ),
                    )
                    .parameters([n0, n1]),
                );
                continue;
            }
        };
        for (k, i) in keep.iter().enumerate() {
            let (l, h) = end.ci95[k];
            let c = &mut res.ci95[*i];
            let widened = (c.0.min(l), c.1.max(h));
            if widened != *c {
                res.interval[*i] = IntervalMethod::StaticSplit;
                res.interval_std_error[*i] = None;
            }
            *c = widened;
        }
        let end_ci = end.pem.as_ref().and_then(|e| e.surface_rms_ci95);
        if let (Some(c), Some((l, h))) = (
            res.pem.as_mut().and_then(|m| m.surface_rms_ci95.as_mut()),
            end_ci,
        ) {
            *c = (c.0.min(l), c.1.max(h));
        }
        res.simulations += end.simulations;
        out.ends.push((a0, a1));
    }
    out
}
