//! The report's figures, each described as panels of plain numbers from the stages' results.

use super::inputs::ReportInputs;
use crate::config::{Control, Role};
use crate::error::Result;
use crate::stage::calibrate::CalibrationStage;
use crate::stage::fit::FitStage;
use crate::stage::simulate::ScenarioRun;
use crate::stage::validate::{RunOutcome, SPECTRA_FIGURE, run_figure};
use sandvib_ident::output_error::Compared;
use sandvib_ident::pem::InnovationStats;
use sandvib_ident::replay::{FreeRun, autocorrelation};
use sandvib_model::control::FILTER_NAMES;
use sandvib_model::signal::welch;
use sandvib_model::{Gp, Region};
use sandvib_report::{Figure, HeatmapPanel, IntervalPanel, LinePanel, Panel, Series};

fn lines(title: &str, x_label: &str, y_label: &str, series: Vec<Series>) -> Panel {
    Panel::Lines(LinePanel {
        title: title.into(),
        x_label: x_label.into(),
        y_label: y_label.into(),
        series,
        ..Default::default()
    })
}

/// The compared channels of the time-series figures: name, axis label, scale to plot units.
const TIME_CHANNELS: [(&str, &str, f64); 4] = [
    ("motor_torque", "motor torque (Nm)", 1.0),
    ("motor_speed", "motor speed (rad/s)", 1.0),
    ("wheel_speed", "wheel speed (rad/s)", 1.0),
    ("accel_body", "body acceleration (m/s²)", 1.0),
];

fn time_panels(
    run: &RunOutcome,
    d: &sandvib_model::RunData,
    extra: Option<(&str, &FreeRun)>,
) -> Vec<Panel> {
    let t = d.t.clone();
    TIME_CHANNELS
        .iter()
        .map(|(ch, label, k)| {
            let mut series = Vec::new();
            if let Some(m) = d.signal(ch) {
                series.push(Series::new(
                    "measured",
                    t.clone(),
                    m.iter().map(|v| v * k).collect(),
                ));
            }
            if let Some(s) = run.free.channel(ch) {
                series.push(Series::new(
                    "simulated",
                    run.free.t.clone(),
                    s.iter().map(|v| v * k).collect(),
                ));
            }
            if let Some((name, fr)) = extra
                && let Some(s) = fr.channel(ch)
            {
                series.push(
                    Series::new(name, fr.t.clone(), s.iter().map(|v| v * k).collect()).dashed(),
                );
            }
            let state = match run.control {
                Control::Off => "controller off",
                Control::On => "controller on",
            };
            let mut panel = lines(
                &format!("{} ({state})", run.name),
                "time (s)",
                label,
                series,
            );
            if let Panel::Lines(p) = &mut panel {
                // Where the measured trace is interpolated across masked samples.
                p.masked = d
                    .masks
                    .iter()
                    .filter(|m| m.channel == *ch)
                    .map(|m| (m.start, m.end))
                    .collect();
            }
            panel
        })
        .collect()
}

/// Interleaves two columns of panels row by row.
fn side_by_side(left: Vec<Panel>, right: Vec<Panel>) -> Vec<Panel> {
    left.into_iter()
        .zip(right)
        .flat_map(|(a, b)| [a, b])
        .collect()
}

fn psd_db(x: &[f64], rate: f64, segment: usize) -> (Vec<f64>, Vec<f64>) {
    let s = welch(x, rate, segment);
    let keep: Vec<usize> = (0..s.freq.len()).filter(|&i| s.freq[i] <= 10.0).collect();
    (
        keep.iter().map(|&i| s.freq[i]).collect(),
        keep.iter()
            .map(|&i| 10.0 * s.psd[i].max(1e-30).log10())
            .collect(),
    )
}

fn log_freqs(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let (a, b) = (lo.log10(), hi.log10());
    (0..n)
        .map(|i| a + (b - a) * i as f64 / (n - 1) as f64)
        .collect()
}

