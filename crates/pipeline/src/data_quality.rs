//! Data quality as an output: what ingest found and did in every run and channel, the
//! clocks' offsets the fit estimated, and the checks of redundant channels against each
//! other. `fit.json` (the fit runs) and `summary.json` (every run) carry it typed, and the
//! report shows it as a table.

use sandvib_ingest::Ingested;
use sandvib_model::{Warning, WarningCode};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// One masked span of a channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MaskReport {
    /// `non-finite`, `gap`, `stuck`, `clipped`, `out of range` or `spike`.
    pub reason: String,
    /// The good samples either side, s from the run's first grid point.
    pub start_s: f64,
    pub end_s: f64,
    /// Samples left out (0 for a gap).
    pub samples: usize,
}

/// What ingest found in one channel of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ChannelQualityReport {
    pub channel: String,
    /// Samples as read from the log(s).
    pub samples_read: usize,
    /// Samples kept: the measurements the fit and the checks use.
    pub samples_used: usize,
    pub samples_masked: usize,
    /// Samples out of time order, sorted.
    pub sorted: usize,
    /// Exact duplicates dropped.
    pub duplicates: usize,
    /// Gaps longer than three sample intervals and at most `max_gap`, interpolated across:
    /// `[start, end]`, s.
    pub gaps: Vec<[f64; 2]>,
    pub masks: Vec<MaskReport>,
}

/// The data quality of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunQuality {
    pub run: String,
    /// How many files the run was read from (a logger's rollover gives several).
    pub files: usize,
    /// What was repaired or recovered (also on stderr).
    pub warnings: Vec<Warning>,
    pub channels: Vec<ChannelQualityReport>,
    /// Each source's clock offset against the powertrain's, as the prediction-error fit
    /// estimated it (empty for other methods and for runs not fitted).
    #[serde(default)]
    pub offsets: Vec<OffsetReport>,
}

/// One source's clock offset in one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct OffsetReport {
    /// The topic (MCAP) or channel group (MDF 4).
    pub source: String,
    /// The likelihood channels it stamps.
    pub channels: Vec<String>,
    /// How much it lags the powertrain clock, s (positive: stamped late).
    pub offset_s: f64,
    pub ci95_s: [f64; 2],
    /// Whether it was compensated (beyond the tolerance, or `delay = "estimate"`) and the
    /// fit redone on the aligned data.
    pub compensated: bool,
    /// Whether the data say this clock is off at all: compensated, or its interval widened
    /// for every source of the day's fit runs (Bonferroni, family-wise 95 %:
    /// `sandvib_ident::clock::FOUND_LEVEL`) excludes zero. The report's data-quality table
    /// has a row for it only then. Absent (false) in the files of earlier versions.
    #[serde(default)]
    pub found: bool,
}

impl OffsetReport {
    pub fn of(o: &sandvib_ident::clock::SourceOffset) -> OffsetReport {
        OffsetReport {
            source: o.source.clone(),
            channels: o.channels.clone(),
            offset_s: o.offset,
            ci95_s: [o.ci95.0, o.ci95.1],
            compensated: o.compensate,
            found: o.found,
        }
    }
}

impl RunQuality {
    /// With the run's clock offsets among `offsets` (every fit run's).
    pub fn with_offsets(mut self, offsets: &[sandvib_ident::clock::SourceOffset]) -> Self {
        self.offsets = offsets
            .iter()
            .filter(|o| o.run == self.run)
            .map(OffsetReport::of)
            .collect();
        self
    }

    /// From an ingested run.
    pub fn of(run: &str, files: usize, ing: &Ingested) -> RunQuality {
        RunQuality {
            run: run.to_string(),
            files,
            warnings: ing.warnings.clone(),
            offsets: Vec::new(),
            channels: ing
                .quality
                .iter()
                .map(|q| ChannelQualityReport {
                    channel: q.channel.clone(),
                    samples_read: q.read,
                    samples_used: q.used,
                    samples_masked: q.masks.iter().map(|m| m.samples).sum(),
                    sorted: q.sorted,
                    duplicates: q.duplicates,
                    gaps: q.gaps.iter().map(|g| [g.0, g.1]).collect(),
                    masks: q
                        .masks
                        .iter()
                        .map(|m| MaskReport {
                            reason: m.reason.name().to_string(),
                            start_s: m.start,
                            end_s: m.end,
                            samples: m.samples,
                        })
                        .collect(),
                })
                .collect(),
        }
    }
}

