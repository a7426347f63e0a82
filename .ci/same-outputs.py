#!/usr/bin/env python3
"""The fit, validation and calibration outputs of a pipeline run against the committed ones.

    same-outputs.py check  NAME OUT_DIR   # exit 1 and a diff when a file differs
    same-outputs.py update NAME OUT_DIR   # write the committed copy from OUT_DIR

The committed copies are in pipelines/outputs/NAME/. Wall times are the one thing a run
does not repeat (every other byte is the same on every run: thread-count independent, seeded),
so `wall_time_s` is blanked in both before they are compared. A refactor must leave these
files byte-identical; a change that moves a number updates them in the same commit, and the
diff shows what moved.
"""
import difflib
import json
import pathlib
import sys

FILES = [
    "fit.json",
    "validation.json",
    "modes.json",
    "calibration.json",
    "calibration.dcm",
    "calibration.cdfx",
    "sand-fitted.toml",
]


def redacted(path: pathlib.Path) -> str:
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".json":
        doc = json.loads(text)
        if isinstance(doc, dict) and "wall_time_s" in doc:
            doc["wall_time_s"] = None
        text = json.dumps(doc, indent=2, ensure_ascii=False) + "\n"
    return text


def main() -> int:
    if len(sys.argv) != 4 or sys.argv[1] not in ("check", "update"):
        print(__doc__, file=sys.stderr)
        return 2
    mode, name, out = sys.argv[1], sys.argv[2], pathlib.Path(sys.argv[3])
    committed = pathlib.Path(__file__).resolve().parent.parent / "pipelines" / "outputs" / name
    failed = False
    for f in FILES:
        fresh = out / f
        if not fresh.exists():
            print(f"{name}: the run wrote no {f}", file=sys.stderr)
            failed = True
            continue
        text = redacted(fresh)
        kept = committed / f
        if mode == "update":
            kept.parent.mkdir(parents=True, exist_ok=True)
            kept.write_text(text, encoding="utf-8")
            continue
        if not kept.exists():
            print(f"{name}: no committed {kept}", file=sys.stderr)
            failed = True
            continue
        want = kept.read_text(encoding="utf-8")
        if want != text:
            failed = True
            diff = difflib.unified_diff(
                want.splitlines(), text.splitlines(), str(kept), str(fresh), lineterm="", n=1
            )
            lines = list(diff)
            print(f"{name}: {f} differs from the committed copy:", file=sys.stderr)
            print("\n".join(lines[:60]), file=sys.stderr)
            if len(lines) > 60:
                print(f"... {len(lines) - 60} more diff lines", file=sys.stderr)
    if mode == "check" and not failed:
        print(f"{name}: fit, validation and calibration outputs identical to pipelines/outputs/{name}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