/// Phase of (re, im) pairs in degrees, unwrapped so that it does not jump by 360°.
fn unwrap_phase_deg(z: &[(f64, f64)]) -> Vec<f64> {
    let mut out = Vec::with_capacity(z.len());
    let mut prev = 0.0;
    let mut offset = 0.0;
    for (i, c) in z.iter().enumerate() {
        let mut ph = c.1.atan2(c.0).to_degrees() + offset;
        if i > 0 {
            while ph - prev > 180.0 {
                ph -= 360.0;
                offset -= 360.0;
            }
            while ph - prev < -180.0 {
                ph += 360.0;
                offset += 360.0;
            }
        }
        prev = ph;
        out.push(ph);
    }
    out
}

/// Parameters with their intervals, and their correlations.
pub(super) fn parameters_figure(fit: &FitStage) -> Figure {
    let res = &fit.result;
    let names: Vec<String> = res.names.iter().map(|s| s.to_string()).collect();

    let est = &res.estimate;
    let rel = |v: f64, i: usize| v / est[i];
    Figure {
        name: "parameters".into(),
        title: "Fitted parameters and their correlations".into(),
        caption: "Left: each estimate with its 95 % interval, relative to the estimate (1 = the estimate), and the starting value. Right: correlations of the estimates; |r| > 0.95 means the data know a combination of the two better than either (the warnings say which when each is known to ±50 %).".into(),
        columns: 2,
        panel_size: (560, 420),
        panels: vec![
            Panel::Intervals(IntervalPanel {
                title: "estimates, 95 % intervals".into(),
                y_label: "value / estimate".into(),
                names: names.clone(),
                estimate: vec![1.0; est.len()],
                low: res.ci95.iter().enumerate().map(|(i, c)| rel(c.0, i)).collect(),
                high: res.ci95.iter().enumerate().map(|(i, c)| rel(c.1, i)).collect(),
                other: Some((
                    "start".into(),
                    fit.settings
                        .initial
                        .iter()
                        .enumerate()
                        .map(|(i, v)| rel(*v, i))
                        .collect(),
                )),
                ..IntervalPanel::default()
            }),
            Panel::Heatmap(HeatmapPanel {
                title: "correlation matrix".into(),
                names: names.clone(),
                matrix: res.correlation.clone(),
            }),
        ],
    }
}

/// Time series: each on-run beside its off-run (paper Fig. 13/14) with its band-passed
/// view, then any other held-out run on its own. Returns which runs got a figure.
pub(super) fn time_series_figures(
    r: &ReportInputs<'_>,
    figures: &mut Vec<Figure>,
) -> Result<Vec<bool>> {
    let (validation, ingested, pipeline) = (r.validation, r.ingested, &r.file.pipeline);
    let mut shown = vec![false; validation.runs.len()];
    for pair in &validation.pairs {
        let (off, on) = (&validation.runs[pair.off], &validation.runs[pair.on]);
        figures.push(band_passed_figure(off, on, ingested)?);
        let left = time_panels(off, &ingested[off.index].1.run, None);
        let right = time_panels(
            on,
            &ingested[on.index].1.run,
            Some(("simulated, new calibration", &pair.predicted)),
        );
        shown[pair.off] = true;
        shown[pair.on] = true;
        figures.push(Figure {
            name: run_figure(pipeline, &on.name),
            title: format!("{} (off) and {} (on): measured and simulated", off.name, on.name),
            caption: format!(
                "Left: controller off, right: controller on with the calibration the run was recorded with (dashed: the new calibration on the same request). Measured body-acceleration reduction {:.1} dB, simulated {:.1} dB, predicted with the new calibration {:.1} dB.",
                pair.measured_db.0, pair.simulated_db.0, pair.predicted_db.0
            ),
            columns: 2,
            panel_size: (600, 260),
            panels: side_by_side(left, right),
        });
    }
    for (i, run) in validation.runs.iter().enumerate() {
        if shown[i] || run.role != Role::Validate {
            continue;
        }
        figures.push(Figure {
            name: run_figure(pipeline, &run.name),
            title: format!("{}: measured and simulated", run.name),
            caption:
                "A held-out run replayed with the fitted model, driven by the measured torque."
                    .into(),
            columns: 2,
            panel_size: (600, 260),
            panels: time_panels(run, &ingested[run.index].1.run, None),
        });
    }
    Ok(shown)
}

