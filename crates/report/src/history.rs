//! Test days compared over time: the estimates with their 95 % intervals, f_p1, the fit
//! percents and the on/off reductions of several `run` outputs, in date order.
//!
//! Sand changes with moisture and temperature, and a CI gate compares one run with one
//! baseline; the history shows how the parameters move from day to day. A parameter whose
//! interval does not overlap the previous day's is marked as a shift: either the sand changed
//! or one of the two fits is wrong, and both deserve a look. Callers read the days from
//! their files; this module orders them, marks them, and draws them.

use crate::{Figure, IntervalPanel, LinePanel, Panel, Section, Series};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One parameter's estimate on one day.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub estimate: f64,
    /// The 95 % interval; absent for a parameter held fixed.
    pub ci95: Option<(f64, f64)>,
    pub unit: String,
}

/// A baseline's value and relative tolerance for one parameter (the CI gate's band).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Band {
    pub value: f64,
    pub tolerance: f64,
}

impl Band {
    fn bounds(&self) -> (f64, f64) {
        let d = (self.value * self.tolerance).abs();
        (self.value - d, self.value + d)
    }
}

/// What one `run` output directory reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Day {
    /// The output directory, as given.
    pub dir: String,
    /// The logs' earliest wall-clock start, ns since the Unix epoch, and as UTC text.
    pub logs_start_ns: Option<i64>,
    pub logs_start_utc: Option<String>,
    pub parameters: BTreeMap<String, Estimate>,
    /// The controller's tuned frequency, Hz.
    pub f_p1_hz: Option<f64>,
    /// `run/channel` → fit percent.
    pub fit_percent: BTreeMap<String, f64>,
    /// `on vs off/kind/quantity` → reduction, dB.
    pub reductions: BTreeMap<String, f64>,
    /// Free parameters whose interval does not overlap the previous day's interval.
    #[serde(default)]
    pub shifted: Vec<String>,
    /// Parameters whose estimate is outside the baseline's band.
    #[serde(default)]
    pub outside_baseline: Vec<String>,
    /// fit.json's warnings by code (`surface_mismatch`, `at_bound`, …): how many of each.
    #[serde(default)]
    pub warnings: BTreeMap<String, usize>,
}

/// `history.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// How the days were ordered: `"logs start time"` or `"as given"` (when a day has no
    /// wall-clock start, every day keeps the order it was given in).
    pub ordered_by: String,
    pub days: Vec<Day>,
    /// The baseline's bands, when one was given.
    pub baseline: BTreeMap<String, Band>,
}

/// Whether two closed intervals share a point.
fn overlap(a: (f64, f64), b: (f64, f64)) -> bool {
    a.0 <= b.1 && b.0 <= a.1
}

/// Orders the days by their logs' start time (stable; the given order when any day has none)
/// and marks every shift and every estimate outside the baseline.
pub fn build(mut days: Vec<Day>, baseline: BTreeMap<String, Band>) -> History {
    let dated = days.iter().all(|d| d.logs_start_ns.is_some());
    if dated {
        days.sort_by_key(|d| d.logs_start_ns);
    }
    for i in 0..days.len() {
        let shifted: Vec<String> = match i.checked_sub(1).map(|j| &days[j]) {
            None => Vec::new(),
            Some(prev) => days[i]
                .parameters
                .iter()
                .filter_map(|(name, e)| {
                    let now = e.ci95?;
                    let before = prev.parameters.get(name)?.ci95?;
                    (!overlap(now, before)).then(|| name.clone())
                })
                .collect(),
        };
        let outside = days[i]
            .parameters
            .iter()
            .filter_map(|(name, e)| {
                let (lo, hi) = baseline.get(name)?.bounds();
                (!(lo..=hi).contains(&e.estimate)).then(|| name.clone())
            })
            .collect();
        days[i].shifted = shifted;
        days[i].outside_baseline = outside;
    }
    History {
        ordered_by: if dated { "logs start time" } else { "as given" }.into(),
        days,
        baseline,
    }
}

/// A day's short label: its date, else its position.
fn label(i: usize, d: &Day) -> String {
    match &d.logs_start_utc {
        Some(t) => t.get(..16).unwrap_or(t).replace('T', " "),
        None => format!("day {}", i + 1),
    }
}

/// Every parameter that has an interval on some day, in name order.
fn free_parameters(h: &History) -> Vec<String> {
    let mut names: Vec<String> = h
        .days
        .iter()
        .flat_map(|d| d.parameters.iter())
        .filter(|(_, e)| e.ci95.is_some())
        .map(|(n, _)| n.clone())
        .collect();
    names.sort();
    names.dedup();
    names
}

