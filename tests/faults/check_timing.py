#!/usr/bin/env python3
"""Assertions of the fault cases on lancio-rt's telemetry CSV (--telemetry-csv); standard library only.

  check_timing.py delay A.csv B.csv N     B ran the same plan as A with lancio-sim --delay-ticks N: while the plan runs,
                                   B's measured joints at plan step s are A's at step s - N (the state comes N
                                   ticks late), and not A's at step s (the delay is real)
  check_timing.py realtime RT.csv STEPS OVERRUNS
                                   a realtime run: the plan's STEPS steps ran, in order, one per tick, no fault,
                                   at the wall clock's pace: (STEPS - 2) x 10 ms <= duration <=
                                   (STEPS + OVERRUNS) x 10 ms (a tick wakes less than a period late)
"""
import csv
import sys

FAILURES = []


def check(ok, what):
    print(("ok    " if ok else "FAIL  ") + what)
    if not ok:
        FAILURES.append(what)
    return ok


def telemetry(path):
    rows = list(csv.DictReader(open(path)))
    for r in rows:
        for k, v in r.items():
            r[k] = int(v) if k in ('tick', 'state', 'phase', 'fault', 'plan_step', 'flags', 'ball_state') else float(v)
    return rows


def by_step(rows):
    """Joint positions (7) per plan step while the plan's steps run."""
    return {r['plan_step']: [r[f'q{j}_deg'] for j in range(7)] for r in rows if r['plan_step'] >= 0}


def case_delay(a_path, b_path, n):
    a, b = by_step(telemetry(a_path)), by_step(telemetry(b_path))
    steps = sorted(set(a) & set(b))
    check(len(steps) >= 100 and steps[-1] == max(a), f"both runs executed the plan's {max(a) + 1} steps")
    late = max(max(abs(x - y) for x, y in zip(b[s], a[s - n])) for s in steps if s - n in a)
    now = max(max(abs(x - y) for x, y in zip(b[s], a[s])) for s in steps)
    check(late < 0.05, f"B's joints at step s = A's at step s-{n} within {late:.4f} deg (< 0.05)")
    check(now > 10 * late and now > 0.1, f"B's joints at step s differ from A's at step s by up to {now:.3f} deg")


def case_realtime(path, steps, overruns):
    rows = telemetry(path)
    run = [r for r in rows if r['plan_step'] >= 0]
    idx = [r['plan_step'] for r in run]
    check(idx == list(range(steps)), f"plan steps 0..{steps - 1} once each, in order ({len(idx)} rows)")
    ticks = [r['tick'] for r in run]
    check(all(t2 - t1 == 1 for t1, t2 in zip(ticks, ticks[1:])), "one plan step per tick")
    check(all(r['fault'] == 0 for r in rows), f"no fault in {len(rows)} telemetry rows")
    if len(run) == steps:
        took = run[-1]['time_s'] - run[0]['time_s']
        # Each tick wakes less than one period after its deadline (later counts as an overrun and is skipped).
        low, high = (steps - 2) * 0.010 - 0.0005, (steps + overruns) * 0.010 + 0.0005
        check(low <= took <= high, f"the plan took {took:.3f} s of wall time, within [{low:.3f}, {high:.3f}] "
                                   f"({overruns} overruns)")


def main():
    case = sys.argv[1]
    if case == 'delay':
        case_delay(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    elif case == 'realtime':
        case_realtime(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    else:
        sys.exit(f"unknown case {case}")
    if FAILURES:
        print(f"check.py {case}: {len(FAILURES)} failure(s)", file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
