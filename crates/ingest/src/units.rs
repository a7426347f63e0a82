//! Units at the ingest boundary: everything that is not SI is converted here (SPEC §1).

/// The physical dimension a canonical signal has, which decides the units it accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    Torque,
    AngularSpeed,
    Speed,
    Acceleration,
    Flag,
}

impl Dimension {
    pub fn label(self) -> &'static str {
        match self {
            Dimension::Torque => "a torque",
            Dimension::AngularSpeed => "an angular speed",
            Dimension::Speed => "a speed",
            Dimension::Acceleration => "an acceleration",
            Dimension::Flag => "a flag",
        }
    }
}

/// Standard gravity, m/s² per g.
pub const G: f64 = sandvib_model::sim::G;

/// The units each dimension accepts, with the factor to SI.
const UNITS: &[(&str, Dimension, f64)] = &[
    ("Nm", Dimension::Torque, 1.0),
    ("N m", Dimension::Torque, 1.0),
    ("N*m", Dimension::Torque, 1.0),
    ("kNm", Dimension::Torque, 1000.0),
    ("rad/s", Dimension::AngularSpeed, 1.0),
    ("rpm", Dimension::AngularSpeed, std::f64::consts::TAU / 60.0),
    (
        "1/min",
        Dimension::AngularSpeed,
        std::f64::consts::TAU / 60.0,
    ),
    (
        "deg/s",
        Dimension::AngularSpeed,
        std::f64::consts::PI / 180.0,
    ),
    ("rev/s", Dimension::AngularSpeed, std::f64::consts::TAU),
    ("m/s", Dimension::Speed, 1.0),
    ("km/h", Dimension::Speed, 1.0 / 3.6),
    ("kph", Dimension::Speed, 1.0 / 3.6),
    ("mph", Dimension::Speed, 0.44704),
    ("m/s^2", Dimension::Acceleration, 1.0),
    ("m/s2", Dimension::Acceleration, 1.0),
    ("m/s²", Dimension::Acceleration, 1.0),
    ("g", Dimension::Acceleration, G),
    ("1", Dimension::Flag, 1.0),
    ("bool", Dimension::Flag, 1.0),
    ("-", Dimension::Flag, 1.0),
];

/// The factor that converts `unit` to the SI unit of `dim`, or the units it would accept.
pub fn factor(unit: &str, dim: Dimension) -> Result<f64, String> {
    match UNITS.iter().find(|(u, _, _)| *u == unit) {
        Some((_, d, f)) if *d == dim => Ok(*f),
        Some((_, d, _)) => Err(format!(
            "unit `{unit}` is {}, but this signal is {} ({})",
            d.label(),
            dim.label(),
            accepted(dim)
        )),
        None => Err(format!(
            "unknown unit `{unit}` for {} (accepted: {})",
            dim.label(),
            accepted(dim)
        )),
    }
}

fn accepted(dim: Dimension) -> String {
    UNITS
        .iter()
        .filter(|(_, d, _)| *d == dim)
        .map(|(u, _, _)| *u)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The factor from a time unit to seconds.
pub fn time_factor(unit: &str) -> Result<f64, String> {
    Ok(match unit {
        "s" => 1.0,
        "ms" => 1e-3,
        "us" | "µs" => 1e-6,
        "ns" => 1e-9,
        other => {
            return Err(format!(
                "unknown time unit `{other}` (accepted: s, ms, us, µs, ns)"
            ));
        }
    })
}
