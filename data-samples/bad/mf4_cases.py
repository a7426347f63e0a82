"""Writes the MDF 4 cases of the bad-input corpus: good-short.mf4, the clean 2.5 s testrig
run of good-short.mcap as asammdf writes it (deflate data blocks, the channel map
`mcu_logger` of data-samples/mdf/mdf.toml), and one damaged copy per way an MF4 file breaks:

- truncated.mf4: cut in half (a copy that was still being written, or an aborted download);
- bad-link.mf4: the header's link to its first data group points beyond the end of the file;
- block-length.mf4: the first channel block's length field says 16 bytes, less than a
  block header (a writer bug, or a flipped bit);
- dz-size.mf4: a deflate (DZ) block's declared inflated size is 8 bytes larger than what
  its data inflates to.

    python3 data-samples/bad/mf4_cases.py   (asammdf>=8, mcap, mcap-protobuf-support)
"""

import pathlib
import struct
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "mdf"))
import write_mf4  # noqa: E402  (the fixture writer: same groups, channels and conversions)


def blocks(data, tag):
    """Offsets of every block with this 4-byte id."""
    out, i = [], data.find(tag)
    while i >= 0:
        out.append(i)
        i = data.find(tag, i + 1)
    return out


def main():
    write_mf4.LOGS = HERE
    write_mf4.HERE = HERE
    write_mf4.write("good-short", 1)
    good = (HERE / "good-short.mf4").read_bytes()

    (HERE / "truncated.mf4").write_bytes(good[: len(good) // 2])

    # HD block at 64: id, reserved, length, link count, then the links; dg_first is link 0.
    assert good[64:68] == b"##HD"
    bad = bytearray(good)
    struct.pack_into("<Q", bad, 64 + 24, len(good) + 4096)
    (HERE / "bad-link.mf4").write_bytes(bytes(bad))

    cn = blocks(good, b"##CN")[0]
    bad = bytearray(good)
    struct.pack_into("<Q", bad, cn + 8, 16)
    (HERE / "block-length.mf4").write_bytes(bytes(bad))

    # DZ: header (24 bytes), then block type (2), zip type (1), reserved (1), zip parameter
    # (4) and the inflated size (8) at +32.
    dz = blocks(good, b"##DZ")[0]
    bad = bytearray(good)
    (org,) = struct.unpack_from("<Q", bad, dz + 32)
    struct.pack_into("<Q", bad, dz + 32, org + 8)
    (HERE / "dz-size.mf4").write_bytes(bytes(bad))
    for f in ["good-short", "truncated", "bad-link", "block-length", "dz-size"]:
        print(f"{f}.mf4: {(HERE / f'{f}.mf4').stat().st_size} bytes")


if __name__ == "__main__":
    main()