/// Body-acceleration spectra: each off/on pair in one panel (off and on in their own
/// colours, measured solid, simulated dashed), the band of the reductions shaded and the
/// reductions in the title; every other held-out run (and any run with a time-series
/// figure) on its own.
pub(super) fn spectra_figure(r: &ReportInputs<'_>, shown: &[bool]) -> Option<Figure> {
    let (validation, ingested) = (r.validation, r.ingested);
    let psd_of = |r: &RunOutcome, x: &[f64]| {
        let d = &ingested[r.index].1.run;
        psd_db(r.spectral.tail(x, d.rate), d.rate, r.spectral.segment)
    };
    let measured_body = |r: &RunOutcome| {
        ingested[r.index]
            .1
            .run
            .signal("accel_body")
            .unwrap_or(&[])
            .to_vec()
    };
    let simulated_body = |r: &RunOutcome| r.free.channel("accel_body").unwrap_or(&[]).to_vec();
    let mut spectra: Vec<Panel> = Vec::new();
    let mut in_pair = vec![false; validation.runs.len()];
    for pair in &validation.pairs {
        let (off, on) = (&validation.runs[pair.off], &validation.runs[pair.on]);
        in_pair[pair.off] = true;
        in_pair[pair.on] = true;
        let mut series = Vec::new();
        for (k, (r, what)) in [(off, "off"), (on, "on")].into_iter().enumerate() {
            let (f, p) = psd_of(r, &measured_body(r));
            series.push(Series::new(format!("{what}, measured"), f, p).color(k));
            let (f, p) = psd_of(r, &simulated_body(r));
            series.push(
                Series::new(format!("{what}, simulated"), f, p)
                    .color(k)
                    .dashed(),
            );
        }
        spectra.push(Panel::Lines(LinePanel {
            title: format!(
                "{} vs {}: −{:.1} dB measured, −{:.1} dB simulated",
                on.name, off.name, pair.measured_db.0, pair.simulated_db.0
            ),
            x_label: "frequency (Hz)".into(),
            y_label: "PSD (dB re 1 (m/s²)²/Hz)".into(),
            series,
            markers: vec![(
                off.spectral.f_p1,
                format!(" f_p1 {:.2} Hz", off.spectral.f_p1),
            )],
            log10_x: false,
            band: Some(off.spectral.band()),
            masked: Vec::new(),
            y_range: None,
        }));
    }
    for r in validation.runs.iter().filter(|r| {
        !in_pair[r.index]
            && (r.role == Role::Validate || r.control == Control::On || shown[r.index])
    }) {
        let (fm, pm) = psd_of(r, &measured_body(r));
        let (fs, ps) = psd_of(r, &simulated_body(r));
        spectra.push(Panel::Lines(LinePanel {
            title: format!(
                "{} ({})",
                r.name,
                if r.control == Control::On {
                    "on"
                } else {
                    "off"
                }
            ),
            x_label: "frequency (Hz)".into(),
            y_label: "PSD (dB re 1 (m/s²)²/Hz)".into(),
            series: vec![
                Series::new("measured", fm, pm),
                Series::new("simulated", fs, ps).dashed(),
            ],
            markers: vec![(r.spectral.f_p1, format!(" f_p1 {:.2} Hz", r.spectral.f_p1))],
            log10_x: false,
            band: Some(r.spectral.band()),
            masked: Vec::new(),
            y_range: None,
        }));
    }
    let first = validation.runs.first()?;
    let d = &ingested[first.index].1.run;
    let resolution = d.rate / first.spectral.segment as f64;
    (!spectra.is_empty()).then(|| Figure {
                name: SPECTRA_FIGURE.into(),
                title: "Body-acceleration spectra (Welch)".into(),
                caption: format!(
                    "Power spectral density of the body acceleration after the start-up (Welch, {} samples per segment: resolution {resolution:.3} Hz). Each off/on pair shares a panel: controller off and on in their own colours, measured solid, simulated dashed. The shaded band [f_p1/√2, f_p1·√2] is where the reductions in the titles (band RMS, off over on) are computed; the dashed line marks f_p1.",
                    first.spectral.segment
                ),
                columns: 3,
                panel_size: (480, 320),
                panels: spectra,
    })
}

