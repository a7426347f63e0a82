#!/usr/bin/env python3
"""Every DCM file here read by an independent reader, PyPI `dcmReader` (0.5.1), its values
written to FILE.values.json: per entry name its `values` (row after row for a map or a
two-dimensional block), its axes `x` and `y`, and its `texts`. crates/calib/tests/ecu_files.rs
compares sandvib's reading of each file with these. It also writes `dcmreader-written*.dcm`:
the sample as dcmReader's writer writes it.


    pip install dcmReader==0.5.1 && python3 expected.py
"""
import json
import pathlib
import tempfile

from dcmReader.dcm_reader import DcmReader

here = pathlib.Path(__file__).parent
tmp = pathlib.Path(tempfile.mkdtemp())
# A second writer: dcmReader's own, from its sample, in UTF-8 and in ISO-8859-1 (as the
# Windows tools write), so that the reader meets another writer's layout and encoding.
for name, encoding in (("dcmreader-written.dcm", "utf-8"), ("dcmreader-written-latin1.dcm", "latin-1")):
    w = DcmReader()
    w.read(str(here / "dcmreader-sample.dcm"))
    w.write(str(here / name[: -len(".dcm")]), file_encoding=encoding)
# `own-*.dcm` are sandvib's own, with constructs dcmReader does not read (text axes, text
# strings): their tests check them by hand.
for path in sorted(p for p in here.glob("*.dcm") if not p.name.startswith("own-")):
    d = DcmReader()
    source = path
    if path.name.startswith("synarius-"):
        # dcmReader stops at `VAR NAME` without `=` (synarius writes the label's name
        # there); the line holds no value, so dcmReader is given the file without those
        # lines, and without its `EINHEIT` lines (dcmReader warns on each, once per entry).
        source = tmp / path.name
        kept = [l for l in path.read_text(encoding="utf-8").splitlines(keepends=True)
                if not (l.split()[:1] in (["VAR"], ["EINHEIT"]) and "=" not in l)]
        source.write_text("".join(kept), encoding="utf-8")
    # dcmReader reads UTF-8 unless told; the Latin-1 file is read as what it is.
    d.read(str(source), file_encoding="latin-1" if "latin1" in path.name else "utf-8")
    out = {}
    for p in d.get_parameters():
        out[p.name] = {"values": [] if p.value is None else [p.value],
                       "texts": [] if p.text is None else [p.text]}
    for b in d.get_block_parameters():
        out[b.name] = {"values": [v for row in b.values for v in row]}
    for getter in ("get_characteristic_lines", "get_fixed_characteristic_lines",
                   "get_group_characteristic_lines"):
        for c in getattr(d, getter)():
            out[c.name] = {"x": list(c.values.keys()), "values": list(c.values.values())}
    for getter in ("get_characteristic_maps", "get_fixed_characteristic_maps",
                   "get_group_characteristic_maps"):
        for m in getattr(d, getter)():
            rows = list(m.values.items())
            out[m.name] = {"y": [y for y, _ in rows], "x": list(rows[0][1].keys()),
                           "values": [v for _, row in rows for v in row.values()]}
    for s in d.get_distributions():
        out[s.name] = {"x": list(s.values)}
    target = path.with_name(path.name + ".values.json")
    target.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"{path.name}: {len(out)} entries")
