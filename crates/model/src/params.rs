//! Typed vehicle and sand parameter sets (SPEC §2) and their TOML files.
//!
//! A vehicle file and a sand file are flat TOML tables whose keys are the names of SPEC §2.
//! They are parsed from text (the caller reads the file) so that this crate does no IO.
//! Each key carries a plausible range: a value outside it is far more likely to be a unit
//! mistake (a tire radius of 338 instead of 0.338) than a real vehicle, so it is refused.

use crate::error::{ModelError, Result};
use std::fmt::Write as _;

/// Which file a parameter lives in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    Vehicle,
    Sand,
}

/// Every parameter of the model, vehicle first, in SPEC §2 order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ParamId {
    Mass,
    MotorInertia,
    WheelInertia,
    GearRatio,
    ShaftStiffness,
    ShaftDamping,
    TireRadius,
    TireWidth,
    UnsprungMass,
    SprungMass,
    SpringRate,
    DamperRate,
    RollingCoefficient,
    PeakTraction,
    TractionSlope,
    F0,
    C0,
    A0,
    A1,
    E0,
    KSlip,
    TauKt,
}

/// Static description of one parameter: its file name, unit, meaning and plausible range.
#[derive(Debug, Clone, Copy)]
pub struct ParamInfo {
    pub id: ParamId,
    pub name: &'static str,
    pub unit: &'static str,
    pub meaning: &'static str,
    pub group: Group,
    /// Smallest plausible value (inclusive).
    pub min: f64,
    /// Largest plausible value (inclusive).
    pub max: f64,
    /// Whether the value must be strictly positive (and so can be fitted in log space).
    pub positive: bool,
}

use Group::{Sand as S, Vehicle as V};
use ParamId::*;

