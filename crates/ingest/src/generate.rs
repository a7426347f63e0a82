//! The test-log generator: simulated runs written as a real data logger would write them.
//!
//! The "testrig" logger that the sample pipeline maps has these channels:
//!
//! | topic / CSV column | rate | content | unit |
//! |---|---|---|---|
//! | `/pt/state` `motor_speed_rpm`, `motor_torque_nm`, `torque_request_nm`, `vib_control` | 100 Hz | powertrain | rpm, Nm, Nm, bool |
//! | `/chassis/wheels` `fl_rad_s`, `fr_rad_s`, `rl_rad_s`, `rr_rad_s` | 100 Hz | wheel speeds (front driven) | rad/s |
//! | `/gnss/vel` `speed_kmh` | 10 Hz, 20 ms latency | vehicle speed | km/h |
//! | `/imu/body` `x`, `y`, `z` | 500 Hz | body acceleration, z includes gravity | g |
//! | `/imu/tire` `z` | 500 Hz | tire (axle) acceleration, includes gravity | g |
//!
//! Every sample carries Gaussian sensor noise, is quantized to the sensor's resolution, and
//! is taken at a jittered time (±0.2 ms). Everything is drawn from one seeded generator, so a
//! seed gives the same bytes every time. The CSV variant is a German-style union-of-timestamps
//! export: `;` separator, decimal comma, time in ms, empty cells between a channel's samples.

use crate::error::{IngestError, Result};
use prost::Message as _;
use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor, Value as PValue};
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};
use sandvib_model::rng::SplitMix64;
use sandvib_model::sim::{G, Trajectory, idx};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Which file a generated run is written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LogFormat {
    McapProtobuf,
    McapJson,
    Csv,
}

impl LogFormat {
    pub fn extension(self) -> &'static str {
        match self {
            LogFormat::McapProtobuf | LogFormat::McapJson => "mcap",
            LogFormat::Csv => "csv",
        }
    }
}

/// What the logger records besides the simulation: torque request and controller state.
#[derive(Debug, Clone)]
pub struct Recording<'a> {
    pub truth: &'a Trajectory,
    /// Torque request at each truth sample, Nm (equal to the motor torque for off-runs).
    pub torque_request: &'a [f64],
    /// 1 while the vibration controller runs.
    pub vib_control: bool,
    /// Loaded tire radius, m (the undriven wheels' speed is V / r).
    pub tire_radius: f64,
    /// Seed of noise and jitter.
    pub seed: u64,
    /// Written as MCAP metadata record `sandvib.run` (and ignored by CSV).
    pub metadata: BTreeMap<String, String>,
    /// Attached to an MCAP log (for example the calibration of an on-run).
    pub attachments: Vec<(String, String, Vec<u8>)>,
    /// The MCAP log time of t = 0, ns since the Unix epoch ([`BASE_NS`] unless a plan says
    /// otherwise); CSV exports count from 0.
    pub start_ns: i64,
}

/// A sensor: its channel, rate, latency, noise and resolution.
struct Sensor {
    topic: &'static str,
    rate: f64,
    latency: f64,
    fields: &'static [(&'static str, Quantity, f64, f64)],
}

/// What a field measures, in its logged unit.
#[derive(Clone, Copy)]
enum Quantity {
    MotorSpeedRpm,
    MotorTorque,
    TorqueRequest,
    VibControl,
    WheelSpeedFront,
    WheelSpeedRear,
    SpeedKmh,
    Zero,
    BodyAccelG,
    TireAccelG,
}

/// (field, quantity, noise σ, resolution), all in the logged unit.
const SENSORS: [Sensor; 5] = [
    Sensor {
        topic: "/pt/state",
        rate: 100.0,
        latency: 0.0,
        fields: &[
            ("motor_speed_rpm", Quantity::MotorSpeedRpm, 0.5, 0.25),
            ("motor_torque_nm", Quantity::MotorTorque, 0.5, 0.1),
            ("torque_request_nm", Quantity::TorqueRequest, 0.0, 0.1),
            ("vib_control", Quantity::VibControl, 0.0, 1.0),
        ],
    },
    Sensor {
        topic: "/chassis/wheels",
        rate: 100.0,
        latency: 0.0,
        fields: &[
            ("fl_rad_s", Quantity::WheelSpeedFront, 0.02, 0.01),
            ("fr_rad_s", Quantity::WheelSpeedFront, 0.02, 0.01),
            ("rl_rad_s", Quantity::WheelSpeedRear, 0.02, 0.01),
            ("rr_rad_s", Quantity::WheelSpeedRear, 0.02, 0.01),
        ],
    },
    Sensor {
        topic: "/gnss/vel",
        rate: 10.0,
        latency: 0.02,
        fields: &[("speed_kmh", Quantity::SpeedKmh, 0.05, 0.01)],
    },
    Sensor {
        topic: "/imu/body",
        rate: 500.0,
        latency: 0.0,
        fields: &[
            ("x", Quantity::Zero, 0.005, 0.001),
            ("y", Quantity::Zero, 0.005, 0.001),
            ("z", Quantity::BodyAccelG, 0.005, 0.001),
        ],
    },
    Sensor {
        topic: "/imu/tire",
        rate: 500.0,
        latency: 0.0,
        fields: &[("z", Quantity::TireAccelG, 0.01, 0.001)],
    },
];