/// Each free parameter's estimate and interval per day, shifts flagged, the baseline's band.
fn parameters_figure(h: &History, labels: &[String]) -> Figure {
    let mut panels = Vec::new();
    for name in free_parameters(h) {
        let unit = h
            .days
            .iter()
            .find_map(|d| d.parameters.get(&name).map(|e| e.unit.clone()))
            .unwrap_or_default();
        let value = |d: &Day, k: usize| match d.parameters.get(&name) {
            Some(e) => match (k, e.ci95) {
                (0, Some((lo, _))) => lo,
                (2, Some((_, hi))) => hi,
                _ => e.estimate,
            },
            None => f64::NAN,
        };
        panels.push(Panel::Intervals(IntervalPanel {
            title: name.clone(),
            y_label: unit,
            names: labels.to_vec(),
            estimate: h.days.iter().map(|d| value(d, 1)).collect(),
            low: h.days.iter().map(|d| value(d, 0)).collect(),
            high: h.days.iter().map(|d| value(d, 2)).collect(),
            other: None,
            band: h.baseline.get(&name).map(|b| {
                let (lo, hi) = b.bounds();
                (format!("baseline ± {:.0} %", 100.0 * b.tolerance), lo, hi)
            }),
            flagged: h.days.iter().map(|d| d.shifted.contains(&name)).collect(),
            flag_label: "no overlap with the day before".into(),
        }));
    }
    Figure {
        name: "history-parameters".into(),
        title: "Parameters per test day".into(),
        caption: "Each free parameter's estimate and 95 % interval per test day, in date order. \
                  Red: the interval does not overlap the previous day's (the sand changed, or \
                  one fit is wrong). Shaded: the baseline's tolerance band."
            .into(),
        columns: 3,
        panels,
        panel_size: (400, 300),
    }
}

/// The controller's frequency per day.
fn fp1_figure(h: &History, labels: &[String]) -> Figure {
    let f = h.days.iter().map(|d| d.f_p1_hz.unwrap_or(f64::NAN));
    Figure {
        name: "history-fp1".into(),
        title: "Controller frequency f_p1 per test day".into(),
        caption: "The frequency the synthesized controller is tuned to, from each day's fitted \
                  sand (paper eq (12)); a calibration is only valid near its own f_p1."
            .into(),
        columns: 1,
        panels: vec![Panel::Intervals(IntervalPanel {
            title: "f_p1".into(),
            y_label: "Hz".into(),
            names: labels.to_vec(),
            estimate: f.clone().collect(),
            low: f.clone().collect(),
            high: f.collect(),
            ..IntervalPanel::default()
        })],
        panel_size: (600, 300),
    }
}

/// The figures of `history.html`: the parameters with intervals (shifts in red, the baseline
/// band shaded), f_p1, the fit percents per channel and the reductions.
pub fn figures(h: &History) -> Vec<Figure> {
    let labels: Vec<String> = h
        .days
        .iter()
        .enumerate()
        .map(|(i, d)| label(i, d))
        .collect();
    let mut out = vec![parameters_figure(h, &labels), fp1_figure(h, &labels)];
    let x: Vec<f64> = (1..=h.days.len()).map(|i| i as f64).collect();
    let trend =
        |title: String, y_label: &str, keys: Vec<String>, of: &dyn Fn(&Day, &str) -> f64| {
            Panel::Lines(LinePanel {
                title,
                x_label: "test day (order of the table)".into(),
                y_label: y_label.into(),
                series: keys
                    .iter()
                    .map(|k| {
                        Series::new(
                            k.clone(),
                            x.clone(),
                            h.days.iter().map(|d| of(d, k)).collect(),
                        )
                    })
                    .collect(),
                ..LinePanel::default()
            })
        };
    // Fit percents, one panel per channel (the part after the last `/`).
    let mut by_channel: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for k in h.days.iter().flat_map(|d| d.fit_percent.keys()) {
        let ch = k.rsplit('/').next().unwrap_or(k).to_string();
        let keys = by_channel.entry(ch).or_default();
        if !keys.contains(k) {
            keys.push(k.clone());
        }
    }
    let fit_panels: Vec<Panel> = by_channel
        .into_iter()
        .map(|(ch, keys)| {
            trend(
                format!("fit percent, {ch}"),
                "%",
                keys,
                &|d: &Day, k: &str| d.fit_percent.get(k).copied().unwrap_or(f64::NAN),
            )
        })
        .collect();
    if !fit_panels.is_empty() {
        out.push(Figure {
            name: "history-fit-percent".into(),
            title: "Fit percents per test day".into(),
            caption: "SPEC §7 fit percent of every run and channel per test day; a fall that \
                      the sand does not explain points at the model or the logger."
                .into(),
            columns: 2,
            panels: fit_panels,
            panel_size: (560, 320),
        });
    }
    let mut red_keys: Vec<String> = h
        .days
        .iter()
        .flat_map(|d| d.reductions.keys().cloned())
        .collect();
    red_keys.sort();
    red_keys.dedup();
    if !red_keys.is_empty() {
        out.push(Figure {
            name: "history-reductions".into(),
            title: "On/off reductions per test day".into(),
            caption: "Body-acceleration and slip-speed reductions of each off/on pair, measured, \
                      simulated and predicted for the new calibration, in dB."
                .into(),
            columns: 1,
            panels: vec![trend(
                "reductions".into(),
                "dB",
                red_keys,
                &|d: &Day, k: &str| d.reductions.get(k).copied().unwrap_or(f64::NAN),
            )],
            panel_size: (900, 380),
        });
    }
    out
}