/// Bode plot of G_p of the calibration's vehicle (paper Fig. 9).
pub(super) fn bode_plant_figure(r: &ReportInputs<'_>) -> Result<Figure> {
    let (cal_vehicle, cal) = (&r.calibration.vehicle, &r.calibration.calibration);
    let p = r.params[cal_vehicle];
    let f = log_freqs(0.1, 100.0, 400);
    let mut mag = Vec::new();
    let mut phase = Vec::new();
    for (label, region) in [
        ("linear", Region::Linear),
        ("non-linear", Region::NonLinear),
    ] {
        let gp = Gp::new(&p, region)?;
        let hz: Vec<f64> = f.iter().map(|v| 10f64.powf(*v)).collect();
        let z: Vec<(f64, f64)> = gp.response(&hz).iter().map(|c| (c.re, c.im)).collect();
        mag.push(Series::new(
            label,
            f.clone(),
            z.iter().map(|c| 20.0 * c.0.hypot(c.1).log10()).collect(),
        ));
        phase.push(Series::new(label, f.clone(), unwrap_phase_deg(&z)));
    }
    Ok(Figure {
        name: "bode-plant".into(),
        title: format!("G_p(s), motor torque to motor speed, of `{cal_vehicle}` (paper Fig. 9)"),
        caption: "In the non-linear traction region the low resonance moves down to f_p1 ≈ 3 Hz and is lightly damped: the vertical vibration the controller targets.".into(),
        columns: 2,
        panel_size: (560, 360),
        panels: vec![
            Panel::Lines(LinePanel {
                title: "magnitude".into(),
                x_label: "frequency (Hz)".into(),
                y_label: "|G_p| (dB re 1 rad/s per Nm)".into(),
                series: mag,
                markers: vec![(
                    (cal.omega_p1 / std::f64::consts::TAU).log10(),
                    " f_p1".into(),
                )],
                log10_x: true,
                band: None,
                masked: Vec::new(),
                y_range: None,
            }),
            Panel::Lines(LinePanel {
                title: "phase".into(),
                x_label: "frequency (Hz)".into(),
                y_label: "phase (deg)".into(),
                series: phase,
                markers: vec![],
                log10_x: true,
                band: None,
                masked: Vec::new(),
                y_range: None,
            }),
        ],
    })
}

/// Bode plots of the controller filters: the continuous design against the discrete f32
/// coefficients of the calibration.
pub(super) fn bode_controller_figure(c: &CalibrationStage) -> Figure {
    let (design, cal) = (&c.design, &c.calibration);
    let nyq = 0.5 / cal.ts;
    let fz = log_freqs(0.1, 0.95 * nyq, 400);
    let filter_panels: Vec<Panel> = design
        .filters()
        .iter()
        .zip(FILTER_NAMES)
        .map(|((analog, _), name)| {
            let w = |v: f64| std::f64::consts::TAU * 10f64.powf(v);
            let digital = match name {
                "feedforward" => cal.coefficients.feedforward,
                "band_pass" => cal.coefficients.band_pass,
                "observer_1" => cal.coefficients.observer[0],
                _ => cal.coefficients.observer[1],
            };
            Panel::Lines(LinePanel {
                title: name.replace('_', " "),
                x_label: "frequency (Hz)".into(),
                y_label: "magnitude (dB)".into(),
                series: vec![
                    Series::new(
                        "continuous",
                        fz.clone(),
                        fz.iter()
                            .map(|v| 20.0 * analog.response(w(*v)).norm().log10())
                            .collect(),
                    ),
                    Series::new(
                        format!("discrete f32, T_s = {} ms", cal.ts * 1e3),
                        fz.clone(),
                        fz.iter()
                            .map(|v| 20.0 * digital.response(w(*v), cal.ts).norm().log10())
                            .collect(),
                    )
                    .dashed(),
                ],
                markers: vec![((0.25 / cal.ts).log10(), " fs/4".into())],
                log10_x: true,
                band: None,
                masked: Vec::new(),
                y_range: None,
            })
        })
        .collect();
    Figure {
        name: "bode-controller".into(),
        title: "Controller filters: continuous design and discrete ECU coefficients".into(),
        caption: "Each filter of the calibration (Tustin with pre-warping at ω_p1, f32 coefficients) against its continuous form; the synthesis checks require them within 1 % of the peak gain up to fs/4.".into(),
        columns: 2,
        panel_size: (520, 320),
        panels: filter_panels,
    }
}