/// The log time of t = 0 in generated MCAP files, ns since the epoch (mid-December 2025).
/// CSV exports count from 0.
pub const BASE_NS: i64 = 1_765_000_000_000_000_000;

/// Timestamp jitter, s (uniform in ±this).
const JITTER: f64 = 2e-4;

/// One logged sample: time (ns) and field values.
struct Sample {
    t_ns: i64,
    values: Vec<f64>,
}

/// Linear interpolation of a uniformly sampled truth column at time `t`.
fn at(truth: &Trajectory, f: impl Fn(usize) -> f64, t: f64) -> f64 {
    let dt = truth.t[1] - truth.t[0];
    let pos = ((t - truth.t[0]) / dt).clamp(0.0, (truth.t.len() - 1) as f64);
    let i = (pos as usize).min(truth.t.len() - 2);
    let w = pos - i as f64;
    f(i) + w * (f(i + 1) - f(i))
}

fn quantity(rec: &Recording, q: Quantity, t: f64) -> f64 {
    let tr = rec.truth;
    match q {
        Quantity::MotorSpeedRpm => {
            at(tr, |i| tr.x[i][idx::OMEGA_M], t) * 60.0 / std::f64::consts::TAU
        }
        Quantity::MotorTorque => at(tr, |i| tr.aux[i].t_m, t),
        Quantity::TorqueRequest => at(tr, |i| rec.torque_request[i], t),
        Quantity::VibControl => f64::from(u8::from(rec.vib_control)),
        Quantity::WheelSpeedFront => at(tr, |i| tr.x[i][idx::OMEGA_W], t),
        // Undriven rear wheels roll without slip.
        Quantity::WheelSpeedRear => at(tr, |i| tr.x[i][idx::V], t) / rec.tire_radius,
        Quantity::SpeedKmh => at(tr, |i| tr.x[i][idx::V], t) * 3.6,
        Quantity::Zero => 0.0,
        // Upward-positive accelerometers that read +1 g at rest.
        Quantity::BodyAccelG => 1.0 + at(tr, |i| tr.aux[i].a_body, t) / G,
        Quantity::TireAccelG => 1.0 + at(tr, |i| tr.aux[i].a_tire, t) / G,
    }
}

/// The samples of every sensor, drawn in a fixed order from one generator.
fn sample_all(rec: &Recording) -> Vec<Vec<Sample>> {
    let mut rng = SplitMix64::new(rec.seed ^ 0x5359_4E54_4845_5349);
    let t_end = *rec.truth.t.last().expect("a trajectory has samples");
    SENSORS
        .iter()
        .map(|s| {
            let n = (t_end * s.rate).floor() as usize;
            (0..=n)
                .filter_map(|k| {
                    let nominal = k as f64 / s.rate;
                    let jitter = JITTER * (2.0 * rng.uniform() - 1.0);
                    let t_sample = (nominal + jitter).clamp(0.0, t_end);
                    let values = s
                        .fields
                        .iter()
                        .map(|&(_, q, sigma, res)| {
                            let noisy = quantity(rec, q, t_sample) + sigma * rng.normal();
                            (noisy / res).round() * res
                        })
                        .collect();
                    // A latency means the value of t is logged at t + latency.
                    let t_log = t_sample + s.latency;
                    (t_log <= t_end).then_some(Sample {
                        t_ns: (t_log * 1e9).round() as i64,
                        values,
                    })
                })
                .collect()
        })
        .collect()
}