/// The parameter table. Ranges are generous for road vehicles and narrow enough to catch a
/// factor-of-1000 unit slip.
pub const PARAMS: [ParamInfo; 22] = [
    ParamInfo {
        id: Mass,
        name: "mass",
        unit: "kg",
        meaning: "equivalent vehicle mass",
        group: V,
        min: 100.0,
        max: 50_000.0,
        positive: true,
    },
    ParamInfo {
        id: MotorInertia,
        name: "motor_inertia",
        unit: "kg m^2",
        meaning: "motor inertia (reflected to its shaft)",
        group: V,
        min: 1e-4,
        max: 10.0,
        positive: true,
    },
    ParamInfo {
        id: WheelInertia,
        name: "wheel_inertia",
        unit: "kg m^2",
        meaning: "inertia of one drive wheel",
        group: V,
        min: 1e-2,
        max: 50.0,
        positive: true,
    },
    ParamInfo {
        id: GearRatio,
        name: "gear_ratio",
        unit: "-",
        meaning: "overall gear ratio",
        group: V,
        min: 0.5,
        max: 60.0,
        positive: true,
    },
    ParamInfo {
        id: ShaftStiffness,
        name: "shaft_stiffness",
        unit: "Nm/rad",
        meaning: "drive-shaft torsional stiffness",
        group: V,
        min: 100.0,
        max: 1e7,
        positive: true,
    },
    ParamInfo {
        id: ShaftDamping,
        name: "shaft_damping",
        unit: "Nm s/rad",
        meaning: "drive-shaft damping (extension)",
        group: V,
        min: 0.0,
        max: 1e5,
        positive: false,
    },
    ParamInfo {
        id: TireRadius,
        name: "tire_radius",
        unit: "m",
        meaning: "loaded tire radius",
        group: V,
        min: 0.1,
        max: 1.5,
        positive: true,
    },
    ParamInfo {
        id: TireWidth,
        name: "tire_width",
        unit: "m",
        meaning: "tire width",
        group: V,
        min: 0.05,
        max: 1.5,
        positive: true,
    },
    ParamInfo {
        id: UnsprungMass,
        name: "unsprung_mass",
        unit: "kg",
        meaning: "drive-axle unsprung mass",
        group: V,
        min: 5.0,
        max: 5_000.0,
        positive: true,
    },
    ParamInfo {
        id: SprungMass,
        name: "sprung_mass",
        unit: "kg",
        meaning: "drive-axle sprung mass",
        group: V,
        min: 20.0,
        max: 30_000.0,
        positive: true,
    },
    ParamInfo {
        id: SpringRate,
        name: "spring_rate",
        unit: "N/m",
        meaning: "drive-axle suspension spring rate",
        group: V,
        min: 1e3,
        max: 1e7,
        positive: true,
    },
    ParamInfo {
        id: DamperRate,
        name: "damper_rate",
        unit: "N s/m",
        meaning: "drive-axle suspension damper rate",
        group: V,
        min: 0.0,
        max: 1e6,
        positive: false,
    },
    ParamInfo {
        id: RollingCoefficient,
        name: "rolling_coefficient",
        unit: "-",
        meaning: "road friction coefficient of eq (2)",
        group: V,
        min: 0.0,
        max: 1.0,
        positive: false,
    },
    ParamInfo {
        id: PeakTraction,
        name: "peak_traction",
        unit: "-",
        meaning: "peak traction coefficient, F_max = mu_p F_z",
        group: V,
        min: 0.01,
        max: 3.0,
        positive: true,
    },
    ParamInfo {
        id: TractionSlope,
        name: "traction_slope",
        unit: "N s/m",
        meaning: "traction slope in the linear region (eq 8)",
        group: V,
        min: 10.0,
        max: 1e8,
        positive: true,
    },
    ParamInfo {
        id: F0,
        name: "f0",
        unit: "N/m^3",
        meaning: "sand resistance factor, eq (2)",
        group: S,
        min: 0.0,
        max: 1e9,
        positive: false,
    },
    ParamInfo {
        id: C0,
        name: "c0",
        unit: "s",
        meaning: "slip sinkage parameter, eq (3)",
        group: S,
        min: 0.0,
        max: 10.0,
        positive: false,
    },
    ParamInfo {
        id: A0,
        name: "a0",
        unit: "m/N",
        meaning: "static sinkage parameter 1, eq (4)",
        group: S,
        min: 0.0,
        max: 1e-3,
        positive: false,
    },
    ParamInfo {
        id: A1,
        name: "a1",
        unit: "m",
        meaning: "static sinkage parameter 2, eq (4)",
        group: S,
        min: 0.0,
        max: 0.5,
        positive: false,
    },
    ParamInfo {
        id: E0,
        name: "e0",
        unit: "1/m",
        meaning: "transient response parameter, eq (5)",
        group: S,
        min: 1e-3,
        max: 1e4,
        positive: true,
    },
    ParamInfo {
        id: KSlip,
        name: "k_slip",
        unit: "N s/m",
        meaning: "traction slope in the non-linear region, eq (9)",
        group: S,
        min: 1.0,
        max: 1e8,
        positive: true,
    },
    ParamInfo {
        id: TauKt,
        name: "tau_kt",
        unit: "s",
        meaning: "traction lag, eq (9)",
        group: S,
        min: 1e-4,
        max: 10.0,
        positive: true,
    },
];

impl ParamId {
    /// All parameters in table order.
    pub fn all() -> impl Iterator<Item = ParamId> {
        PARAMS.iter().map(|p| p.id)
    }

    /// The sand and traction parameters that a fit identifies by default.
    pub const SAND: [ParamId; 7] = [F0, C0, A0, A1, E0, KSlip, TauKt];

    pub fn info(self) -> &'static ParamInfo {
        &PARAMS[self as usize]
    }

    pub fn name(self) -> &'static str {
        self.info().name
    }

    /// Looks a parameter up by its file name.
    pub fn from_name(name: &str) -> Option<ParamId> {
        PARAMS.iter().find(|p| p.name == name).map(|p| p.id)
    }
}

/// Vehicle parameters (SPEC §2, first table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    pub mass: f64,
    pub motor_inertia: f64,
    pub wheel_inertia: f64,
    pub gear_ratio: f64,
    pub shaft_stiffness: f64,
    pub shaft_damping: f64,
    pub tire_radius: f64,
    pub tire_width: f64,
    pub unsprung_mass: f64,
    pub sprung_mass: f64,
    pub spring_rate: f64,
    pub damper_rate: f64,
    pub rolling_coefficient: f64,
    pub peak_traction: f64,
    pub traction_slope: f64,
}

