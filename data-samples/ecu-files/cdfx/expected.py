#!/usr/bin/env python3
"""The synarius CDFX files read by an independent reader (Python's xml.etree, not written
for sandvib): per instance its numbers (`V`, in document order, value groups flattened) and
its texts (`VT`), written to FILE.values.json. crates/calib/tests/cdfx_files.rs compares
sandvib's reading of each file with these, and `diff` of the two files with the labels
whose numbers or texts differ here (or that only one file has).

    python3 expected.py
"""
import json
import pathlib
import xml.etree.ElementTree as ET

here = pathlib.Path(__file__).parent
for path in sorted(here.glob("synarius-*.cdfx")):
    out = {}
    for inst in ET.parse(path).getroot().iter("SW-INSTANCE"):
        name = inst.findtext("SHORT-NAME")
        phys = inst.find("SW-VALUE-CONT/SW-VALUES-PHYS")
        out[name] = {
            "values": [float(v.text) for v in phys.iter("V")],
            "texts": [v.text or "" for v in phys.iter("VT")],
        }
    target = path.with_name(path.name + ".values.json")
    target.write_text(json.dumps(out, sort_keys=True) + "\n", encoding="utf-8")
    print(f"{path.name}: {len(out)} instances")
