//! The report's tables: parameters, data quality, fit quality, on/off reductions and the
//! calibration.

use super::inputs::ReportInputs;
use sandvib_report::Section;

/// Why a0's and a1's intervals are wider than their standard errors say, when the fit held
/// them to the line through the loads' static sinkages (`sandvib_ident::pem::fit`); empty
/// otherwise.
fn load_line_text(res: &sandvib_ident::FitResult) -> String {
    let Some(l) = res.pem.as_ref().and_then(|p| p.load_sinkages.as_ref()) else {
        return String::new();
    };
    let at: Vec<String> = l
        .loads
        .iter()
        .zip(&l.sum)
        .zip(&l.sum_std)
        .map(|((f, s), sd)| format!("{f:.0} N: {s:.4e} ± {sd:.1e} m"))
        .collect();
    let scatter = l.scatter_note().map_or(String::new(), |n| {
        format!(" The runs' own static levels {n}.")
    });
    format!(
        " The intervals of a0 and a1 also hold the line through the static sinkages a0 F_z + a1 at the fit runs' {} loads ({}), its slope a0 in [{:.4e}, {:.4e}] and intercept a1 in [{:.4e}, {:.4e}]: the likelihood's own reading of the split from the dynamics is biased, so it is not trusted alone.{scatter}",
        l.loads.len(),
        at.join(", "),
        l.a0_ci95.0,
        l.a0_ci95.1,
        l.a1_ci95.0,
        l.a1_ci95.1
    )
}

/// The surface the filter tracked under the runs, at the estimate, and what of it the fit
/// estimated because the data asked (`prediction_error.mismatch[].estimated`); empty for an
/// output-error fit.
fn surface_text(res: &sandvib_ident::FitResult) -> String {
    let Some(p) = res.pem.as_ref() else {
        return String::new();
    };
    let m = &p.model;
    let growth = if m.rms_growth_free || m.rms_growth != 1.0 {
        format!(", its RMS times {:.3} per 100 m along a run", m.rms_growth)
    } else {
        String::new()
    };
    let notes = sandvib_ident::pem::mismatch::estimated_notes(res);
    format!(
        " The surface under the runs (the filter's model at the estimate): height {:.2} mm RMS, low-pass corner {:.2} m, longest wavelength {:.1} m{growth}.{}",
        1e3 * p.surface_rms,
        m.wavelength_min,
        m.wavelength_max,
        notes
            .iter()
            .map(|n| {
                let mut c = n.chars();
                let first: String = c
                    .next()
                    .map(|f| f.to_uppercase().collect())
                    .unwrap_or_default();
                format!(" {first}{}.", c.as_str())
            })
            .collect::<String>()
    )
}

/// The report's tables: parameters, data quality, fit quality, on/off reductions,
/// calibration.
pub(super) fn sections(r: &ReportInputs<'_>) -> Vec<Section> {
    let mut out = vec![parameters_section(r)];
    if !r.fit.result.vehicle.is_empty() {
        out.push(vehicle_section(r));
        out.push(uncertainty_section(r));
    }
    out.extend([
        data_quality_section(r),
        fit_quality_section(r),
        reductions_section(r),
        calibration_section(r),
    ]);
    out
}