/// Sand and traction parameters (SPEC §2, second table): what the fit identifies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sand {
    pub f0: f64,
    pub c0: f64,
    pub a0: f64,
    pub a1: f64,
    pub e0: f64,
    pub k_slip: f64,
    pub tau_kt: f64,
}

/// A complete parameter set: one vehicle on one sand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    pub vehicle: Vehicle,
    pub sand: Sand,
}

impl Params {
    pub fn new(vehicle: Vehicle, sand: Sand) -> Self {
        Self { vehicle, sand }
    }

    /// The value of one parameter by id, so that identification can treat them uniformly.
    pub fn get(&self, id: ParamId) -> f64 {
        let (v, s) = (&self.vehicle, &self.sand);
        match id {
            Mass => v.mass,
            MotorInertia => v.motor_inertia,
            WheelInertia => v.wheel_inertia,
            GearRatio => v.gear_ratio,
            ShaftStiffness => v.shaft_stiffness,
            ShaftDamping => v.shaft_damping,
            TireRadius => v.tire_radius,
            TireWidth => v.tire_width,
            UnsprungMass => v.unsprung_mass,
            SprungMass => v.sprung_mass,
            SpringRate => v.spring_rate,
            DamperRate => v.damper_rate,
            RollingCoefficient => v.rolling_coefficient,
            PeakTraction => v.peak_traction,
            TractionSlope => v.traction_slope,
            F0 => s.f0,
            C0 => s.c0,
            A0 => s.a0,
            A1 => s.a1,
            E0 => s.e0,
            KSlip => s.k_slip,
            TauKt => s.tau_kt,
        }
    }

    /// Sets one parameter by id. No validation: call [`Params::validate`] when the set is complete.
    pub fn set(&mut self, id: ParamId, value: f64) {
        let (v, s) = (&mut self.vehicle, &mut self.sand);
        let slot = match id {
            Mass => &mut v.mass,
            MotorInertia => &mut v.motor_inertia,
            WheelInertia => &mut v.wheel_inertia,
            GearRatio => &mut v.gear_ratio,
            ShaftStiffness => &mut v.shaft_stiffness,
            ShaftDamping => &mut v.shaft_damping,
            TireRadius => &mut v.tire_radius,
            TireWidth => &mut v.tire_width,
            UnsprungMass => &mut v.unsprung_mass,
            SprungMass => &mut v.sprung_mass,
            SpringRate => &mut v.spring_rate,
            DamperRate => &mut v.damper_rate,
            RollingCoefficient => &mut v.rolling_coefficient,
            PeakTraction => &mut v.peak_traction,
            TractionSlope => &mut v.traction_slope,
            F0 => &mut s.f0,
            C0 => &mut s.c0,
            A0 => &mut s.a0,
            A1 => &mut s.a1,
            E0 => &mut s.e0,
            KSlip => &mut s.k_slip,
            TauKt => &mut s.tau_kt,
        };
        *slot = value;
    }

    /// Checks every value against its range and the cross-conditions of SPEC §3.
    /// `origin` names where the values came from, for the message.
    pub fn validate(&self, origin: &str) -> Result<()> {
        for info in &PARAMS {
            check_range(origin, info, self.get(info.id))?;
        }
        if self.sand.k_slip >= self.vehicle.traction_slope {
            return Err(ModelError::BadValue {
                origin: origin.to_string(),
                key: "k_slip".into(),
                value: fmt_num(self.sand.k_slip),
                reason: format!(
                    "must be below traction_slope = {} (SPEC §3: K_slip < K_t)",
                    fmt_num(self.vehicle.traction_slope)
                ),
            });
        }
        Ok(())
    }
}

fn fmt_num(v: f64) -> String {
    format!("{v}")
}