/// The protobuf schema of every testrig topic, as a FileDescriptorSet.
fn descriptor_set() -> FileDescriptorSet {
    let message = |name: &str, fields: &[(&str, Type)]| DescriptorProto {
        name: Some(name.into()),
        field: fields
            .iter()
            .enumerate()
            .map(|(i, (f, ty))| FieldDescriptorProto {
                name: Some((*f).into()),
                number: Some(i as i32 + 1),
                label: Some(Label::Optional as i32),
                r#type: Some(*ty as i32),
                json_name: Some((*f).into()),
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    };
    let d = Type::Double;
    FileDescriptorSet {
        file: vec![FileDescriptorProto {
            name: Some("sandvib/testrig.proto".into()),
            package: Some("sandvib.testrig".into()),
            syntax: Some("proto3".into()),
            message_type: vec![
                message(
                    "PtState",
                    &[
                        ("motor_speed_rpm", d),
                        ("motor_torque_nm", d),
                        ("torque_request_nm", d),
                        ("vib_control", Type::Bool),
                    ],
                ),
                message(
                    "Wheels",
                    &[
                        ("fl_rad_s", d),
                        ("fr_rad_s", d),
                        ("rl_rad_s", d),
                        ("rr_rad_s", d),
                    ],
                ),
                message("GnssVel", &[("speed_kmh", d)]),
                message("Imu", &[("x", d), ("y", d), ("z", d)]),
                message("ImuZ", &[("z", d)]),
            ],
            ..Default::default()
        }],
    }
}

const PROTO_NAMES: [&str; 5] = [
    "sandvib.testrig.PtState",
    "sandvib.testrig.Wheels",
    "sandvib.testrig.GnssVel",
    "sandvib.testrig.Imu",
    "sandvib.testrig.ImuZ",
];

fn gen_err(message: String) -> IngestError {
    IngestError::Mcap {
        file: "generated log".into(),
        message,
    }
}

/// A generation plan: `sandvib generate PLAN.toml`. Paths are relative to the plan file.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub runs: Vec<PlanRun>,
}

#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRun {
    /// File stem of the run's logs.
    pub name: String,
    pub vehicle: String,
    /// The truth.
    pub sand: String,
    /// Torque profile, initial speed, duration, surface.
    pub scenario: String,
    /// Files to write; the first MCAP format gets `<name>.mcap`, a second `<name>.json.mcap`.
    pub formats: Vec<LogFormat>,
    /// Seed of sensor noise and jitter.
    pub seed: u64,
    /// A calibration (DCM): the run is simulated with the vibration controller on, and the
    /// file is attached to the run's MCAP log as `calibration.dcm`.
    #[serde(default)]
    pub calibration: Option<String>,
    /// The wall-clock time of the run's start, UTC (`2026-06-02T09:00:00Z`), written as the
    /// MCAP log times; default [`BASE_NS`]. A test day is dated by it in `summary.json`.
    #[serde(default)]
    pub start: Option<String>,
}

/// Writes a recording as an MCAP file (zstd chunks, with summary and indexes).
pub fn to_mcap(rec: &Recording, protobuf: bool) -> Result<Vec<u8>> {
    let samples = sample_all(rec);
    let fds = descriptor_set().encode_to_vec();
    let pool = DescriptorPool::decode(fds.as_slice()).map_err(|e| gen_err(e.to_string()))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(256 * 1024))
        .profile("sandvib-testrig")
        .create(std::io::Cursor::new(Vec::new()))
        .map_err(|e| gen_err(e.to_string()))?;
    let mut channels = Vec::new();
    let mut descs: Vec<MessageDescriptor> = Vec::new();
    for (s, name) in SENSORS.iter().zip(PROTO_NAMES) {
        let schema = if protobuf {
            w.add_schema(name, "protobuf", &fds)
        } else {
            w.add_schema(name, "jsonschema", json_schema(s).as_bytes())
        }
        .map_err(|e| gen_err(e.to_string()))?;
        let enc = if protobuf { "protobuf" } else { "json" };
        channels.push(
            w.add_channel(schema, s.topic, enc, &BTreeMap::new())
                .map_err(|e| gen_err(e.to_string()))?,
        );
        descs.push(
            pool.get_message_by_name(name)
                .ok_or_else(|| gen_err(format!("no message {name}")))?,
        );
    }
    // Messages go in log-time order across topics, as a logger writes them.
    let mut order: Vec<(i64, usize, usize)> = samples
        .iter()
        .enumerate()
        .flat_map(|(si, ss)| ss.iter().enumerate().map(move |(k, s)| (s.t_ns, si, k)))
        .collect();
    order.sort();
    let base_ns = rec.start_ns;
    let mut seq = vec![0u32; SENSORS.len()];
    for (t_ns, si, k) in order {
        let s = &samples[si][k];
        let sensor = &SENSORS[si];
        let data = if protobuf {
            let mut m = DynamicMessage::new(descs[si].clone());
            for ((field, q, _, _), v) in sensor.fields.iter().zip(&s.values) {
                let value = match q {
                    Quantity::VibControl => PValue::Bool(*v > 0.5),
                    _ => PValue::F64(*v),
                };
                m.set_field_by_name(field, value);
            }
            m.encode_to_vec()
        } else {
            let mut o = serde_json::Map::new();
            for ((field, q, _, _), v) in sensor.fields.iter().zip(&s.values) {
                let value = match q {
                    Quantity::VibControl => serde_json::Value::Bool(*v > 0.5),
                    _ => serde_json::json!(v),
                };
                o.insert((*field).into(), value);
            }
            serde_json::to_vec(&o).map_err(|e| gen_err(e.to_string()))?
        };
        seq[si] += 1;
        let time = (base_ns + t_ns) as u64;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channels[si],
                sequence: seq[si],
                log_time: time,
                publish_time: time,
            },
            &data,
        )
        .map_err(|e| gen_err(e.to_string()))?;
    }
    w.write_metadata(&mcap::records::Metadata {
        name: "sandvib.run".into(),
        metadata: rec.metadata.clone(),
    })
    .map_err(|e| gen_err(e.to_string()))?;
    for (name, media, data) in &rec.attachments {
        w.attach(&mcap::Attachment {
            log_time: base_ns as u64,
            create_time: base_ns as u64,
            name: name.clone(),
            media_type: media.clone(),
            data: std::borrow::Cow::Borrowed(data),
        })
        .map_err(|e| gen_err(e.to_string()))?;
    }
    w.finish().map_err(|e| gen_err(e.to_string()))?;
    Ok(w.into_inner().into_inner())
}

