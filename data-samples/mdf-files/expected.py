#!/usr/bin/env python3
"""Writes FILE.channels.json beside every MF4 here: per channel group (data group and
channel group index, acquisition name) the channel names as asammdf reads them and the
group's cycle count. An independent reader (PyPI asammdf, not written by this project) for
crates/ingest/tests/mdf_files.rs.

    pip install asammdf==8.8.35 && python3 expected.py
"""
import json
import pathlib

from asammdf import MDF

here = pathlib.Path(__file__).parent
for f in sorted(list(here.glob("*.mf4")) + list(here.glob("*.MF4"))):
    mdf = MDF(str(f))
    groups = []
    for dg_index, g in enumerate(mdf.groups):
        cg = g.channel_group
        groups.append(
            {
                "data_group": dg_index,
                "acquisition_name": cg.acq_name or "",
                "cycles": int(cg.cycles_nr),
                "channels": [c.name for c in g.channels],
            }
        )
    out = f.with_name(f.name + ".channels.json")
    writer = f.read_bytes()[16:24].decode("latin-1").strip("\x00 ")  # the identification block's program
    out.write_text(json.dumps({"writer": writer, "groups": groups}, indent=1) + "\n")
    print(out.name, len(groups), "groups")
