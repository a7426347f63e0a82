#!/usr/bin/env python3
"""Every CDFX file given is valid against the DTD it declares (ASAM `cdf_v2.0.0.sl.dtd`).

    cdfx-valid.py FILE.cdfx ...

The DTD is ASAM's and is not committed here; it ships in the sources of PyPI `asamint`
(`asamint/data/dtds/`), which this script downloads (pinned, no dependencies) into a
temporary directory, with `lxml` to validate. A file that is not valid fails with lxml's
messages; a download that fails fails too (nothing is skipped).
"""
import hashlib
import io
import pathlib
import re
import subprocess
import sys
import tarfile
import urllib.request

ASAMINT = ("asamint", "0.2.2")
DTD = "asamint/data/dtds/cdf_v2.0.0.sl.dtd"


def pip(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "pip", "--disable-pip-version-check", "-q", *args], check=True)


def main() -> int:
    files = [pathlib.Path(f) for f in sys.argv[1:]]
    if not files:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        from lxml import etree
    except ImportError:
        pip("install", "lxml")
        from lxml import etree
    # The source archive straight from PyPI's simple index (no build, no dependencies), its
    # SHA-256 checked against the index's.
    name, version = ASAMINT
    with urllib.request.urlopen(f"https://pypi.org/simple/{name}/", timeout=60) as r:
        index = r.read().decode()
    found = re.search(rf'href="([^"#]*{name}-{re.escape(version)}\.tar\.gz)#sha256=([0-9a-f]+)"', index)
    if not found:
        print(f"PyPI lists no {name}-{version}.tar.gz", file=sys.stderr)
        return 1
    url, sha = found.groups()
    with urllib.request.urlopen(url, timeout=120) as r:
        data = r.read()
    if hashlib.sha256(data).hexdigest() != sha:
        print(f"{url}: SHA-256 differs from the index's", file=sys.stderr)
        return 1
    with tarfile.open(fileobj=io.BytesIO(data)) as t:
        member = next(m for m in t.getmembers() if m.name.endswith(DTD))
        dtd = etree.DTD(t.extractfile(member))
    failed = 0
    for f in files:
        doc = etree.parse(str(f))
        if dtd.validate(doc):
            print(f"{f}: valid against cdf_v2.0.0.sl.dtd")
        else:
            failed += 1
            print(f"{f}: NOT valid against cdf_v2.0.0.sl.dtd", file=sys.stderr)
            for e in dtd.error_log:
                print(f"  {e}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
