//! Channel maps and ingest settings, as the pipeline file gives them.
//!
//! A channel map says, for one kind of logger, where each canonical signal is (an MCAP topic
//! and field path, or a CSV column) and in which unit. Nothing about a logger is hard-coded.

use crate::error::{IngestError, Result};
use crate::units::{self, Dimension};
use serde::Deserialize;
use std::collections::BTreeMap;

/// The signals sandvib knows, in SI units after ingest (SPEC §1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Canonical {
    TorqueRequest,
    MotorTorque,
    MotorSpeed,
    WheelSpeed,
    VehicleSpeed,
    AccelBody,
    AccelTire,
    VibControl,
}

impl Canonical {
    pub const ALL: [Canonical; 8] = [
        Canonical::TorqueRequest,
        Canonical::MotorTorque,
        Canonical::MotorSpeed,
        Canonical::WheelSpeed,
        Canonical::VehicleSpeed,
        Canonical::AccelBody,
        Canonical::AccelTire,
        Canonical::VibControl,
    ];

    /// Signals every run needs: the model's input and the speeds it is compared on.
    pub const REQUIRED: [Canonical; 4] = [
        Canonical::MotorTorque,
        Canonical::MotorSpeed,
        Canonical::WheelSpeed,
        Canonical::VehicleSpeed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Canonical::TorqueRequest => "torque_request",
            Canonical::MotorTorque => "motor_torque",
            Canonical::MotorSpeed => "motor_speed",
            Canonical::WheelSpeed => "wheel_speed",
            Canonical::VehicleSpeed => "vehicle_speed",
            Canonical::AccelBody => "accel_body",
            Canonical::AccelTire => "accel_tire",
            Canonical::VibControl => "vib_control",
        }
    }

    pub fn from_name(name: &str) -> Option<Canonical> {
        Canonical::ALL.into_iter().find(|c| c.name() == name)
    }

    pub fn dimension(self) -> Dimension {
        match self {
            Canonical::TorqueRequest | Canonical::MotorTorque => Dimension::Torque,
            Canonical::MotorSpeed | Canonical::WheelSpeed => Dimension::AngularSpeed,
            Canonical::VehicleSpeed => Dimension::Speed,
            Canonical::AccelBody | Canonical::AccelTire => Dimension::Acceleration,
            Canonical::VibControl => Dimension::Flag,
        }
    }

    /// Flags are held (zero-order hold) between samples; everything else is interpolated.
    pub fn is_flag(self) -> bool {
        self == Canonical::VibControl
    }
}

/// Whether an accelerometer's reading includes gravity (+1 g at rest).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gravity {
    /// The sensor reads +1 g at rest: ingest subtracts it.
    Included,
    /// The sensor reads 0 at rest.
    #[default]
    Removed,
}

/// Where one canonical signal is found and how to convert it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelSpec {
    /// MCAP topic.
    #[serde(default)]
    pub topic: Option<String>,
    /// Field path in the decoded message, dots for nesting, numbers index arrays.
    #[serde(default)]
    pub field: Option<String>,
    /// Several field paths, averaged (for example the two front wheels).
    #[serde(default)]
    pub fields: Option<Vec<String>>,
    /// CSV column.
    #[serde(default)]
    pub column: Option<String>,
    /// Several CSV columns, averaged.
    #[serde(default)]
    pub columns: Option<Vec<String>>,
    /// MDF 4 channel name.
    #[serde(default)]
    pub channel: Option<String>,
    /// Several MDF 4 channels of one channel group, averaged.
    #[serde(default)]
    pub channels: Option<Vec<String>>,
    /// The MDF 4 channel group (acquisition name or source name), when the channel name is
    /// in several groups.
    #[serde(default)]
    pub group: Option<String>,
    /// Unit of the logged values.
    pub unit: String,
    /// Seconds this channel lags reality; its samples are moved earlier by this much.
    /// `delay = "estimate"` (deserialized into [`ChannelSpec::estimate_delay`], `delay`
    /// then 0) asks the fit to estimate the lag of this channel's source against the
    /// powertrain clock and to fit on the aligned data.
    #[serde(default, deserialize_with = "delay_setting")]
    pub delay: DelaySetting,
    /// The range the logger can represent, in the logged unit: samples outside it (or at
    /// it, when clipped) are masked.
    #[serde(default)]
    pub range: Option<[f64; 2]>,
    /// Applied after the unit: `si = (raw * unit_factor) * scale + offset`, negated when `invert`.
    #[serde(default = "one")]
    pub scale: f64,
    #[serde(default)]
    pub offset: f64,
    #[serde(default)]
    pub invert: bool,
    /// For accelerations: whether gravity is in the reading.
    #[serde(default)]
    pub gravity: Gravity,
}

