#!/usr/bin/env python3
"""Pipelines of 4, 8 and 12 fit runs of one test day, for the cost per run and filter pass.

Writes OUT/runs4.toml, runs8.toml and runs12.toml: `pipelines/open-set.toml` with its four
fit runs (o01-o04) repeated once, twice and three times under new names (o01b, o01c, ...),
the held-out run dropped, every path made absolute. Time each with

    sandvib fit OUT/runsN.toml --out OUT/fitN

(release, 2 threads) and divide the fit's wall time by the runs and the filter passes it
reports (BENCHMARKS.md, "What the data determine of a0 and a1"). Usage:
`python3 benches/scale-runs.py OUT`.
"""
import pathlib
import re
import sys

root = pathlib.Path(__file__).resolve().parent.parent
src = (root / "pipelines" / "open-set.toml").read_text()
out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "scale").resolve()
out.mkdir(parents=True, exist_ok=True)

# Relative paths in the pipeline are relative to pipelines/; the copies live elsewhere.
pipelines = root / "pipelines"
text = re.sub(
    r'"(\.\./[^"]+)"',
    lambda m: '"' + str((pipelines / m.group(1)).resolve()) + '"',
    src,
)
blocks = text.split("[[runs]]")
head, runs = blocks[0], blocks[1:]
# The channel maps follow the last run block; keep them apart from it.
last, _, tail = runs[-1].partition("\n[channels")
runs[-1] = last
tail = "\n[channels" + tail
fit_runs = [r for r in runs if 'role = "fit"' in r]
if len(fit_runs) != 4:
    sys.exit(f"expected 4 fit runs in pipelines/open-set.toml, found {len(fit_runs)}")

for copies in (1, 2, 3):
    body = []
    for k in range(copies):
        suffix = "" if k == 0 else "bcdefgh"[k - 1]
        for r in fit_runs:
            body.append(re.sub(r'name = "(\w+)"', lambda m: f'name = "{m.group(1)}{suffix}"', r))
    path = out / f"runs{4 * copies}.toml"
    path.write_text(head + "".join("[[runs]]" + b.rstrip() + "\n\n" for b in body) + tail)
    print(path)