fn json_schema(s: &Sensor) -> String {
    let props: Vec<String> = s
        .fields
        .iter()
        .map(|(f, q, _, _)| {
            let ty = if matches!(q, Quantity::VibControl) {
                "boolean"
            } else {
                "number"
            };
            format!("\"{f}\":{{\"type\":\"{ty}\"}}")
        })
        .collect();
    format!(
        "{{\"type\":\"object\",\"properties\":{{{}}}}}",
        props.join(",")
    )
}

/// CSV column names of the testrig export, in field order per sensor.
pub const CSV_COLUMNS: [&[&str]; 5] = [
    &[
        "Motor_Speed[rpm]",
        "Motor_Torque[Nm]",
        "Torque_Request[Nm]",
        "VibCtrl_Active[-]",
    ],
    &[
        "Wheel_FL[rad/s]",
        "Wheel_FR[rad/s]",
        "Wheel_RL[rad/s]",
        "Wheel_RR[rad/s]",
    ],
    &["GNSS_Speed[km/h]"],
    &["Body_Acc_X[g]", "Body_Acc_Y[g]", "Body_Acc_Z[g]"],
    &["Tire_Acc_Z[g]"],
];

/// Writes a recording as a union-of-timestamps CSV: `;`, decimal comma, time in ms.
pub fn to_csv(rec: &Recording) -> Vec<u8> {
    let samples = sample_all(rec);
    let width: usize = CSV_COLUMNS.iter().map(|c| c.len()).sum();
    let mut rows: BTreeMap<i64, Vec<Option<f64>>> = BTreeMap::new();
    let mut offset = 0;
    for (si, ss) in samples.iter().enumerate() {
        for s in ss {
            let row = rows.entry(s.t_ns).or_insert_with(|| vec![None; width]);
            for (j, v) in s.values.iter().enumerate() {
                row[offset + j] = Some(*v);
            }
        }
        offset += CSV_COLUMNS[si].len();
    }
    let mut out = String::from("Time[ms]");
    for c in CSV_COLUMNS.iter().flat_map(|c| c.iter()) {
        out.push(';');
        out.push_str(c);
    }
    out.push('\n');
    for (t_ns, row) in rows {
        let _ = write!(
            out,
            "{}",
            format!("{:.6}", t_ns as f64 * 1e-6).replace('.', ",")
        );
        for cell in row {
            out.push(';');
            if let Some(v) = cell {
                out.push_str(&format!("{v:.6}").replace('.', ","));
            }
        }
        out.push('\n');
    }
    out.into_bytes()
}

/// The truth at 1 kHz as CSV (SI units, comma separated), for tests and the sample README.
pub fn truth_csv(rec: &Recording) -> Vec<u8> {
    let tr = rec.truth;
    let mut out = String::from(
        "t,motor_speed,wheel_speed,vehicle_speed,motor_torque,torque_request,accel_body,accel_tire,slip,z_t\n",
    );
    for i in 0..tr.t.len() {
        let _ = writeln!(
            out,
            "{:.6},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e}",
            tr.t[i],
            tr.x[i][idx::OMEGA_M],
            tr.x[i][idx::OMEGA_W],
            tr.x[i][idx::V],
            tr.aux[i].t_m,
            rec.torque_request[i],
            tr.aux[i].a_body,
            tr.aux[i].a_tire,
            tr.aux[i].slip,
            tr.x[i][idx::Z_T]
        );
    }
    out.into_bytes()
}
