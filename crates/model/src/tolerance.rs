//! How well each vehicle value is known: a tolerance per value of a vehicle file, given in
//! the file or taken from [`DEFAULT_TOLERANCES`].
//!
//! Why: no vehicle file is exact. Inertias come from a datasheet or a CAD estimate, the
//! loaded tyre radius moves with pressure, load and wear, an axle's sprung mass with fuel,
//! driver and instruments. Taken as exact, a motor inertia 5 % off moved f0 by +7.9 % and
//! e0 by +6.2 % on the open set, both far outside their intervals (issue 33's table).
//! Identification uses the tolerance as a Gaussian prior: it estimates the values the data
//! determine and carries the others' tolerance into the intervals.
//!
//! A tolerance is **one standard deviation** of the value: a datasheet's "±5 %" read as
//! σ = 5 % is the cautious reading (a limit of ±5 % is at most that), so an interval that
//! holds a value at its tolerance is a 1σ claim, not a 2σ one.
//!
//! In a vehicle file, either inline or in a `[tolerance]` table:
//!
//! ```toml
//! motor_inertia = { value = 0.05, tolerance = "5 %" }  # relative
//! tire_radius = 0.338
//! [tolerance]
//! tire_radius = 0.004        # absolute, in the value's unit (m)
//! gear_ratio = "exact"       # or 0
//! ```

use crate::error::{ModelError, Result};
use crate::params::{Group, PARAMS, ParamId, Vehicle};

/// A default tolerance: relative, one standard deviation, and where the figure comes from.
#[derive(Debug, Clone, Copy)]
pub struct DefaultTolerance {
    pub id: ParamId,
    /// Fraction of the value (1σ); 0 for a value taken as exact.
    pub relative: f64,
    pub source: &'static str,
}

const fn tol(id: ParamId, relative: f64, source: &'static str) -> DefaultTolerance {
    DefaultTolerance {
        id,
        relative,
        source,
    }
}

/// The tolerance a vehicle value has when its file gives none, with where it comes from.
pub const DEFAULT_TOLERANCES: [DefaultTolerance; 15] = [
    tol(
        ParamId::Mass,
        0.03,
        "a weighed vehicle to 1 %, plus driver, fuel and instruments that differ from the day it was weighed",
    ),
    tol(
        ParamId::MotorInertia,
        0.05,
        "a motor datasheet's rotor inertia, without the coupling and the gear's input stage",
    ),
    tol(
        ParamId::WheelInertia,
        0.10,
        "wheel, tyre and hub estimated from CAD or a formula, seldom measured",
    ),
    tol(ParamId::GearRatio, 0.0, "a ratio of tooth counts: exact"),
    tol(
        ParamId::ShaftStiffness,
        0.10,
        "a half-shaft's torsional stiffness from a datasheet or an FE model",
    ),
    tol(
        ParamId::ShaftDamping,
        0.30,
        "a drive-line damping, hardly ever measured",
    ),
    tol(
        ParamId::TireRadius,
        0.02,
        "the loaded rolling radius moves with pressure, load and wear by about 2 %",
    ),
    tol(
        ParamId::TireWidth,
        0.0,
        "exact by definition: it enters the model only as the product r b f0 (the bulldozing drag per sinkage), so f0 is the sand's modulus on the nominal section width, and a width in contact that differs is part of f0",
    ),
    tol(
        ParamId::UnsprungMass,
        0.05,
        "wheel, brake, upright and half the links and shaft, estimated from parts",
    ),
    tol(
        ParamId::SprungMass,
        0.03,
        "an axle load from corner scales, plus driver, fuel and instruments",
    ),
    tol(
        ParamId::SpringRate,
        0.05,
        "a coil spring's rate tolerance, and the motion ratio at the wheel",
    ),
    tol(
        ParamId::DamperRate,
        0.10,
        "a damper's force tolerance, linearized over the velocities of a run",
    ),
    tol(
        ParamId::RollingCoefficient,
        0.20,
        "a rolling resistance coefficient from tyre data or a coast-down, not on this sand",
    ),
    tol(
        ParamId::PeakTraction,
        0.10,
        "a tyre's peak friction on sand from the literature",
    ),
    tol(
        ParamId::TractionSlope,
        0.20,
        "a tyre's longitudinal slip stiffness on sand from the literature",
    ),
];

