//! Simulation scenarios: a torque profile, an initial speed, a duration and an optional
//! surface disturbance, as read from a scenario TOML file.

use crate::error::{ModelError, Result};
use crate::surface::SurfaceSpec;
use serde::Deserialize;

/// A scenario file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Optional label.
    #[serde(default)]
    pub name: Option<String>,
    /// Simulated time, s.
    pub duration: f64,
    /// Vehicle speed at t = 0, m/s; wheel and motor start without slip.
    #[serde(default)]
    pub initial_speed: f64,
    /// Output samples per second, Hz.
    #[serde(default = "default_rate")]
    pub output_rate: f64,
    /// Largest internal integration step, s.
    #[serde(default = "default_step")]
    pub internal_step: f64,
    /// Torque profile.
    pub torque: TorqueSpec,
    /// Whether the profile's values are torque at the motor shaft or at the wheels (the
    /// sum of both drive wheels); wheel torque is divided by the gear ratio.
    #[serde(default)]
    pub torque_at: TorqueAt,
    /// Sand surface height disturbance; flat when absent.
    #[serde(default)]
    pub surface: Option<SurfaceSpec>,
}

fn default_rate() -> f64 {
    1000.0
}
fn default_step() -> f64 {
    crate::sim::DEFAULT_STEP
}

/// Where a scenario's torque comes from, Nm (at the motor or the wheels, see [`TorqueAt`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum TorqueSpec {
    /// Piecewise constant: each `[t, value]` holds from `t` until the next point.
    Steps { points: Vec<[f64; 2]> },
    /// Piecewise linear through the `[t, value]` points.
    Ramps { points: Vec<[f64; 2]> },
    /// A column of a CSV file (path relative to the scenario file), read by the caller.
    Csv {
        file: String,
        column: String,
        #[serde(default = "default_time_column")]
        time_column: String,
    },
}

/// Where a scenario's torque values act.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TorqueAt {
    #[default]
    Motor,
    Wheel,
}

fn default_time_column() -> String {
    "t".into()
}

impl Scenario {
    /// Parses and checks a scenario. `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Scenario> {
        let sc: Scenario = toml::from_str(text).map_err(|e| ModelError::Toml {
            origin: origin.to_string(),
            message: e.to_string().trim().to_string(),
        })?;
        let bad = |key: &str, value: f64, reason: &str| ModelError::BadValue {
            origin: origin.to_string(),
            key: key.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        };
        if !(sc.duration.is_finite() && sc.duration > 0.0 && sc.duration <= 3600.0) {
            return Err(bad("duration", sc.duration, "must be in (0, 3600] s"));
        }
        if !(sc.initial_speed.is_finite() && sc.initial_speed.abs() < 100.0) {
            return Err(bad(
                "initial_speed",
                sc.initial_speed,
                "must be within ±100 m/s",
            ));
        }
        if !(sc.output_rate.is_finite() && sc.output_rate >= 1.0 && sc.output_rate <= 1e5) {
            return Err(bad("output_rate", sc.output_rate, "must be in [1, 1e5] Hz"));
        }
        if !(sc.internal_step.is_finite()
            && sc.internal_step > 0.0
            && sc.internal_step <= 1.0 / sc.output_rate + 1e-12)
        {
            return Err(bad(
                "internal_step",
                sc.internal_step,
                "must be positive and no longer than the output interval",
            ));
        }
        Ok(sc)
    }

    /// Number of output samples, both ends included.
    pub fn samples(&self) -> usize {
        (self.duration * self.output_rate).round() as usize + 1
    }

    /// Breakpoints of a steps or ramps profile as a piecewise-linear signal.
    /// `None` for a CSV profile, which the caller resolves.
    pub fn piecewise(&self) -> Option<Result<crate::sim::Piecewise>> {
        let pts = match &self.torque {
            TorqueSpec::Steps { points } => {
                // A step is two breakpoints at the same instant.
                let mut out = Vec::with_capacity(points.len() * 2);
                for (i, p) in points.iter().enumerate() {
                    if i > 0 {
                        out.push((p[0], points[i - 1][1]));
                    }
                    out.push((p[0], p[1]));
                }
                out
            }
            TorqueSpec::Ramps { points } => points.iter().map(|p| (p[0], p[1])).collect(),
            TorqueSpec::Csv { .. } => return None,
        };
        Some(crate::sim::Piecewise::new(pts))
    }
}