fn check_range(origin: &str, info: &ParamInfo, value: f64) -> Result<()> {
    let bad = |reason: String| ModelError::BadValue {
        origin: origin.to_string(),
        key: info.name.to_string(),
        value: fmt_num(value),
        reason,
    };
    if !value.is_finite() {
        return Err(bad("must be a finite number".into()));
    }
    if info.positive && value <= 0.0 {
        return Err(bad(format!("must be positive ({})", info.unit)));
    }
    if value < info.min || value > info.max {
        return Err(bad(format!(
            "outside the plausible range [{}, {}] {} for {}; check the unit",
            info.min, info.max, info.unit, info.meaning
        )));
    }
    Ok(())
}

/// Optional descriptive keys that a parameter file may carry besides the parameters.
const TEXT_KEYS: [&str; 2] = ["name", "description"];

/// The table of tolerances a vehicle file may carry (`crate::tolerance`).
const TOLERANCE_TABLE: &str = "tolerance";

/// The parsed contents of one parameter file: its values by id, and its name if it has one.
/// Reads one group's parameters into `Params` by id (the other group stays zero): each
/// field is set by its name, not by its position in the table.
/// The tolerances a vehicle file gives, by value, as written (`crate::tolerance` reads them).
pub(crate) type GivenTolerances = Vec<(ParamId, toml::Value)>;

pub(crate) fn parse_group(
    text: &str,
    origin: &str,
    group: Group,
) -> Result<(Option<String>, Params, GivenTolerances)> {
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| ModelError::Toml {
            origin: origin.to_string(),
            message: e.to_string().trim().to_string(),
        })?;
    let wanted: Vec<&ParamInfo> = PARAMS.iter().filter(|p| p.group == group).collect();
    let tolerance_table = group == Group::Vehicle && table.contains_key(TOLERANCE_TABLE);
    for key in table.keys() {
        if tolerance_table && key == TOLERANCE_TABLE {
            continue;
        }
        if !TEXT_KEYS.contains(&key.as_str()) && !wanted.iter().any(|p| p.name == key) {
            let known: Vec<&str> = wanted.iter().map(|p| p.name).collect();
            return Err(ModelError::UnknownKey {
                origin: origin.to_string(),
                key: key.clone(),
                known: known.join(", "),
            });
        }
    }
    let name = match table.get("name") {
        None => None,
        Some(toml::Value::String(s)) => Some(s.clone()),
        Some(other) => {
            return Err(ModelError::BadValue {
                origin: origin.to_string(),
                key: "name".into(),
                value: other.to_string(),
                reason: "must be a string".into(),
            });
        }
    };
    let mut values = Params {
        vehicle: EMPTY_VEHICLE,
        sand: EMPTY_SAND,
    };
    let mut given: Vec<(ParamId, toml::Value)> = Vec::new();
    for info in wanted {
        let entry = match table.get(info.name) {
            Some(toml::Value::Table(t)) if group == Group::Vehicle => {
                inline_value(origin, info, t, &mut given)?
            }
            other => other,
        };
        let value = match entry {
            None => {
                return Err(ModelError::MissingKey {
                    origin: origin.to_string(),
                    key: info.name.to_string(),
                    meaning: info.meaning.to_string(),
                    unit: info.unit.to_string(),
                });
            }
            Some(toml::Value::Float(f)) => *f,
            Some(toml::Value::Integer(i)) => *i as f64,
            Some(other) => {
                return Err(ModelError::BadValue {
                    origin: origin.to_string(),
                    key: info.name.to_string(),
                    value: other.to_string(),
                    reason: format!("must be a number in {}", info.unit),
                });
            }
        };
        check_range(origin, info, value)?;
        values.set(info.id, value);
    }
    if group == Group::Vehicle
        && let Some(t) = table.get(TOLERANCE_TABLE)
    {
        table_tolerances(origin, t, &mut given)?;
    }
    Ok((name, values, given))
}