/// The report's data-quality table: a row per run and channel with anything to say (a
/// mask, a gap, a sorted or duplicate sample, a clock offset beyond its interval's floor),
/// and a row per run with its warnings; the header first.
pub fn table(runs: &[RunQuality]) -> (Vec<String>, Vec<Vec<String>>) {
    let header = [
        "run",
        "channel",
        "samples used / read",
        "masked",
        "gaps (interpolated)",
        "sorted / duplicates",
        "clock offset (ms, 95 %)",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = Vec::new();
    for r in runs {
        for c in &r.channels {
            let offset = r
                .offsets
                .iter()
                .find(|o| o.channels.contains(&c.channel))
                .filter(|o| o.compensated || o.found);
            let quiet = c.masks.is_empty()
                && c.gaps.is_empty()
                && c.sorted == 0
                && c.duplicates == 0
                && offset.is_none();
            if quiet {
                continue;
            }
            let masks = if c.masks.is_empty() {
                "-".to_string()
            } else {
                c.masks
                    .iter()
                    .map(|m| {
                        let n = if m.samples > 0 {
                            format!(" ({})", m.samples)
                        } else {
                            String::new()
                        };
                        format!("{} {:.2}–{:.2} s{n}", m.reason, m.start_s, m.end_s)
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            };
            let gaps = if c.gaps.is_empty() {
                "-".to_string()
            } else {
                c.gaps
                    .iter()
                    .map(|g| format!("{:.3}–{:.3} s", g[0], g[1]))
                    .collect::<Vec<_>>()
                    .join("; ")
            };
            rows.push(vec![
                r.run.clone(),
                c.channel.clone(),
                format!("{} / {}", c.samples_used, c.samples_read),
                masks,
                gaps,
                format!("{} / {}", c.sorted, c.duplicates),
                offset.map_or("-".into(), |o| {
                    format!(
                        "{:.1} [{:.1}, {:.1}]{}",
                        o.offset_s * 1e3,
                        o.ci95_s[0] * 1e3,
                        o.ci95_s[1] * 1e3,
                        if o.compensated { ", compensated" } else { "" }
                    )
                }),
            ]);
        }
        for w in &r.warnings {
            rows.push(vec![
                r.run.clone(),
                "-".into(),
                w.message.clone(),
                String::new(),
                String::new(),
                String::new(),
                String::new(),
            ]);
        }
    }
    (header, rows)
}

/// The table as text, one line a row (what `sandvib inspect PIPELINE.toml` prints).
pub fn text(pipeline: &std::path::Path, runs: &[RunQuality]) -> String {
    let (header, rows) = table(runs);
    let mut out = format!("{}: {} run(s)\n", pipeline.display(), runs.len());
    if rows.is_empty() {
        out += "  every sample of every run is used: nothing masked, no gap, nothing sorted or dropped\n";
    } else {
        for r in std::iter::once(&header).chain(&rows) {
            out += &format!("  {}\n", r.join(" | "));
        }
    }
    out
}

/// How far a fit run's channel may stand out from the same channel of the other fit runs
/// before the model is said not to explain that run: its normalized innovations' standard
/// deviation against their median, and its Ljung–Box statistic against theirs. Measured on
/// the open set (clean, four runs): std within 0.73–1.04 (at most 1.2× the channel's
/// median), Ljung–Box at most 2.2× its median (the knuckle's 230–897); with a source
/// left 0.8 ms off after compensation one body channel read 1.5× and 160×.
pub const STD_RATIO_MAX: f64 = 1.4;
pub const WHITENESS_RATIO_MAX: f64 = 10.0;

/// A fit run's channel that stands out most from the same channel of the other fit runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Explained {
    pub run: String,
    pub channel: String,
    /// Its normalized innovations' standard deviation, and that over the fit runs' median.
    pub std: f64,
    pub std_ratio: f64,
    /// Its Ljung–Box statistic, and that over the fit runs' median.
    pub ljung_box: f64,
    pub ljung_box_ratio: f64,
}

impl Explained {
    /// Above 1 when the model does not explain the run: the larger of the two ratios, each
    /// over its limit.
    pub fn score(&self) -> f64 {
        (self.std_ratio / STD_RATIO_MAX).max(self.ljung_box_ratio / WHITENESS_RATIO_MAX)
    }
}

/// Per fit run of a prediction-error fit, its channel that stands out most (channels that
/// at least three runs have): a run whose [`Explained::score`] is above 1 is one the model
/// does not explain as it explains the others (a fault the data checks did not find, or a
/// run unlike the others).
pub fn explained(innovations: &[sandvib_ident::estimates::InnovationStats]) -> Vec<Explained> {
    let median = |mut v: Vec<f64>| sandvib_model::signal::median(&mut v);
    let mut runs: Vec<&str> = Vec::new();
    for s in innovations {
        if !runs.contains(&s.run.as_str()) {
            runs.push(&s.run);
        }
    }
    let mut out = Vec::new();
    for run in runs {
        let mut worst: Option<Explained> = None;
        for st in innovations.iter().filter(|s| s.run == run) {
            let others: Vec<_> = innovations
                .iter()
                .filter(|o| o.channel == st.channel)
                .collect();
            if others.len() < 3 {
                continue;
            }
            let (Some(ms), Some(ml)) = (
                median(others.iter().map(|o| o.std).collect()),
                median(others.iter().map(|o| o.ljung_box).collect()),
            ) else {
                continue;
            };
            let e = Explained {
                run: run.to_string(),
                channel: st.channel.clone(),
                std: st.std,
                std_ratio: st.std / ms.max(1e-12),
                ljung_box: st.ljung_box,
                ljung_box_ratio: st.ljung_box / ml.max(1e-12),
            };
            if worst.as_ref().is_none_or(|w| e.score() > w.score()) {
                worst = Some(e);
            }
        }
        out.extend(worst);
    }
    out
}

/// The data-quality findings of the fit runs as warnings, run by run: what ingest repaired,
/// each masked channel (`masked`), each compensated clock offset (`clock_offset`), and each
/// run the model does not explain (`unexplained`), so that `fit.json`'s one list holds
/// every warning a script or the gate may key on.
pub fn warnings(quality: &[RunQuality], explained: &[Explained]) -> Vec<Warning> {
    let mut out = Vec::new();
    for q in quality {
        out.extend(q.warnings.iter().map(|w| w.clone().run(q.run.clone())));
        for c in q.channels.iter().filter(|c| !c.masks.is_empty()) {
            let mut reasons: Vec<&str> = c.masks.iter().map(|m| m.reason.as_str()).collect();
            reasons.sort_unstable();
            reasons.dedup();
            out.push(
                Warning::new(
                    WarningCode::Masked,
                    format!(
                        "run `{}`, channel `{}`: {} sample(s) in {} span(s) masked ({}) and left out of the fit",
                        q.run,
                        c.channel,
                        c.samples_masked,
                        c.masks.len(),
                        reasons.join(", ")
                    ),
                )
                .run(q.run.clone())
                .channel(c.channel.clone()),
            );
        }
        for o in q.offsets.iter().filter(|o| o.compensated) {
            out.push(
                Warning::new(
                    WarningCode::ClockOffset,
                    format!(
                        "run `{}`: `{}` ({}) stamped {:.1} ms late [{:.1}, {:.1}] against the powertrain; compensated and fitted again",
                        q.run,
                        o.source,
                        o.channels.join(", "),
                        o.offset_s * 1e3,
                        o.ci95_s[0] * 1e3,
                        o.ci95_s[1] * 1e3
                    ),
                )
                .run(q.run.clone()),
            );
        }
    }
    for e in explained.iter().filter(|e| e.score() > 1.0) {
        out.push(
            Warning::new(
                WarningCode::Unexplained,
                format!(
                    "run `{}`: the model does not explain it as it explains the other fit runs: `{}` innovations' std {:.2}× and Ljung–Box {:.1}× the fit runs' median; no calibration is written from this fit",
                    e.run, e.channel, e.std_ratio, e.ljung_box_ratio
                ),
            )
            .run(e.run.clone())
            .channel(e.channel.clone()),
        );
    }
    out
}
