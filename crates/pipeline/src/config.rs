//! The pipeline file (`pipeline.toml`): its types, deserialized directly from the TOML and
//! passed explicitly to the stages, and the checks that need the whole file (names that
//! must resolve, runs named once).

use crate::error::{PipelineError, Result};
use sandvib_ident::replay::SensorModel;
use sandvib_ident::{Loss, Method};
use sandvib_ingest::{ChannelMap, IngestOptions};
use sandvib_model::{ParamId, SurfaceSpec};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a run is used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Fit,
    Validate,
}

/// Whether the vibration controller ran during the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Control {
    Off,
    On,
}

/// The pipeline file. Paths are relative to the pipeline file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    /// Vehicle parameter files by the name the rest of the pipeline uses.
    pub vehicles: BTreeMap<String, String>,
    /// The sand parameter file (the starting point, or the truth for simulations).
    pub sand: String,
    /// Alignment and data-quality settings.
    #[serde(default)]
    pub ingest: IngestOptions,
    /// Channel maps by logger name.
    #[serde(default)]
    pub channels: BTreeMap<String, ChannelMap>,
    /// Measured runs.
    #[serde(default)]
    pub runs: Vec<RunEntry>,
    /// Scenarios to simulate.
    #[serde(default)]
    pub simulate: Vec<SimulateEntry>,
    /// Identification settings.
    #[serde(default)]
    pub fit: Option<FitConfig>,
    /// Controller synthesis settings.
    #[serde(default)]
    pub calibration: Option<CalibrationConfig>,
    /// Validation settings and thresholds.
    #[serde(default)]
    pub validation: Option<ValidationConfig>,
}

/// A pipeline file: where it is (every path in it is relative to it) and what it says.
#[derive(Debug)]
pub struct PipelineFile {
    pub path: PathBuf,
    pub pipeline: Pipeline,
}

impl PipelineFile {
    /// Reads and checks the pipeline file at `path` ([`Pipeline::load`]).
    pub fn load(path: &Path) -> Result<PipelineFile> {
        Ok(PipelineFile {
            path: path.to_path_buf(),
            pipeline: Pipeline::load(path)?,
        })
    }

    /// The file as messages and reports name it.
    pub fn origin(&self) -> String {
        self.path.display().to_string()
    }

    /// A path named in the pipeline file.
    pub fn resolve(&self, named: &str) -> PathBuf {
        crate::inputs::relative_to(&self.path, named)
    }
}

