"""Writes the MF4 fixtures in this directory from sample MCAP logs, with asammdf: an MDF 4
writer that sandvib did not write, so that sandvib's MDF ingest is tested against files as
a third-party tool lays them out.

    pip install "asammdf>=8,<9" mcap mcap-protobuf-support protobuf
    python3 data-samples/mdf/write_mf4.py

Each run becomes one MF4 file with one channel group per logger topic, at the topic's rate
(100 Hz powertrain and wheels, 10 Hz GNSS, 500 Hz IMUs), the group named by its acquisition
name and source, time as the master channel from the file's start time (the MCAP log time of
t = 0). Only the mapped fields are written, stored as an ECU logger stores them:
- motor torque as int16 counts with a linear conversion (0.1 Nm per count),
- wheel speeds as int16 counts with a rational conversion (0.01 rad/s per count),
- the controller flag as uint8 with a value-to-value table,
- the torque request as float32, the motor speed, GNSS speed and accelerations as float64,
  identity.
The measured channels the fit reads are stored without loss (the counts are the sample
logger's resolution), so a fit on these files equals the fit on the MCAP logs; the float32
torque request is equal to float32 precision.
The two IMU groups both have a channel `Acc_Z`, so a channel map must name the `group`.
Data blocks: ev-off-150 uncompressed, ev-loaded-off-200 deflate, ev-heavy-off-200
transposed deflate (asammdf's compression 0, 1 and 2).
"""

import json
import pathlib
from datetime import datetime, timezone

import numpy as np
from asammdf import MDF, Signal
from asammdf.blocks.source_utils import Source
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

HERE = pathlib.Path(__file__).resolve().parent
LOGS = HERE.parent / "logs"

# (run, asammdf compression)
RUNS = [("ev-off-150", 0), ("ev-loaded-off-200", 1), ("ev-heavy-off-200", 2)]

# topic -> (acquisition name, source name, [(field, channel, unit, storage)])
GROUPS = {
    "/pt/state": ("PT_State", "MCU", [
        ("motor_speed_rpm", "MotorSpeed", "rpm", "f8"),
        ("motor_torque_nm", "MotorTorque", "Nm", "lin"),
        ("torque_request_nm", "TorqueRequest", "Nm", "f4"),
        ("vib_control", "VibCtrlActive", "1", "tab"),
    ]),
    "/chassis/wheels": ("Chassis_Wheels", "ESP", [
        ("fl_rad_s", "WhlSpd_FL", "rad/s", "rat"),
        ("fr_rad_s", "WhlSpd_FR", "rad/s", "rat"),
    ]),
    "/gnss/vel": ("GNSS", "GNSS receiver", [("speed_kmh", "VehSpd_GNSS", "km/h", "f8")]),
    "/imu/body": ("IMU_Body", "IMU body", [("z", "Acc_Z", "g", "f8")]),
    "/imu/tire": ("IMU_Tire", "IMU knuckle", [("z", "Acc_Z", "g", "f8")]),
}


def read_mcap(path):
    """Every message of the mapped topics: topic -> (log times in ns, list of dicts)."""
    out = {t: ([], []) for t in GROUPS}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages(topics=list(GROUPS)):
            if channel.message_encoding == "json":
                fields = json.loads(message.data)
            else:
                # Protobuf: decoded through the schema's FileDescriptorSet in the file.
                decoder = DecoderFactory().decoder_for(channel.message_encoding, schema)
                msg = decoder(message.data)
                fields = {fd.name: getattr(msg, fd.name) for fd in msg.DESCRIPTOR.fields}
            out[channel.topic][0].append(message.log_time)
            out[channel.topic][1].append(fields)
    return out


def signal(name, unit, storage, values, t):
    values = np.asarray(values, dtype=np.float64)
    if storage == "lin":
        raw = np.round(values / 0.1).astype(np.int16)
        return Signal(raw, t, name=name, unit=unit, conversion={"a": 0.1, "b": 0.0})
    if storage == "rat":
        raw = np.round(values / 0.01).astype(np.int16)
        conv = {"P1": 0.0, "P2": 0.01, "P3": 0.0, "P4": 0.0, "P5": 0.0, "P6": 1.0}
        return Signal(raw, t, name=name, unit=unit, conversion=conv)
    if storage == "tab":
        raw = np.asarray(values > 0.5, dtype=np.uint8)
        conv = {"raw_0": 0, "phys_0": 0.0, "raw_1": 1, "phys_1": 1.0}
        return Signal(raw, t, name=name, unit=unit, conversion=conv)
    return Signal(values.astype(np.float32 if storage == "f4" else np.float64), t, name=name, unit=unit)


def write(run, compression):
    data = read_mcap(LOGS / f"{run}.mcap")
    start_ns = min(ts[0] for ts, _ in data.values())
    start_s = start_ns // 1_000_000_000
    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.fromtimestamp(start_s, tz=timezone.utc)
    base_ns = start_s * 1_000_000_000
    for topic, (acq, source, fields) in GROUPS.items():
        times, msgs = data[topic]
        t = (np.asarray(times, dtype=np.int64) - base_ns) / 1e9
        sigs = [signal(ch, unit, st, [m[field] for m in msgs], t) for field, ch, unit, st in fields]
        mdf.append(
            sigs,
            acq_name=acq,
            acq_source=Source(source, source, "", Source.SOURCE_ECU, Source.BUS_TYPE_NONE),
            comment=f"sandvib sample run {run}, MCAP topic {topic}",
        )
    out = HERE / f"{run}.mf4"
    mdf.save(out, overwrite=True, compression=compression)
    print(f"wrote {out.name}: {out.stat().st_size} bytes")


if __name__ == "__main__":
    for run, compression in RUNS:
        write(run, compression)