/// Every vehicle value with a tolerance: the file's value and tolerance, what the fit used,
/// and whether the data determine it.
fn vehicle_section(r: &ReportInputs<'_>) -> Section {
    let rows = r
        .fit
        .report
        .vehicle
        .iter()
        .map(|v| {
            vec![
                v.name.clone(),
                v.runs.join(", "),
                format!("{:.5e}", v.prior),
                format!("{:.2} %", 100.0 * v.tolerance / v.prior.abs()),
                format!("{:.5e}", v.estimate),
                format!("[{:.5e}, {:.5e}]", v.ci95[0], v.ci95[1]),
                v.status.clone(),
                v.information_ratio
                    .map_or("-".into(), |x| format!("{x:.3e}")),
                v.information_ratio_given
                    .map_or("-".into(), |x| format!("{x:.3e}")),
                v.unit.clone(),
            ]
        })
        .collect();
    Section {
        title: "Vehicle values".into(),
        text: format!(
            "Each vehicle value's tolerance (1σ: from the vehicle file, else the documented default) is a prior: where the data's information about it is at least {} times its tolerance's (the information ratio), and at least {} times with the values of larger ratios that are estimated profiled out (given the others), it is estimated with the sand; else it is kept at the file's value and its tolerance widens the parameters' intervals.",
            sandvib_ident::pem::vehicle::DETERMINED_RATIO,
            sandvib_ident::pem::vehicle::JOINTLY_DETERMINED_RATIO
        ),
        header: [
            "value",
            "runs",
            "file",
            "tolerance",
            "used",
            "95 % interval",
            "status",
            "information ratio",
            "given the others",
            "unit",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    }
}

/// Per parameter, its standard error from the data and from the vehicle values whose
/// tolerance contributes most.
fn uncertainty_section(r: &ReportInputs<'_>) -> Section {
    let rows = r
        .fit
        .report
        .uncertainty
        .iter()
        .map(|(name, u)| {
            let mut top: Vec<(&String, &f64)> = u.from_vehicle.iter().collect();
            top.sort_by(|a, b| b.1.total_cmp(a.1));
            let named: Vec<String> = top
                .iter()
                .take(3)
                .map(|(l, v)| format!("{l} {v:.2e}"))
                .collect();
            let total =
                (u.from_data.powi(2) + u.from_vehicle.values().map(|v| v * v).sum::<f64>()).sqrt();
            vec![
                name.clone(),
                format!("{total:.3e}"),
                format!("{:.3e}", u.from_data),
                named.join(", "),
            ]
        })
        .collect();
    Section {
        title: "Where the uncertainty comes from".into(),
        text: "Each parameter's standard error split into the part from the measurement noise and the surface, and the part from each vehicle value's tolerance (their squares add up): a vehicle value named here is worth measuring better.".into(),
        header: ["parameter", "std error", "from the data", "largest from vehicle values"]
            .map(String::from)
            .to_vec(),
        rows,
    }
}

/// The estimates, their standard errors, intervals and starts, with the fit's warnings.
fn parameters_section(r: &ReportInputs<'_>) -> Section {
    let fit = r.fit;
    let res = &fit.result;
    let mut rows = Vec::new();
    for (i, id) in fit.settings.free.iter().enumerate() {
        let info = id.info();
        rows.push(vec![
            info.name.to_string(),
            format!("{:.5e}", res.estimate[i]),
            format!("{:.3e}", res.std_error[i]),
            format!("[{:.5e}, {:.5e}]", res.ci95[i].0, res.ci95[i].1),
            format!("{:.5e}", fit.settings.initial[i]),
            info.unit.to_string(),
        ]);
    }
    Section {
        title: "Parameters".into(),
        text: format!(
            "Fitted to {} run(s) in {} iterations ({} simulations); cost {:.4e} → {:.4e}. {}{}{}",
            fit.runs.len(),
            res.iterations,
            res.simulations,
            res.cost_initial,
            res.cost_final,
            if res.warnings.is_empty() {
                "No identifiability warnings.".to_string()
            } else {
                format!(
                    "Warnings: {}.",
                    res.warnings
                        .iter()
                        .map(|w| w.message.as_str())
                        .collect::<Vec<_>>()
                        .join("; ")
                )
            },
            load_line_text(res),
            surface_text(res)
        ),
        header: [
            "parameter",
            "estimate",
            "std error",
            "95 % interval",
            "start",
            "unit",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    }
}

/// The fit percent of every fit run and channel.
fn fit_quality_section(r: &ReportInputs<'_>) -> Section {
    let fit = r.fit;
    let mut fits = Vec::new();
    for (run, per) in fit.runs.iter().zip(&fit.result.fit_percent) {
        let mut row = vec![run.data.name.clone()];
        row.extend(
            per.iter()
                .map(|v| v.map_or("-".into(), |v| format!("{v:.2}"))),
        );
        fits.push(row);
    }
    let mut header = vec!["run".to_string()];
    header.extend(
        fit.settings
            .channels
            .iter()
            .map(|(c, _)| format!("{c} (%)")),
    );
    Section {
        title: "Fit quality of the fit runs".into(),
        text: "Fit percent over the windows (SPEC §7): 100 is a perfect match, 0 no better than the mean.".into(),
        header,
        rows: fits,
    }
}

/// The on/off pairs' reductions: measured, simulated, noise-free and predicted.
fn reductions_section(r: &ReportInputs<'_>) -> Section {
    let validation = r.validation;
    let mut pair_rows = Vec::new();
    for pr in &validation.pairs {
        pair_rows.push(vec![
            format!(
                "{} vs {}",
                validation.runs[pr.on].name, validation.runs[pr.off].name
            ),
            format!("{:.1}", pr.measured_db.0),
            format!("{:.1}", pr.simulated_db.0),
            format!("{:.1}", pr.simulated_noise_free_db.0),
            format!("{:.1}", pr.predicted_db.0),
            format!("{:.1}", pr.measured_db.1),
            format!("{:.1}", pr.simulated_db.1),
            format!("{:.1}", pr.simulated_noise_free_db.1),
            format!("{:.1}", pr.predicted_db.1),
        ]);
    }
    Section {
        title: "On/off reductions".into(),
        text: "Band RMS reduction 20 log10(off/on) in [f_p1/√2, f_p1·√2], dB: measured; simulated with the recorded calibration through the virtual sensors (comparable with the measurement, whose on-run band is largely sensor noise) and noise-free; predicted with the new calibration (noise-free: the controller's physical effect).".into(),
        header: [
            "pair",
            "body measured",
            "body simulated",
            "body sim. noise-free",
            "body new cal.",
            "slip measured",
            "slip simulated",
            "slip sim. noise-free",
            "slip new cal.",
        ]
        .map(String::from)
        .to_vec(),
        rows: pair_rows,
    }
}

/// The controller's design figures and where the files are.
fn calibration_section(r: &ReportInputs<'_>) -> Section {
    let cal = &r.calibration.calibration;
    Section {
        title: "Calibration".into(),
        text: format!(
            "calibration.dcm and calibration.json: ω_p1 = {:.4} rad/s ({:.4} Hz), ζ_p1 = {:.4}, ω_z1 = {:.4} rad/s, ζ_z1 = {:.4}, M_p1 = {:.4}, k = {}, T_s = {} s.",
            cal.omega_p1,
            cal.omega_p1 / std::f64::consts::TAU,
            cal.zeta_p1,
            cal.omega_z1,
            cal.zeta_z1,
            cal.m_p1,
            cal.k,
            cal.ts
        ),
        ..Default::default()
    }
}

/// What ingest found in every run (masks, gaps, sorted and duplicate samples, files) and
/// the clock offsets the fit estimated.
fn data_quality_section(r: &ReportInputs<'_>) -> Section {
    use crate::data_quality::{RunQuality, table};
    let runs: Vec<RunQuality> = r
        .file
        .pipeline
        .runs
        .iter()
        .zip(r.ingested)
        .map(|(entry, (name, ing))| {
            RunQuality::of(name, entry.log.0.len(), ing).with_offsets(&r.fit.offsets)
        })
        .collect();
    let (header, rows) = table(&runs);
    let text = if rows.is_empty() {
        "Every sample of every run was used: no value masked, no gap, nothing sorted or dropped, every source's clock within its interval of the powertrain's.".to_string()
    } else {
        "Masked samples are left out of the fit and of every check (red on the time-series figures); short gaps are interpolated across; clock offsets are the likelihood's estimate of how much a source lags the powertrain clock (compensated ones were taken out before the final fit). Rows only where something was found.".to_string()
    };
    Section {
        title: "Data quality".into(),
        text,
        header,
        rows,
    }
}