impl Pipeline {
    /// Parses and checks a pipeline file's text; `origin` names it in messages.
    pub fn parse(text: &str, origin: &str) -> Result<Pipeline> {
        let p: Pipeline = toml::from_str(text).map_err(|source| PipelineError::Toml {
            origin: origin.to_string(),
            what: "invalid pipeline file",
            source: Box::new(source),
        })?;
        let mut names = std::collections::BTreeSet::new();
        for r in &p.runs {
            if !names.insert(&r.name) {
                return Err(PipelineError::invalid(
                    origin,
                    format!("run name `{}` is used twice", r.name),
                ));
            }
            if !p.vehicles.contains_key(&r.vehicle) {
                return Err(PipelineError::invalid(
                    origin,
                    format!(
                        "run `{}` names vehicle `{}`, which is not in [vehicles]",
                        r.name, r.vehicle
                    ),
                ));
            }
            if !p.channels.contains_key(&r.channels) {
                return Err(PipelineError::invalid(
                    origin,
                    format!(
                        "run `{}` names channel map `{}`, which is not in [channels] (maps: {})",
                        r.name,
                        r.channels,
                        p.channels.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
        }
        Ok(p)
    }

    /// Reads the pipeline file at `path` and checks that every log exists before any work
    /// starts, so that a typo does not surface after the first runs have been ingested.
    pub fn load(path: &Path) -> Result<Pipeline> {
        let p = Pipeline::parse(
            &crate::inputs::read_text(path)?,
            &path.display().to_string(),
        )?;
        for r in &p.runs {
            for f in &r.log.0 {
                let log = crate::inputs::relative_to(path, f);
                if !log.is_file() {
                    return Err(PipelineError::invalid(
                        path.display(),
                        format!(
                            "run `{}`: log `{f}` not found (looked for {})",
                            r.name,
                            log.display()
                        ),
                    ));
                }
            }
        }
        Ok(p)
    }
}

/// A run's log files: `log = "a.mcap"` or `log = ["a.mcap", "b.mcap"]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LogFiles(pub Vec<String>);

impl<'de> Deserialize<'de> for LogFiles {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            One(String),
            Many(Vec<String>),
        }
        match Raw::deserialize(d).map_err(|_| {
            serde::de::Error::custom("`log` must be a file name or a list of file names")
        })? {
            Raw::One(f) => Ok(LogFiles(vec![f])),
            Raw::Many(fs) if fs.is_empty() => {
                Err(serde::de::Error::custom("`log` is an empty list"))
            }
            Raw::Many(fs) => Ok(LogFiles(fs)),
        }
    }
}

impl std::fmt::Display for LogFiles {
    /// The files joined by ` + `, as messages and `summary.json` name the run's log.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0.join(" + "))
    }
}

/// One measured run: `[[runs]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunEntry {
    pub name: String,
    /// The log (`.mcap`, `.mf4` or `.csv`), or a list of logs that a logger split the run
    /// into (rollover), in time order.
    pub log: LogFiles,
    /// A key of `[vehicles]`.
    pub vehicle: String,
    pub role: Role,
    pub control: Control,
    /// A key of `[channels]`.
    pub channels: String,
    /// The calibration a control-on CSV run was driven with (MCAP runs carry it attached).
    #[serde(default)]
    pub calibration: Option<String>,
    /// For a control-on run: the off-run of the same scenario, for the on/off comparison.
    #[serde(default)]
    pub off_run: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulateEntry {
    /// Output name (the CSV is `<name>.csv`).
    pub name: String,
    /// A key of `[vehicles]`.
    pub vehicle: String,
    /// The scenario file.
    pub scenario: String,
}

/// The pipeline's `[fit]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitConfig {
    /// Free parameters (SPEC §2 names); default: the seven sand and traction parameters.
    #[serde(default = "default_free")]
    pub free: Vec<String>,
    /// Starting values by name; default: the pipeline's sand file and the vehicle files.
    #[serde(default)]
    pub initial: BTreeMap<String, f64>,
    /// Bounds by name, `[low, high]`; default: a factor of 20 either side of the start,
    /// within the parameter's plausible range.
    #[serde(default)]
    pub bounds: BTreeMap<String, [f64; 2]>,
    /// Window length and burn-in, s.
    #[serde(default = "default_window")]
    pub window: f64,
    #[serde(default = "default_burn_in")]
    pub burn_in: f64,
    /// Rate at which residuals are taken, Hz.
    #[serde(default = "default_residual_rate")]
    pub residual_rate: f64,
    /// Compared channels and their weights.
    #[serde(default = "default_channels")]
    pub channels: BTreeMap<String, f64>,
    #[serde(default = "default_iters")]
    pub max_iterations: u64,
    /// `"linear"` (least squares), `"huber"` or `"soft_l1"`.
    #[serde(default)]
    pub loss: Loss,
    /// Scaled residual at which a robust loss turns linear, in units of the channel's scale
    /// (its standard deviation over the fit runs): the default 0.1 treats a sample more than
    /// a tenth of the channel's spread off the model as an outlier; the sample fit's typical
    /// residual is about 0.01.
    #[serde(default = "default_loss_scale")]
    pub loss_scale: f64,
    /// Starting points of the multi-start fit; the first is `initial`.
    #[serde(default = "default_starts")]
    pub starts: usize,
    /// `"prediction_error"` (default: maximum likelihood with an extended Kalman filter
    /// that tracks the unmeasured surface) or `"output_error"` (the windowed fit).
    #[serde(default)]
    pub method: Method,
    /// The surface model of the prediction-error fit.
    #[serde(default)]
    pub surface: SurfaceConfig,
    /// Measurement noise (1σ, SI units) per channel for the prediction-error fit; a channel
    /// not listed here takes `[validation.sensors]`'s sigma, else is estimated from its
    /// samples. `motor_torque` is the input's noise.
    #[serde(default)]
    pub noise: BTreeMap<String, f64>,
    /// Channels in the likelihood (default: every one of motor, wheel and vehicle speed,
    /// body and tire acceleration that a run has).
    #[serde(default = "default_likelihood_channels")]
    pub likelihood_channels: Vec<String>,
    /// Block length of the robust covariance, s.
    #[serde(default = "default_block")]
    pub block: f64,
    /// Prediction-error fit: check every source's clock against the powertrain's after the
    /// fit (default true; the check costs a few filter passes).
    #[serde(default = "default_true")]
    pub clock_check: bool,
    /// Prediction-error fit: a source's clock offset against the powertrain's beyond this is
    /// compensated and the fit redone on the aligned data, s (`sandvib_ident::clock`).
    #[serde(default = "default_offset_tolerance")]
    pub offset_tolerance: f64,
    /// The largest offset searched, s; an offset beyond it refuses the fit.
    #[serde(default = "default_max_offset")]
    pub max_offset: f64,
    /// Prediction-error fit: the vehicle files' tolerances (given, else the defaults of
    /// `sandvib_model::tolerance`) make the fit estimate the vehicle values the data
    /// determine and widen the intervals for the rest (default true); false takes every
    /// vehicle value as exact.
    #[serde(default = "default_true")]
    pub vehicle_tolerances: bool,
}