/// Where a value's tolerance came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToleranceOrigin {
    /// [`DEFAULT_TOLERANCES`].
    Default,
    /// The vehicle file.
    File,
}

/// One standard deviation per vehicle value, absolute, in the value's unit (0: exact), and
/// where each came from. Sand parameters have none (they are what a fit estimates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    sigma: [f64; PARAMS.len()],
    origin: [ToleranceOrigin; PARAMS.len()],
}

impl Tolerances {
    /// Every value exact (what a fit assumed before tolerances existed).
    pub fn exact() -> Self {
        Tolerances {
            sigma: [0.0; PARAMS.len()],
            origin: [ToleranceOrigin::File; PARAMS.len()],
        }
    }

    /// The default tolerances of [`DEFAULT_TOLERANCES`] for `vehicle`'s values.
    pub fn defaults(vehicle: &Vehicle) -> Self {
        let p = crate::params::Params::new(*vehicle, crate::params::EMPTY_SAND);
        let mut t = Tolerances {
            sigma: [0.0; PARAMS.len()],
            origin: [ToleranceOrigin::Default; PARAMS.len()],
        };
        for d in &DEFAULT_TOLERANCES {
            t.sigma[d.id as usize] = d.relative * p.get(d.id).abs();
        }
        t
    }

    /// One standard deviation of `id`'s value, absolute (0 for exact and for sand values).
    pub fn sigma(&self, id: ParamId) -> f64 {
        self.sigma[id as usize]
    }

    pub fn origin(&self, id: ParamId) -> ToleranceOrigin {
        self.origin[id as usize]
    }

    /// Sets `id`'s tolerance (1σ, absolute), as given in a file.
    pub fn set(&mut self, id: ParamId, sigma: f64) {
        self.sigma[id as usize] = sigma;
        self.origin[id as usize] = ToleranceOrigin::File;
    }
}

/// The default tolerance of `id`, if it is a vehicle value.
pub fn default_of(id: ParamId) -> Option<&'static DefaultTolerance> {
    DEFAULT_TOLERANCES.iter().find(|d| d.id == id)
}

/// A tolerance as written in a file, for the value `value` of `id`: `"5 %"` (relative), a
/// number (absolute, in the value's unit), `"exact"` or 0. Negative, non-finite or
/// unreadable tolerances are refused, naming the file and the key.
fn parse(origin: &str, id: ParamId, v: &toml::Value, value: f64) -> Result<f64> {
    let key = id.name();
    let bad = |reason: &str| ModelError::BadValue {
        origin: origin.to_string(),
        key: format!("{key}.tolerance"),
        value: v.to_string(),
        reason: reason.to_string(),
    };
    let sigma = match v {
        toml::Value::Float(f) => *f,
        toml::Value::Integer(i) => *i as f64,
        toml::Value::String(s) => {
            let s = s.trim();
            if s.eq_ignore_ascii_case("exact") {
                0.0
            } else if let Some(pct) = s.strip_suffix('%') {
                let p: f64 = pct
                    .trim()
                    .parse()
                    .map_err(|_| bad("a relative tolerance is a number and %, as \"5 %\""))?;
                p / 100.0 * value.abs()
            } else {
                return Err(bad(
                    "must be \"N %\", \"exact\" or a number in the value's unit",
                ));
            }
        }
        _ => {
            return Err(bad(
                "must be \"N %\", \"exact\" or a number in the value's unit",
            ));
        }
    };
    if !(sigma.is_finite() && sigma >= 0.0) {
        return Err(bad("must be a finite number, zero or more"));
    }
    if value.abs() > 0.0 && sigma >= value.abs() && id.info().positive {
        return Err(bad(
            "is as large as the value itself: a value known that poorly cannot be used as a vehicle value",
        ));
    }
    Ok(sigma)
}

impl Vehicle {
    /// Parses a vehicle file with each value's tolerance (given in the file, else the
    /// default of [`DEFAULT_TOLERANCES`]).
    pub fn with_tolerances(
        text: &str,
        origin: &str,
    ) -> Result<(Vehicle, Tolerances, Option<String>)> {
        let (name, p, given) = crate::params::parse_group(text, origin, Group::Vehicle)?;
        let mut t = Tolerances::defaults(&p.vehicle);
        for (id, spec) in &given {
            t.set(*id, parse(origin, *id, spec, p.get(*id))?);
        }
        Ok((p.vehicle, t, name))
    }
}