/// EV versus conventional (paper Fig. 10), when the pipeline simulates both.
pub(super) fn ev_vs_conventional_figure(scenarios: &[ScenarioRun]) -> Option<Figure> {
    if scenarios.len() >= 2 {
        let t_panel = |title: &str, label: &str, pick: fn(&ScenarioRun) -> &Vec<f64>| {
            lines(
                title,
                "time (s)",
                label,
                scenarios
                    .iter()
                    .map(|s| Series::new(s.name.clone(), s.t.clone(), pick(s).to_vec()))
                    .collect(),
            )
        };
        Some(Figure {
            name: "ev-vs-conventional".into(),
            title: "The same wheel torque and surface, EV and conventional vehicle (paper Fig. 10)".into(),
            caption: "The EV's slip speed and body acceleration oscillate near f_p1; the conventional vehicle's do not.".into(),
            columns: 2,
            panel_size: (600, 320),
            panels: vec![
                t_panel("slip speed", "slip speed (m/s)", |s| &s.slip),
                t_panel("body acceleration", "body acceleration (m/s²)", |s| &s.accel_body),
            ],
        })
    } else {
        None
    }
}

fn unit_of(ch: &str) -> &'static str {
    match ch {
        "motor_speed" | "wheel_speed" => "rad/s",
        "vehicle_speed" => "m/s",
        "accel_body" | "accel_tire" => "m/s²",
        "motor_torque" => "Nm",
        _ => "-",
    }
}

/// The windowed output-error fit's residuals over the compared part of every window, and
/// their autocorrelation.
pub(super) fn residuals_figure(fit: &FitStage, rec: &Compared) -> Figure {
    let rate = fit.settings.residual_rate;
    let mut panels = Vec::new();
    let mut acf_series = Vec::new();
    for (c, (ch, _)) in fit.settings.channels.iter().enumerate() {
        let mut series = Vec::new();
        let mut all = Vec::new();
        for (r, run) in rec.iter().zip(&fit.runs) {
            let Some((m, s)) = r.get(c) else { continue };
            let resid: Vec<f64> = m.iter().zip(s).map(|(a, b)| a - b).collect();
            let x: Vec<f64> = (0..resid.len()).map(|k| k as f64 / rate).collect();
            all.extend(&resid);
            series.push(Series::new(run.data.name.clone(), x, resid));
        }
        let acf = autocorrelation(&all, rate as usize);
        acf_series.push(Series::new(
            ch.clone(),
            (0..acf.len()).map(|k| k as f64 / rate).collect(),
            acf,
        ));
        panels.push(lines(
            &format!("residuals: {ch}"),
            "time in the compared windows (s)",
            &format!("measured − simulated ({})", unit_of(ch)),
            series,
        ));
    }
    panels.push(lines(
        "autocorrelation of the residuals",
        "lag (s)",
        "autocorrelation",
        acf_series,
    ));
    Figure {
        name: "residuals".into(),
        title: "Fit residuals and their autocorrelation".into(),
        caption: "Residuals over the compared part of every window, one line per fit run. The autocorrelation shows how long residuals stay correlated; the intervals account for it through an effective sample size.".into(),
        columns: 3,
        panel_size: (520, 340),
        panels,
    }
}