fn default_offset_tolerance() -> f64 {
    0.01
}
fn default_max_offset() -> f64 {
    0.2
}

/// `[fit.surface]`: the surface model of the prediction-error fit (module docs of
/// `sandvib_ident::pem`).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceConfig {
    /// Starting RMS of the surface height, m.
    #[serde(default = "default_surface_rms")]
    pub rms: f64,
    #[serde(default = "default_true")]
    pub rms_free: bool,
    /// Starting corner wavelength of the model's low-pass (at shorter wavelengths the
    /// model's surface has little height), m; estimated unless `wavelength_min_free = false`.
    #[serde(default = "default_wl_min")]
    pub wavelength_min: f64,
    #[serde(default = "default_true")]
    pub wavelength_min_free: bool,
    /// The longest wavelength (the corner of the process and of the high-pass), m;
    /// estimated when `wavelength_max_free = true`.
    #[serde(default = "default_wl_max")]
    pub wavelength_max: f64,
    #[serde(default)]
    pub wavelength_max_free: bool,
    /// The steeper in-band part, for courses steeper than n⁻²: its starting level (its RMS
    /// were its corner at `wavelength_max`), m, estimated unless `steep_rms_free = false`
    /// (`steep_rms = 0` and `steep_rms_free = false`: the n⁻² model alone), and its corner,
    /// m, estimated when `steep_wavelength_free = true`. On by default since the generator
    /// draws courses as the independent one does: there it cut the c0, e0, a0 and a1
    /// errors over 20 mixed days (medians c0 3.9 → 1.2, e0 2.7 → 0.6, a0 17 → 8.8, a1
    /// 35 → 20 %; every interval holding the truth on 19 or 20 of them), as on the independent steep and dune days, where it takes every
    /// parameter within 5 %; where the course has none it ends at its lower bound and the
    /// estimates stay (BENCHMARKS.md, "The steeper part as the default").
    #[serde(default = "default_steep_rms")]
    pub steep_rms: f64,
    #[serde(default = "default_true")]
    pub steep_rms_free: bool,
    #[serde(default = "default_wl_max")]
    pub steep_wavelength: f64,
    #[serde(default)]
    pub steep_wavelength_free: bool,
    /// The RMS's factor per 100 m along a run (1: stationary), for a course whose roughness
    /// changes along it (a soft patch); estimated when `rms_growth_free = true`, or where
    /// the data ask for a rising RMS (`estimate_asked`). Not free by default: on the ten stationary independent days the fit takes it to 0.83–0.99
    /// (something that changes with the speed, which rises along every run, reads as a
    /// falling RMS; on the filter's own surface model it ends at 0.98–0.99 since the
    /// covariance step is exact for the surface chain, so the rest is the surface model's:
    /// BENCHMARKS.md "The surface block discretized exactly"), and, measured before that, it
    /// moved f0 on the open set by 0.5 points, widened f0's interval threefold (through the
    /// vehicle mass) and sent one of 20 generated mixed days to a1 +205 % (BENCHMARKS.md, "A
    /// growing RMS along the run").
    #[serde(default = "default_one")]
    pub rms_growth: f64,
    #[serde(default)]
    pub rms_growth_free: bool,
    /// Where a `surface_mismatch` check asks for a surface parameter this model holds and
    /// the fit can estimate (`rising_rms`: the RMS's growth; `shorter_steep_corner`: the
    /// steeper part's corner), estimate it, from the fit's estimate, and report the richer
    /// model (`prediction_error.mismatch[].estimated`).
    #[serde(default = "default_true")]
    pub estimate_asked: bool,
}

