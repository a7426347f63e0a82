"""Writes a large MF4 file for the ingest benchmark (BENCHMARKS.md), and a pipeline for it:

    python3 data-samples/mdf/write_large.py /tmp/large      # /tmp/large.mf4, /tmp/large.toml
    /usr/bin/time -v target/release/sandvib ingest /tmp/large.toml --out /tmp/large-out

A 70 s drive, as the MCAP benchmark's: the five mapped groups of write_mf4.py (the sample
run ev-off-150 repeated seven times, its times shifted), and 42 unmapped channel groups at
100 Hz of 256 float32 channels each (1 kB records of noise), uncompressed, as a logger with
many ECUs writes it. About 300 MB.
"""

import sys

import numpy as np
from asammdf import MDF, Signal
from asammdf.blocks.source_utils import Source

import write_mf4

REPEAT = 7
UNMAPPED = 42  # groups of 1 kB records at 100 Hz: 300 MB in all


def main(stem):
    data = write_mf4.read_mcap(write_mf4.LOGS / "ev-off-150.mcap")
    start_ns = min(ts[0] for ts, _ in data.values())
    base_ns = start_ns // 1_000_000_000 * 1_000_000_000
    from datetime import datetime, timezone

    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.fromtimestamp(base_ns // 1_000_000_000, tz=timezone.utc)
    span = 10.1  # the sample run is 10 s long: a gap of 0.1 s between repeats
    for topic, (acq, source, fields) in write_mf4.GROUPS.items():
        times, msgs = data[topic]
        t1 = (np.asarray(times, dtype=np.int64) - base_ns) / 1e9
        t = np.concatenate([t1 + k * span for k in range(REPEAT)])
        sigs = []
        for field, ch, unit, st in fields:
            v = np.tile(np.asarray([m[field] for m in msgs], dtype=np.float64), REPEAT)
            sigs.append(write_mf4.signal(ch, unit, st, v, t))
        mdf.append(sigs, acq_name=acq,
                   acq_source=Source(source, source, "", Source.SOURCE_ECU, Source.BUS_TYPE_NONE))
    rng = np.random.default_rng(1)
    t = np.arange(0, REPEAT * span, 0.01)
    for g in range(UNMAPPED):
        sigs = [Signal(rng.standard_normal(t.size).astype(np.float32), t, name=f"ECU{g}_Sig{c}", unit="-")
                for c in range(256)]
        mdf.append(sigs, acq_name=f"ECU_{g}")
    mdf.save(f"{stem}.mf4", overwrite=True, compression=0)
    text = open(write_mf4.HERE / "mdf.toml").read()
    map_part = text[text.index("[channels.mcu_logger"):]
    with open(f"{stem}.toml", "w") as f:
        f.write(f'sand = "{write_mf4.HERE.parent / "sand/dry-sand.toml"}"\n')
        f.write(f'[vehicles]\nev = "{write_mf4.HERE.parent / "vehicles/ev-csuv.toml"}"\n')
        f.write(f'[[runs]]\nname = "large"\nlog = "{stem}.mf4"\nvehicle = "ev"\nrole = "fit"\ncontrol = "off"\nchannels = "mcu_logger"\n')
        f.write(map_part)
    print(f"wrote {stem}.mf4 and {stem}.toml")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/tmp/large")