/// A value written `{ value = X, tolerance = T }`: the value, with its tolerance noted in
/// `given`. Any other key of the inline table is refused.
fn inline_value<'t>(
    origin: &str,
    info: &ParamInfo,
    t: &'t toml::Table,
    given: &mut Vec<(ParamId, toml::Value)>,
) -> Result<Option<&'t toml::Value>> {
    if let Some(k) = t.keys().find(|k| *k != "value" && *k != TOLERANCE_TABLE) {
        return Err(ModelError::UnknownKey {
            origin: origin.to_string(),
            key: format!("{}.{k}", info.name),
            known: "value, tolerance".into(),
        });
    }
    if let Some(spec) = t.get(TOLERANCE_TABLE) {
        given.push((info.id, spec.clone()));
    }
    Ok(t.get("value"))
}

/// The `[tolerance]` table: a tolerance per vehicle value by name; a name that is not a
/// vehicle value is refused.
fn table_tolerances(
    origin: &str,
    t: &toml::Value,
    given: &mut Vec<(ParamId, toml::Value)>,
) -> Result<()> {
    let Some(t) = t.as_table() else {
        return Err(ModelError::BadValue {
            origin: origin.to_string(),
            key: TOLERANCE_TABLE.into(),
            value: t.to_string(),
            reason: "must be a table of tolerances by vehicle value name".into(),
        });
    };
    for (k, spec) in t {
        let Some(id) = ParamId::from_name(k).filter(|id| id.info().group == Group::Vehicle) else {
            let known: Vec<&str> = PARAMS
                .iter()
                .filter(|p| p.group == Group::Vehicle)
                .map(|p| p.name)
                .collect();
            return Err(ModelError::UnknownKey {
                origin: origin.to_string(),
                key: format!("{TOLERANCE_TABLE}.{k}"),
                known: known.join(", "),
            });
        };
        if given.iter().any(|(g, _)| *g == id) {
            return Err(ModelError::BadValue {
                origin: origin.to_string(),
                key: format!("{TOLERANCE_TABLE}.{k}"),
                value: spec.to_string(),
                reason: "is also given inline with the value: give it once".into(),
            });
        }
        given.push((id, spec.clone()));
    }
    Ok(())
}

impl Vehicle {
    /// Parses a vehicle file. `origin` (usually the path) is used in error messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<(Vehicle, Option<String>)> {
        let (name, p, _) = parse_group(text, origin, Group::Vehicle)?;
        Ok((p.vehicle, name))
    }
}

impl Sand {
    /// Parses a sand file. `origin` (usually the path) is used in error messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<(Sand, Option<String>)> {
        let (name, p, _) = parse_group(text, origin, Group::Sand)?;
        let sand = p.sand;
        Ok((sand, name))
    }

    /// Writes the sand parameters as a sand file that [`Sand::from_toml`] reads back exactly.
    /// `header` lines become leading comments (provenance).
    pub fn to_toml(&self, name: &str, header: &[String]) -> String {
        let mut out = String::new();
        for line in header {
            let _ = writeln!(out, "# {line}");
        }
        let _ = writeln!(out, "name = {:?}", name);
        let p = Params {
            vehicle: EMPTY_VEHICLE,
            sand: *self,
        };
        for info in PARAMS.iter().filter(|i| i.group == Group::Sand) {
            // `{:?}` prints the shortest representation that round-trips exactly.
            let _ = writeln!(
                out,
                "{} = {:?}  # {}, {}",
                info.name,
                p.get(info.id),
                info.unit,
                info.meaning
            );
        }
        out
    }
}

pub(crate) const EMPTY_SAND: Sand = Sand {
    f0: 0.0,
    c0: 0.0,
    a0: 0.0,
    a1: 0.0,
    e0: 0.0,
    k_slip: 0.0,
    tau_kt: 0.0,
};

const EMPTY_VEHICLE: Vehicle = Vehicle {
    mass: 0.0,
    motor_inertia: 0.0,
    wheel_inertia: 0.0,
    gear_ratio: 0.0,
    shaft_stiffness: 0.0,
    shaft_damping: 0.0,
    tire_radius: 0.0,
    tire_width: 0.0,
    unsprung_mass: 0.0,
    sprung_mass: 0.0,
    spring_rate: 0.0,
    damper_rate: 0.0,
    rolling_coefficient: 0.0,
    peak_traction: 0.0,
    traction_slope: 0.0,
};