fn one() -> f64 {
    1.0
}

/// A channel's `delay`: seconds, or `"estimate"`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DelaySetting {
    Seconds(f64),
    /// Estimated by the fit (starting from zero).
    Estimate,
}

impl Default for DelaySetting {
    fn default() -> Self {
        DelaySetting::Seconds(0.0)
    }
}

impl DelaySetting {
    /// The delay ingest compensates, s.
    pub fn seconds(self) -> f64 {
        match self {
            DelaySetting::Seconds(s) => s,
            DelaySetting::Estimate => 0.0,
        }
    }
}

fn delay_setting<'de, D: serde::Deserializer<'de>>(d: D) -> Result<DelaySetting, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        Number(f64),
        Int(i64),
        Word(String),
    }
    match Raw::deserialize(d)? {
        Raw::Number(x) => Ok(DelaySetting::Seconds(x)),
        Raw::Int(x) => Ok(DelaySetting::Seconds(x as f64)),
        Raw::Word(w) if w == "estimate" => Ok(DelaySetting::Estimate),
        Raw::Word(w) => Err(serde::de::Error::custom(format!(
            "delay = {w:?}: give seconds (a number) or \"estimate\""
        ))),
    }
}

impl ChannelSpec {
    /// Whether the fit is to estimate this channel's source's lag.
    pub fn estimate_delay(&self) -> bool {
        self.delay == DelaySetting::Estimate
    }
}

impl ChannelSpec {
    /// The MCAP field paths or CSV columns of this signal.
    pub fn mcap_fields(&self) -> Vec<String> {
        match (&self.field, &self.fields) {
            (Some(f), _) => vec![f.clone()],
            (None, Some(fs)) => fs.clone(),
            (None, None) => Vec::new(),
        }
    }

    pub fn csv_columns(&self) -> Vec<String> {
        match (&self.column, &self.columns) {
            (Some(c), _) => vec![c.clone()],
            (None, Some(cs)) => cs.clone(),
            (None, None) => Vec::new(),
        }
    }

    /// The MDF 4 channel names of this signal.
    pub fn mdf_channels(&self) -> Vec<String> {
        match (&self.channel, &self.channels) {
            (Some(c), _) => vec![c.clone()],
            (None, Some(cs)) => cs.clone(),
            (None, None) => Vec::new(),
        }
    }
}

/// How a CSV export is laid out.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CsvLayout {
    /// The time column.
    #[serde(default = "default_time_column")]
    pub time_column: String,
    /// Its unit: s, ms, us or ns.
    #[serde(default = "default_time_unit")]
    pub time_unit: String,
    /// Field separator, `,` or `;`.
    #[serde(default = "default_separator")]
    pub separator: String,
    /// Decimal comma (`1,5`) as German measurement tools export.
    #[serde(default)]
    pub decimal_comma: bool,
}

fn default_time_column() -> String {
    "time".into()
}
fn default_time_unit() -> String {
    "s".into()
}
fn default_separator() -> String {
    ",".into()
}

impl Default for CsvLayout {
    fn default() -> Self {
        CsvLayout {
            time_column: default_time_column(),
            time_unit: default_time_unit(),
            separator: default_separator(),
            decimal_comma: false,
        }
    }
}

/// One logger's channel map: `[channels.NAME]` in the pipeline file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(try_from = "toml::Table")]
pub struct ChannelMap {
    pub csv: CsvLayout,
    pub signals: BTreeMap<Canonical, ChannelSpec>,
}

impl TryFrom<toml::Table> for ChannelMap {
    type Error = String;

    /// Signals are sub-tables named after canonical signals; an optional `[csv]` sub-table
    /// describes CSV layout. Anything else is refused with the names that are accepted.
    fn try_from(table: toml::Table) -> Result<Self, String> {
        let mut csv = CsvLayout::default();
        let mut signals = BTreeMap::new();
        for (key, value) in table.iter() {
            let value = value.clone();
            if key == "csv" {
                csv = value.try_into().map_err(|e| format!("[csv]: {e}"))?;
                continue;
            }
            let Some(canonical) = Canonical::from_name(key) else {
                let known: Vec<&str> = Canonical::ALL.iter().map(|c| c.name()).collect();
                return Err(format!(
                    "unknown canonical signal `{key}` (known: {}, and the table `csv`)",
                    known.join(", ")
                ));
            };
            let spec: ChannelSpec = value.try_into().map_err(|e| format!("`{key}`: {e}"))?;
            signals.insert(canonical, spec);
        }
        Ok(ChannelMap { csv, signals })
    }
}