impl Default for SurfaceConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

fn default_surface_rms() -> f64 {
    0.004
}
/// The steeper part's start, m: half the n⁻² part's default RMS, the start of every
/// measurement of the part (BENCHMARKS.md, issue 32's sections).
fn default_steep_rms() -> f64 {
    0.002
}
fn default_one() -> f64 {
    1.0
}
fn default_true() -> bool {
    true
}
// On the open set the estimated corner was 2.3–2.7 m; a start near it saves iterations.
fn default_wl_min() -> f64 {
    2.0
}
/// 6 m, measured: on the open set (independent data, runs 01–04) the likelihood prefers it
/// to 10 m by 132 (NLL 5.6554e4 against 5.6686e4) and a1 moves from −2.7 % to −0.9 %; on
/// generated test days (`examples/coverage`, 20 days) a1's median error falls from 13.5 %
/// to 4.3 % and its interval holds the truth on 17 of 20 days instead of 2.
fn default_wl_max() -> f64 {
    6.0
}
fn default_block() -> f64 {
    1.0
}
fn default_likelihood_channels() -> Vec<String> {
    sandvib_ident::pem::CHANNELS
        .iter()
        .map(|c| c.to_string())
        .collect()
}

fn default_loss_scale() -> f64 {
    0.1
}
fn default_starts() -> usize {
    1
}

fn default_free() -> Vec<String> {
    ParamId::SAND.iter().map(|p| p.name().to_string()).collect()
}
// On the sample runs 4 s windows with a 1.5 s burn-in put every truth inside its 95 %
// interval; 2–3 s windows biased e0, k_slip and tau_kt by 2–8 % beyond their intervals.
fn default_window() -> f64 {
    4.0
}
fn default_burn_in() -> f64 {
    1.5
}
fn default_residual_rate() -> f64 {
    100.0
}
fn default_channels() -> BTreeMap<String, f64> {
    BTreeMap::from([
        ("motor_speed".into(), 1.0),
        ("wheel_speed".into(), 1.0),
        ("vehicle_speed".into(), 1.0),
        // The body acceleration is mostly the response to the unmeasured surface: a low
        // weight keeps it from dominating (SPEC §6).
        ("accel_body".into(), 0.2),
    ])
}
// From the recovery test's starting point (factors 0.5–1.8 off the truth) the sample fit
// converges in about 45 iterations.
fn default_iters() -> u64 {
    60
}

