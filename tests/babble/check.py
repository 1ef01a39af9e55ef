#!/usr/bin/env python3
"""Checks of the babble HIL cases (standard library only). Usage: check.py basic|resume DIR [TRIALS]."""
import csv
import json
import math
import sys

SETUP = (0.1141, 0.5582, 0.2639)
SETUP_DEG = (-30, 30, 20, 50, 0, 0, 0)


def fail(msg):
    print(f"check.py: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def sinusoids_for(i, trials):
    return min(1 + (5 * i) // trials, 5)


def check_info(d, trials):
    info = json.load(open(f"{d}/info.json"))
    if info["records"] != trials:
        fail(f"{info['records']} trials in the dataset, expected {trials}")
    if info["kept"] + info["discarded"] != trials:
        fail(f"kept {info['kept']} + discarded {info['discarded']} != {trials}")
    if info["dropped_bytes"] != 0 or info["warning"]:
        fail(f"the dataset has a torn tail: {info['warning']}")
    indices = sorted(t["index"] for t in info["trials"])
    if indices != list(range(trials)):
        fail(f"trial indices {indices}, expected 0..{trials - 1} once each")
    for t in info["trials"]:
        if t["sinusoids"] != sinusoids_for(t["index"], trials):
            fail(f"trial {t['index']}: {t['sinusoids']} sinusoids, expected {sinusoids_for(t['index'], trials)}")
        if t["kept"] and t["steps"] != json.loads(info["description"])["steps"]:
            fail(f"kept trial {t['index']} has {t['steps']} steps")
        if not t["kept"] and not t.get("reason"):
            fail(f"discarded trial {t['index']} has no reason")
    print(f"check.py: {trials} trials: {info['kept']} kept, {info['discarded']} discarded {info['discard_reasons']}")
    return info


def check_steps(d):
    rows = list(csv.DictReader(open(f"{d}/b.csv")))
    trials = {}
    for r in rows:
        trials.setdefault(int(r["index"]), []).append(r)
    moved = 0
    for i, steps in trials.items():
        s0 = steps[0]
        if int(s0["step"]) != 0:
            fail(f"trial {i} does not start at step 0")
        p0 = [float(s0[a]) for a in "xyz"]
        err = math.dist(p0, SETUP)
        if err > 0.005:
            fail(f"trial {i}: palm at step 0 {p0} is {err * 1000:.1f} mm from SETUP")
        q0 = [float(s0[f"q{j}"]) for j in range(7)]
        if max(abs(a - b) for a, b in zip(q0, SETUP_DEG)) > 1.0:
            fail(f"trial {i}: joints at step 0 {q0} are not the setup posture")
        u0 = [float(s0[f"u{j}"]) for j in range(7)]
        if max(abs(u) for u in u0) > 1e-9:
            fail(f"trial {i}: the first command is {u0}, expected 0 (fade-in)")
        span = max(max(float(s[f"q{j}"]) for s in steps) - min(float(s[f"q{j}"]) for s in steps) for j in range(7))
        pspan = max(max(float(s[a]) for s in steps) - min(float(s[a]) for s in steps) for a in "xyz")
        umax = max(abs(float(s[f"u{j}"])) for s in steps for j in range(7))
        if umax > 100:
            fail(f"trial {i}: a command of {umax} deg/s")
        if len(steps) >= 50 and span > 1.0 and pspan > 0.002:
            moved += 1
        print(f"check.py: trial {i}: {len(steps)} steps, palm(0) {err * 1000:.2f} mm from SETUP, "
              f"joint span {span:.1f} deg, palm span {pspan * 1000:.0f} mm, |u| <= {umax:.1f} deg/s")
    if moved == 0:
        fail("no trial moved the joints and the palm")


def main():
    mode, d = sys.argv[1], sys.argv[2]
    trials = int(sys.argv[3]) if len(sys.argv) > 3 else 6
    check_info(d, trials)
    check_steps(d)
    if mode == "resume":
        first = json.load(open(f"{d}/info_killed.json"))
        n = first["records"]
        if not 1 <= n < trials:
            fail(f"after kill -9 the dataset had {n} trials (expected some, not all)")
        if first["dropped_bytes"] != 0 and not first["warning"]:
            fail("a torn tail without a warning")
        print(f"check.py: after kill -9: {n} complete trials read back ({first['dropped_bytes']} bytes of a torn tail)")
    print("check.py: OK")


main()
