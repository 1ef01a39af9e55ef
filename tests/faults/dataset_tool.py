#!/usr/bin/env python3
"""Helpers of the fault cases on datasets (standard library only; the LNCD layout is in
host/dataset/include/lancio/host/dataset.hpp).

  dataset_tool.py records FILE            one line per record of a version 2 file: OFFSET END
  dataset_tool.py flip FILE OFFSET BIT    flips one bit in place
  dataset_tool.py same REF KILLED         REF and KILLED are prefixes of DIR/NAME.info.json and DIR/NAME.csv
                                          (lancio dataset info --json, export-csv): the same trials, see same()
"""
import binascii
import csv
import json
import math
import struct
import sys


def fail(msg):
    print(f"dataset_tool.py: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def records(path):
    b = open(path, "rb").read()
    if b[:4] != b"LNCD" or struct.unpack_from("<H", b, 4)[0] != 2:
        fail(f"{path}: not a version 2 dataset")
    (dlen,) = struct.unpack_from("<I", b, 12)
    p = 16 + dlen + 4
    out = []
    while p < len(b):
        magic, length, hcrc = struct.unpack_from("<4sII", b, p)
        if magic != b"TRL2" or hcrc != binascii.crc32(b[p:p + 8]):
            fail(f"{path}: no valid record header at byte {p}")
        end = p + 12 + length + 4
        out.append((p, end))
        p = end
    return out


def flip(path, offset, bit):
    with open(path, "r+b") as f:
        f.seek(offset)
        c = f.read(1)[0]
        f.seek(offset)
        f.write(bytes([c ^ (1 << bit)]))


def load(prefix):
    info = json.load(open(prefix + ".info.json"))
    steps = {}
    for r in csv.DictReader(open(prefix + ".csv")):
        steps.setdefault(int(r["index"]), []).append(r)
    return info, steps


def same(ref, killed):
    """The killed-and-resumed session holds the same trials as the uninterrupted one: every index once, the same
    seed, sinusoid count, outcome and step count, bit-identical commands (the plan of trial i depends on (seed, i)
    only); the measured joints and palm agree within what restarting the setup move leaves (printed)."""
    ri, rs = load(ref)
    ki, ks = load(killed)
    for name, info in (("reference", ri), ("killed", ki)):
        if info["skipped_records"] != 0 or info["torn_bytes"] != 0 or info["warning"]:
            fail(f"{name}: unreadable or torn records: {info['warning']}")
    rt = {t["index"]: t for t in ri["trials"]}
    kt = {t["index"]: t for t in ki["trials"]}
    kidx = [t["index"] for t in ki["trials"]]
    if sorted(kidx) != sorted(rt):
        fail(f"indices {sorted(kidx)} in the killed session, {sorted(rt)} in the reference")
    if len(set(kidx)) != len(kidx):
        fail(f"an index is in the killed session twice: {kidx}")
    worst_q = worst_p = 0.0
    for i, r in rt.items():
        k = kt[i]
        for field in ("seed", "sinusoids", "kept", "steps", "modes"):
            if r[field] != k[field]:
                fail(f"trial {i}: {field} {k[field]} after kill -9 / --resume, {r[field]} uninterrupted")
        for a, b in zip(rs[i], ks[i]):
            for j in range(7):
                if a[f"u{j}"] != b[f"u{j}"]:
                    fail(f"trial {i} step {a['step']}: command u{j} {b[f'u{j}']} vs {a[f'u{j}']}")
                worst_q = max(worst_q, abs(float(a[f"q{j}"]) - float(b[f"q{j}"])))
            worst_p = max(worst_p, math.dist([float(a[c]) for c in "xyz"], [float(b[c]) for c in "xyz"]))
    kept = sum(t["kept"] for t in rt.values())
    print(f"dataset_tool.py: {len(rt)} trials ({kept} kept) identical in index, seed, sinusoids, outcome, steps "
          f"and commands; measured joints within {worst_q:.4f} deg, palm within {worst_p * 1000:.3f} mm")
    return worst_q, worst_p


def main():
    cmd = sys.argv[1]
    if cmd == "records":
        for a, b in records(sys.argv[2]):
            print(a, b)
    elif cmd == "flip":
        flip(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    elif cmd == "same":
        q, p = same(sys.argv[2], sys.argv[3])
        max_q = float(sys.argv[4]) if len(sys.argv) > 4 else 0.05
        max_p = float(sys.argv[5]) if len(sys.argv) > 5 else 0.0005
        if q > max_q or p > max_p:
            fail(f"measured paths differ more than {max_q} deg / {max_p * 1000} mm")
    else:
        fail(f"unknown command {cmd}")


if __name__ == "__main__":
    main()
