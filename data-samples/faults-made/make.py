"""Faults of the open fault set's kinds at other places, magnitudes and channels, injected into
the open set's protobuf logs with foxglove's own Python MCAP reader and writer (`pip install
mcap mcap-protobuf-support protobuf zstandard`), so that sandvib's checks are tried on faults it
was not tuned on. Messages the fault does not touch keep their bytes; touched ones are decoded
and encoded again with the file's own descriptors. Deterministic: running it again gives the
same files. Run from this folder: `python3 make.py`.
"""
import math

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

SRC = "../open-set/logs"


def classes(reader):
    """Message class per schema id, from the file's FileDescriptorSets."""
    out = {}
    for sc in reader.get_summary().schemas.values():
        fds = descriptor_pb2.FileDescriptorSet.FromString(sc.data)
        pool = descriptor_pool.DescriptorPool()
        for f in fds.file:
            pool.Add(f)
        out[sc.id] = message_factory.GetMessageClass(pool.FindMessageTypeByName(sc.name))
    return out


def rewrite(src, dst, edit, drop=None):
    """Copies `src` to `dst`; `edit(topic, t, msg)` changes a decoded message in place and
    returns True when it did (or a new log time in ns as an int), `drop(topic, t)` removes one.
    `t` is seconds from the log's first message."""
    with open(f"{SRC}/{src}", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        cls = classes(reader)
        meta = list(reader.iter_metadata())
        msgs = list(reader.iter_messages(log_time_order=False))
    t0 = min(m.log_time for _, _, m in msgs)
    with open(f"logs/{dst}", "wb") as out:
        w = Writer(out, chunk_size=128 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="", library="mcap-python (sandvib faults-made)")
        for sc in summary.schemas.values():
            w.register_schema(name=sc.name, encoding=sc.encoding, data=sc.data)
        for ch in summary.channels.values():
            w.register_channel(topic=ch.topic, message_encoding=ch.message_encoding,
                               schema_id=ch.schema_id, metadata=dict(ch.metadata))
        for m in meta:
            w.add_metadata(m.name, dict(m.metadata))
        rows = []
        for schema, channel, m in msgs:
            t = (m.log_time - t0) * 1e-9
            if drop and drop(channel.topic, t):
                continue
            data, log_time, pub = m.data, m.log_time, m.publish_time
            msg = cls[channel.schema_id].FromString(m.data)
            changed = edit(channel.topic, t, msg)
            if changed is True:
                data = msg.SerializeToString()
            elif isinstance(changed, int) and not isinstance(changed, bool):
                log_time = pub = changed
            rows.append((log_time, channel.id, m.sequence, pub, data))
        rows.sort(key=lambda r: r[0])
        for log_time, cid, seq, pub, data in rows:
            w.add_message(channel_id=cid, log_time=log_time, data=data, publish_time=pub,
                          sequence=seq)
        w.finish()


def offset(src, dst, topic_name, seconds):
    """Every message of one topic stamped `seconds` late."""
    with open(f"{SRC}/{src}", "rb") as f:
        t0 = min(m.log_time for _, _, m in make_reader(f).iter_messages())

    def edit(topic, t, msg):
        if topic == topic_name:
            return t0 + round((t + seconds) * 1e9)
        return None
    rewrite(src, dst, edit)


def main():
    # m01: the body IMU of run 03 stamped 40 ms late (the first measurement).
    offset("run03_evloaded_protobuf.mcap", "run03_body_late40ms.mcap", "/imu/body", 0.040)

    # m02: both wheel speeds of run 04 stuck at their value of 7.00 s for 0.6 s.
    held = {}

    def stuck(topic, t, msg):
        if topic != "/chassis/wheels":
            return None
        if 6.995 <= t < 7.0 and not held:
            held["v"] = (msg.fl_rad_s, msg.fr_rad_s)
        if 7.0 <= t < 7.6 and held:
            msg.fl_rad_s, msg.fr_rad_s = held["v"]
            return True
        return None
    rewrite("run04_evheavy_protobuf.mcap", "run04_wheels_stuck600ms.mcap", stuck)

    # m03: the knuckle of run 01 clipped at ±60 % of its largest |z| (a ±8 g range, say).
    with open(f"{SRC}/run01_ev_protobuf.mcap", "rb") as f:
        r = make_reader(f)
        cls = classes(r)
        peak = max(abs(cls[s.id].FromString(m.data).z)
                   for s, c, m in r.iter_messages(topics=["/imu/knuckle_fl"]))
    lim = 0.6 * peak

    def clip(topic, t, msg):
        if topic == "/imu/knuckle_fl" and abs(msg.z) > lim:
            msg.z = math.copysign(lim, msg.z)
            return True
        return None
    rewrite("run01_ev_protobuf.mcap", "run01_knuckle_clip60.mcap", clip)

    # m04: the motor torque of run 03 NaN for 0.3 s from 9.0 s (the model's input).
    def nan(topic, t, msg):
        if topic == "/pt/state" and 9.0 <= t < 9.3:
            msg.motor_torque_nm = float("nan")
            return True
        return None
    rewrite("run03_evloaded_protobuf.mcap", "run03_torque_nan300ms.mcap", nan)

    # m05: the GNSS speed of run 04 logged in m/s while the map says km/h.
    def kmh(topic, t, msg):
        if topic == "/gnss/vel":
            msg.speed_kmh = msg.speed_kmh / 3.6
            return True
        return None
    rewrite("run04_evheavy_protobuf.mcap", "run04_gnss_m_s.mcap", kmh)

    # m06: the wheel speeds of run 01 missing for 1 s from 4.0 s (a 100 Hz channel).
    rewrite("run01_ev_protobuf.mcap", "run01_wheels_dropout1s.mcap", lambda *a: None,
            drop=lambda topic, t: topic == "/chassis/wheels" and 4.0 <= t < 5.0)

    # m07: the body IMU of run 03 logged in m/s² (with gravity) while the map says g.
    def ms2(topic, t, msg):
        if topic == "/imu/body":
            msg.z = msg.z * 9.81
            return True
        return None
    rewrite("run03_evloaded_protobuf.mcap", "run03_body_m_s2.mcap", ms2)

    # m08: three single-message glitches of the left front wheel in run 04 (it reads three
    # times its speed for one message), at 2.5, 6.5 and 10.5 s.
    hit = set()

    def glitch(topic, t, msg):
        if topic != "/chassis/wheels":
            return None
        for at in (2.5, 6.5, 10.5):
            if at <= t and at not in hit:
                hit.add(at)
                msg.fl_rad_s = 3.0 * msg.fl_rad_s
                return True
        return None
    rewrite("run04_evheavy_protobuf.mcap", "run04_wheel_spikes.mcap", glitch)


if __name__ == "__main__":
    main()
