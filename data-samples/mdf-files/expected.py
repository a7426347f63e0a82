#!/usr/bin/env python3
"""Writes FILE.channels.json beside every MF4 here: per channel group (data group and
channel group index, acquisition name) the channel names as asammdf reads them and the
group's cycle count; and for the numeric channels in groups of unique acquisition names
(or of names found once in the file), their unit and the count, first, last and sum of their
values. An independent reader (PyPI asammdf, not written by this project) for
crates/ingest/tests/mdf_files.rs.

    pip install asammdf==8.8.35 && python3 expected.py
"""
import json
import math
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
    # The values of the numeric channels named uniquely (by their group's acquisition name or
    # alone in the file), with the unit the file gives (the test's channel map says it, so the
    # map's unit check compares the strings as both readers decode them): count, first, last, sum.
    values = {}
    nonfinite = {}
    acq = [g.channel_group.acq_name or "" for g in mdf.groups]
    everywhere = [c.name for g in mdf.groups for c in g.channels]
    for i, g in enumerate(mdf.groups):
        by_group = bool(acq[i]) and acq.count(acq[i]) == 1
        for j, c in enumerate(g.channels):
            unique = everywhere.count(c.name) == 1
            if j == 0 or c.name in values or not (by_group or unique):
                continue
            try:
                s = mdf.get(c.name, group=i, index=j)
            except Exception:
                continue
            if s.samples.dtype.kind not in "uif" or len(s.samples) == 0 or s.samples.ndim != 1:
                continue
            if s.conversion is not None and getattr(s.conversion, "conversion_type", 0) not in (0, 1, 2, 3):
                continue
            v = [float(x) for x in s.samples]
            if not all(math.isfinite(x) for x in v):
                # A conversion that divides by zero (ASAP2_Demo's HYPERBOLIC); JSON has no
                # infinity: how many are not finite, and the sum of the others.
                finite = [x for x in v if math.isfinite(x)]
                nonfinite[c.name] = {"group": acq[i] if by_group else None, "unit": (c.unit or "").strip(), "n": len(v), "not_finite": len(v) - len(finite), "sum_finite": sum(finite)}
                continue
            values[c.name] = {"group": acq[i] if by_group else None, "unit": (c.unit or "").strip(), "n": len(v), "first": v[0], "last": v[-1], "sum": sum(v)}
    writer = f.read_bytes()[16:24].decode("latin-1").strip("\x00 ")  # the identification block's program
    out.write_text(json.dumps({"writer": writer, "groups": groups, "values": values, "non_finite": nonfinite}, indent=1) + "\n")
    print(out.name, len(groups), "groups")