/// The prediction-error fit's normalized innovations `e/√S`, per likelihood channel one
/// panel with a line per run, and their autocorrelation per channel (lags in samples of
/// that channel, shown in seconds at its mean sample interval).
pub(super) fn innovations_figure(stats: &[InnovationStats]) -> Figure {
    let mut channels: Vec<&str> = Vec::new();
    for s in stats {
        if !channels.contains(&s.channel.as_str()) {
            channels.push(&s.channel);
        }
    }
    let mut panels = Vec::new();
    let mut acf_series = Vec::new();
    for ch in &channels {
        let of_ch: Vec<&InnovationStats> = stats.iter().filter(|s| s.channel == *ch).collect();
        let series = of_ch
            .iter()
            .map(|s| Series::new(s.run.clone(), s.t.clone(), s.normalized.clone()))
            .collect();
        panels.push(lines(
            &format!("innovations: {ch}"),
            "time (s)",
            "e / √S",
            series,
        ));
        let all: Vec<f64> = of_ch
            .iter()
            .flat_map(|s| s.normalized.iter().copied())
            .collect();
        let (span, count) = of_ch.iter().fold((0.0, 0usize), |(sp, n), s| {
            match (s.t.first(), s.t.last()) {
                (Some(a), Some(b)) if s.t.len() > 1 => (sp + (b - a), n + s.t.len() - 1),
                _ => (sp, n),
            }
        });
        let dt = if count > 0 { span / count as f64 } else { 1.0 };
        let max_lag = ((0.5 / dt) as usize).clamp(1, all.len().saturating_sub(1).max(1));
        let acf = autocorrelation(&all, max_lag);
        acf_series.push(Series::new(
            (*ch).to_string(),
            (0..acf.len()).map(|k| k as f64 * dt).collect(),
            acf,
        ));
    }
    panels.push(lines(
        "autocorrelation of the innovations",
        "lag (s)",
        "autocorrelation",
        acf_series,
    ));
    Figure {
        name: "innovations".into(),
        title: "Innovations of the Kalman filter and their autocorrelation".into(),
        caption: "Normalized innovations e/√S (measurement minus the filter's prediction, over its predicted standard deviation), one line per fit run. When the model explains the data they are white with unit variance: the autocorrelation falls to zero after lag 0. fit.json gives each channel's Ljung–Box p-value (with thousands of samples it rejects trivial colour: information only); the surface_mismatch warning says where a richer surface model would move the estimates beyond their intervals.".into(),
        columns: 3,
        panel_size: (520, 340),
        panels,
    }
}