/// `code ×n, …` of a day's warnings, `-` for none.
fn warning_counts(w: &BTreeMap<String, usize>) -> String {
    if w.is_empty() {
        return "-".into();
    }
    w.iter()
        .map(|(c, n)| format!("{c} ×{n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The tables of `history.html`: one row per day with every parameter, f_p1 and what was
/// marked.
pub fn sections(h: &History) -> Vec<Section> {
    let names = free_parameters(h);
    let mut header = vec![
        "day".to_string(),
        "logs start (UTC)".into(),
        "directory".into(),
    ];
    header.extend(names.iter().map(|n| format!("{n} [95 % interval]")));
    header.extend(["f_p1 (Hz)".to_string(), "warnings".into(), "marked".into()]);
    let rows = h
        .days
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let mut r = vec![
                (i + 1).to_string(),
                d.logs_start_utc.clone().unwrap_or_else(|| "-".into()),
                d.dir.clone(),
            ];
            for n in &names {
                r.push(match d.parameters.get(n) {
                    Some(Estimate {
                        estimate,
                        ci95: Some((lo, hi)),
                        ..
                    }) => format!(
                        "{estimate:.4e} [{lo:.4e}, {hi:.4e}]{}",
                        if d.shifted.contains(n) { " shift" } else { "" }
                    ),
                    Some(e) => format!("{:.4e} (fixed)", e.estimate),
                    None => "-".into(),
                });
            }
            r.push(d.f_p1_hz.map_or("-".into(), |f| format!("{f:.4}")));
            r.push(warning_counts(&d.warnings));
            let mut marks = Vec::new();
            if !d.shifted.is_empty() {
                marks.push(format!("shifted: {}", d.shifted.join(", ")));
            }
            if !d.outside_baseline.is_empty() {
                marks.push(format!(
                    "outside baseline: {}",
                    d.outside_baseline.join(", ")
                ));
            }
            r.push(if marks.is_empty() {
                "-".into()
            } else {
                marks.join("; ")
            });
            r
        })
        .collect();
    let shifts: usize = h.days.iter().map(|d| d.shifted.len()).sum();
    vec![Section {
        title: "Test days".into(),
        text: format!(
            "{} test day(s), ordered by {}; {shifts} parameter shift(s) between consecutive days \
             (95 % intervals that do not overlap).",
            h.days.len(),
            h.ordered_by
        ),
        header,
        rows,
    }]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn day(dir: &str, start: Option<i64>, f0: (f64, f64, f64)) -> Day {
        Day {
            dir: dir.into(),
            logs_start_ns: start,
            logs_start_utc: start.map(|s| format!("t{s}")),
            parameters: BTreeMap::from([(
                "f0".to_string(),
                Estimate {
                    estimate: f0.0,
                    ci95: Some((f0.1, f0.2)),
                    unit: "N".into(),
                },
            )]),
            f_p1_hz: Some(3.0),
            fit_percent: BTreeMap::new(),
            reductions: BTreeMap::new(),
            shifted: Vec::new(),
            outside_baseline: Vec::new(),
            warnings: BTreeMap::new(),
        }
    }

    #[test]
    fn days_are_ordered_by_start_and_shifts_are_marked() {
        let days = vec![
            day("c", Some(30), (1.5, 1.4, 1.6)),
            day("a", Some(10), (1.0, 0.9, 1.1)),
            day("b", Some(20), (1.05, 0.95, 1.15)),
        ];
        let band = BTreeMap::from([(
            "f0".to_string(),
            Band {
                value: 1.0,
                tolerance: 0.1,
            },
        )]);
        let h = build(days, band);
        assert_eq!(h.ordered_by, "logs start time");
        let dirs: Vec<&str> = h.days.iter().map(|d| d.dir.as_str()).collect();
        assert_eq!(dirs, ["a", "b", "c"]);
        assert!(h.days[0].shifted.is_empty() && h.days[1].shifted.is_empty());
        assert_eq!(h.days[2].shifted, ["f0"]);
        assert_eq!(h.days[2].outside_baseline, ["f0"]);
        assert!(h.days[1].outside_baseline.is_empty());
        let figs = figures(&h);
        let Panel::Intervals(p) = &figs[0].panels[0] else {
            panic!("not an interval panel")
        };
        assert_eq!(p.flagged, [false, false, true]);
        assert_eq!(p.band.as_ref().map(|b| (b.1, b.2)), Some((0.9, 1.1)));
    }

    #[test]
    fn undated_days_keep_the_given_order() {
        let h = build(
            vec![
                day("x", None, (2.0, 1.9, 2.1)),
                day("y", Some(1), (1.0, 0.9, 1.1)),
            ],
            BTreeMap::new(),
        );
        assert_eq!(h.ordered_by, "as given");
        assert_eq!(h.days[0].dir, "x");
        assert_eq!(h.days[1].shifted, ["f0"]);
    }
}