impl Default for FitConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

/// The pipeline's `[calibration]` table: how `sandvib run` synthesizes the controller.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationConfig {
    /// The vehicle (a key of `[vehicles]`) the controller is for; default: the vehicle of the
    /// first control-on run, else the first vehicle.
    #[serde(default)]
    pub vehicle: Option<String>,
    /// `linear`, `nonlinear` or `operating`.
    #[serde(default = "default_region")]
    pub region: String,
    /// Slip speed of the operating point, m/s (with region = "operating").
    #[serde(default)]
    pub slip: Option<f64>,
    #[serde(default = "default_k")]
    pub k: f64,
    /// Control period, s.
    #[serde(default = "default_ts")]
    pub ts: f64,
    /// No calibration is written when a speed channel of a fit run fits worse than this, %.
    #[serde(default = "default_calibration_min_fit")]
    pub min_fit_percent: f64,
    /// The ECU's A2L file (relative to the pipeline file): the calibration is checked against
    /// it before anything is written.
    #[serde(default)]
    pub a2l: Option<String>,
    /// The ECU's own calibration (a DCM or CDFX, relative to the pipeline file): the
    /// controller's labels are merged into it and written beside sandvib's own files as
    /// `calibration-merged.dcm` / `.cdfx`, every other entry exactly as it was.
    #[serde(default)]
    pub base: Option<String>,
    /// sandvib's label → the ECU's label; the files are written with the ECU's names.
    #[serde(default)]
    pub labels: BTreeMap<String, String>,
}

fn default_region() -> String {
    "nonlinear".into()
}
fn default_k() -> f64 {
    1.0
}
fn default_ts() -> f64 {
    1e-3
}
fn default_calibration_min_fit() -> f64 {
    90.0
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

/// The pipeline's `[validation]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationConfig {
    /// The course's surface statistics for the free runs that are not replayed on a tracked
    /// surface (see the module docs of `sandvib_ident::replay`); none: the course a
    /// prediction-error fit estimated, else a flat surface.
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
    /// Sensor noise models (SI units) for `accel_body`, `wheel_speed` and `vehicle_speed`:
    /// simulated signals pass through them before a reduction is compared with a measured one.
    #[serde(default)]
    pub sensors: BTreeMap<String, SensorModel>,
    /// Start-up left out of spectra and free-run fit percents, s.
    #[serde(default = "default_skip")]
    pub skip: f64,
    /// Welch segment, samples.
    #[serde(default = "default_segment")]
    pub welch_segment: usize,
    /// Speeds of held-out off-runs, fit percent over the windows, at least.
    #[serde(default = "default_held_out_min_fit")]
    pub min_fit_percent: f64,
    /// Speeds of on-runs, fit percent of the closed-loop free run, at least.
    #[serde(default = "default_min_on_fit")]
    pub min_on_fit_percent: f64,
    /// Body-acceleration peak in 1–6 Hz, simulated vs measured, at most this far apart.
    #[serde(default = "default_peak")]
    pub max_peak_error_hz: f64,
    /// Reductions predicted with the new calibration, at least.
    #[serde(default = "default_body_db")]
    pub min_body_reduction_db: f64,
    #[serde(default = "default_slip_db")]
    pub min_slip_reduction_db: f64,
    /// Measured and simulated reductions of a pair, at most this far apart.
    #[serde(default = "default_mismatch")]
    pub max_reduction_mismatch_db: f64,
}

fn default_skip() -> f64 {
    2.0
}
fn default_segment() -> usize {
    4096
}
fn default_held_out_min_fit() -> f64 {
    90.0
}
fn default_min_on_fit() -> f64 {
    80.0
}
fn default_peak() -> f64 {
    0.2
}
fn default_body_db() -> f64 {
    6.0
}
fn default_slip_db() -> f64 {
    12.0
}
fn default_mismatch() -> f64 {
    3.0
}

impl Default for ValidationConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}