/// The paper's Fig. 14 view of an off/on pair: body acceleration and slip speed band-passed
/// to `[f_p1/√2, f_p1·√2]` (zero-phase: a second-order band-pass forward and backward, so
/// the measured and simulated traces keep their timing), measured solid and simulated
/// dashed, after the start-up; off left, on right, each row on one y axis.
fn band_passed_figure(
    off: &RunOutcome,
    on: &RunOutcome,
    ingested: &[(String, sandvib_ingest::Ingested)],
) -> Result<Figure> {
    use sandvib_model::signal::{Biquad, filtfilt};
    let band = |r: &RunOutcome, x: &[f64], name: &str| -> Series {
        let rate = ingested[r.index].1.run.rate;
        let bp = Biquad::bandpass(r.spectral.f_p1, std::f64::consts::SQRT_2, rate);
        let mut y = x.to_vec();
        filtfilt(&[bp], &mut y);
        let skip = ((r.spectral.skip * rate) as usize).min(y.len());
        let t = (skip..y.len()).map(|k| k as f64 / rate).collect();
        Series::new(name, t, y.split_off(skip))
    };
    let mut rows: Vec<[Vec<Series>; 2]> = Vec::new();
    for ch in ["accel_body", "slip_speed"] {
        let mut row: [Vec<Series>; 2] = [Vec::new(), Vec::new()];
        for (k, r) in [off, on].into_iter().enumerate() {
            let d = &ingested[r.index].1.run;
            let measured = if ch == "slip_speed" {
                sandvib_ident::replay::measured_slip(d, &r.params)?
            } else {
                d.signal(ch).unwrap_or(&[]).to_vec()
            };
            row[k].push(band(r, &measured, "measured"));
            if let Some(sim) = r.free.channel(ch) {
                row[k].push(band(r, sim, "simulated").dashed());
            }
        }
        rows.push(row);
    }
    let mut panels = Vec::new();
    for (row, (ch, label)) in rows.into_iter().zip([
        ("body acceleration", "band-passed (m/s²)"),
        ("slip speed", "band-passed (m/s)"),
    ]) {
        let peak = row
            .iter()
            .flatten()
            .flat_map(|s| s.y.iter())
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let y_range = (peak > 0.0).then_some((-1.05 * peak, 1.05 * peak));
        for (r, series) in [off, on].into_iter().zip(row) {
            let state = if r.control == Control::On {
                "on"
            } else {
                "off"
            };
            panels.push(Panel::Lines(LinePanel {
                title: format!("{} ({state}): {ch}", r.name),
                x_label: "time (s)".into(),
                y_label: label.into(),
                series,
                y_range,
                ..Default::default()
            }));
        }
    }
    let (lo, hi) = off.spectral.band();
    Ok(Figure {
        name: format!("bandpass-{}-{}", off.name, on.name),
        title: format!(
            "{} (off) and {} (on) around f_p1: the vibration and its reduction",
            off.name, on.name
        ),
        caption: format!(
            "Body acceleration and slip speed band-passed to {lo:.2}–{hi:.2} Hz (f_p1/√2 … f_p1·√2, zero-phase), after the start-up: measured solid, simulated dashed. Left: controller off, right: on; each row shares its y axis, so the reduction reads as the change of amplitude."
        ),
        columns: 2,
        panel_size: (600, 260),
        panels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Stats of one run and channel with innovations `e` at `rate` Hz.
    fn stats(run: &str, channel: &str, rate: f64, e: Vec<f64>) -> InnovationStats {
        InnovationStats {
            run: run.into(),
            channel: channel.into(),
            noise: 0.1,
            noise_estimated: true,
            mean: 0.0,
            std: 1.0,
            lag1: 0.0,
            ljung_box: 0.0,
            lags: 20,
            p_value: 1.0,
            t: (0..e.len()).map(|k| k as f64 / rate).collect(),
            normalized: e,
        }
    }

    /// A prediction-error fit's figure shows the innovations, one panel per channel with
    /// a line per run, and one autocorrelation per channel over half a second of lags at
    /// that channel's own rate: 1 at lag 0, near 0 after it for white innovations, and a
    /// slowly decaying one for coloured innovations.
    #[test]
    fn innovations_figure_has_a_panel_per_channel_and_their_autocorrelation() {
        let mut g = sandvib_model::rng::Gaussian::new(7);
        let white = |g: &mut sandvib_model::rng::Gaussian, n: usize| {
            (0..n).map(|_| g.sample()).collect::<Vec<f64>>()
        };
        // A first-order autoregression with coefficient 0.9: lag-1 autocorrelation 0.9.
        let mut x = 0.0;
        let coloured: Vec<f64> = (0..2000)
            .map(|_| {
                x = 0.9 * x + g.sample();
                x
            })
            .collect();
        let all = vec![
            stats("a", "motor_speed", 100.0, white(&mut g, 1500)),
            stats("b", "motor_speed", 100.0, white(&mut g, 1500)),
            stats("a", "accel_tire", 500.0, coloured),
        ];
        let fig = innovations_figure(&all);
        assert_eq!(fig.name, "innovations");
        assert_eq!(fig.panels.len(), 3, "two channels and the autocorrelation");
        let Panel::Lines(speed) = &fig.panels[0] else {
            panic!("a line panel")
        };
        assert_eq!(speed.series.len(), 2, "one line per run");
        let Panel::Lines(acf) = &fig.panels[2] else {
            panic!("a line panel")
        };
        let (m, t) = (&acf.series[0], &acf.series[1]);
        assert_eq!(
            (m.name.as_str(), t.name.as_str()),
            ("motor_speed", "accel_tire")
        );
        // Half a second of lags: 50 at 100 Hz, 250 at 500 Hz, in seconds on the x axis.
        assert_eq!((m.y.len(), t.y.len()), (51, 251));
        assert!((m.x[50] - 0.5).abs() < 1e-9 && (t.x[250] - 0.5).abs() < 1e-9);
        assert!(
            (m.y[0] - 1.0).abs() < 1e-12 && m.y[1].abs() < 0.1,
            "{}",
            m.y[1]
        );
        assert!((t.y[1] - 0.9).abs() < 0.05, "{}", t.y[1]);
    }
}