impl ChannelMap {
    /// Checks units, numbers and that every required signal is mapped. `name` is the map's
    /// name in the pipeline file; `format` says which of topic/field, column or channel must
    /// be present.
    pub fn validate(&self, name: &str, format: crate::Format) -> Result<()> {
        let err = |message: String| IngestError::Config {
            map: name.to_string(),
            message,
        };
        for c in Canonical::REQUIRED {
            if !self.signals.contains_key(&c) {
                return Err(err(format!("required signal `{}` is not mapped", c.name())));
            }
        }
        for (c, spec) in &self.signals {
            units::factor(&spec.unit, c.dimension())
                .map_err(|m| err(format!("`{}`: {m}", c.name())))?;
            for (what, v) in [
                ("delay", spec.delay.seconds()),
                ("scale", spec.scale),
                ("offset", spec.offset),
            ] {
                if !v.is_finite() {
                    return Err(err(format!("`{}`: {what} = {v} is not finite", c.name())));
                }
            }
            if !(0.0..=10.0).contains(&spec.delay.seconds()) {
                return Err(err(format!(
                    "`{}`: delay = {} s is outside [0, 10] s",
                    c.name(),
                    spec.delay.seconds()
                )));
            }
            if let Some([lo, hi]) = spec.range
                && !(lo.is_finite() && hi.is_finite() && lo < hi)
            {
                return Err(err(format!(
                    "`{}`: range = [{lo}, {hi}] must be two finite numbers, the first smaller",
                    c.name()
                )));
            }
            if spec.gravity == Gravity::Included && c.dimension() != Dimension::Acceleration {
                return Err(err(format!(
                    "`{}`: gravity applies only to accelerations",
                    c.name()
                )));
            }
            let missing = match format {
                crate::Format::Mcap => (spec.topic.is_none() || spec.mcap_fields().is_empty())
                    .then_some("an MCAP log needs `topic` and `field` (or `fields`)"),
                crate::Format::Csv => spec
                    .csv_columns()
                    .is_empty()
                    .then_some("a CSV log needs `column` (or `columns`)"),
                crate::Format::Mdf => spec
                    .mdf_channels()
                    .is_empty()
                    .then_some("an MDF 4 log needs `channel` (or `channels`)"),
            };
            if let Some(m) = missing {
                return Err(err(format!("`{}`: {m}", c.name())));
            }
        }
        units::time_factor(&self.csv.time_unit)
            .map_err(|m| err(format!("[csv] time_unit: {m}")))?;
        if !matches!(self.csv.separator.as_str(), "," | ";" | "\t") {
            return Err(err(format!(
                "[csv] separator {:?}: use \",\", \";\" or \"\\t\"",
                self.csv.separator
            )));
        }
        Ok(())
    }
}

/// Alignment and data-quality settings: `[ingest]` in the pipeline file.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IngestOptions {
    /// Rate of the aligned grid, Hz.
    #[serde(default = "default_rate")]
    pub rate: f64,
    /// Longest gap between two samples of a channel that is interpolated across, s; a longer
    /// one is masked (the checks and the windowed fit leave it out).
    #[serde(default = "default_max_gap")]
    pub max_gap: f64,
    /// Fraction of a channel's span that must remain after masking; less refuses the run,
    /// naming the channel and its masks.
    #[serde(default = "default_min_valid")]
    pub min_valid: f64,
    /// Shortest run, s (after alignment to the span all channels cover).
    #[serde(default = "default_min_duration")]
    pub min_duration: f64,
    /// Largest step back in time that is treated as reordering within a chunk (sorted, with a
    /// warning) rather than a clock that goes backwards (an error), s.
    #[serde(default = "default_max_reorder")]
    pub max_reorder: f64,
}

fn default_rate() -> f64 {
    1000.0
}
fn default_max_gap() -> f64 {
    0.5
}
fn default_min_valid() -> f64 {
    0.5
}
fn default_min_duration() -> f64 {
    2.0
}
fn default_max_reorder() -> f64 {
    0.05
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions {
            rate: default_rate(),
            max_gap: default_max_gap(),
            min_valid: default_min_valid(),
            min_duration: default_min_duration(),
            max_reorder: default_max_reorder(),
        }
    }
}
