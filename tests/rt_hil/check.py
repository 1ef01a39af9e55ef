#!/usr/bin/env python3
"""Assertions of the rt_hil cases on what was measured: lancio-rt's CAN log (--log-can, candump -l), its
telemetry CSV (lancio run --telemetry or lancio-rt --telemetry-csv) and the CLI's JSON. Prints the measured
values; exits 1 with the reasons when an assertion fails.

  check.py throw DIR   (DIR/can.log, DIR/tel.csv, DIR/run.json, DIR/rt.out)
  check.py mute DIR    (DIR/can.log, DIR/rt.csv, DIR/rt.out)
  check.py ifdown DIR  (DIR/can.log, DIR/rt.csv, DIR/events)
"""
import csv
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import canlog  # noqa: E402

FAILURES = []
SETUP_PALM = (0.1141, 0.5582, 0.2639)


def check(ok, what):
    print(("ok    " if ok else "FAIL  ") + what)
    if not ok:
        FAILURES.append(what)
    return ok


def telemetry(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in r.items():
            r[k] = float(v) if k not in ('tick', 'state', 'phase', 'fault', 'plan_step', 'flags', 'ball_state') else int(v)
    return rows


def dist(a, b):
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


# ---------------------------------------------------------------------------------------------------------------
def case_throw(d):
    """1 s of joint 3 at 10 deg/s, release at step 80, hand-open lead 0.46 s (46 ticks)."""
    steps, release, lead, elbow, vel = 100, 80, 46, 3, 10.0
    run = json.load(open(os.path.join(d, 'run.json')))
    check(run['outcome'] == 'done' and run['fault'] is None, f"lancio run: outcome {run['outcome']}, fault {run['fault']}")
    L = canlog.Log(os.path.join(d, 'can.log'))
    tel = {r['tick']: r for r in telemetry(os.path.join(d, 'tel.csv'))}

    # Step 0: the tick lancio-rt switched the arm joints to velocity mode (SET_CONTROL_MODE 2) for the plan.
    to_vel = [(t, j) for t, j, c, p in L.commands if c == canlog.SET_CONTROL_MODE and j < 7 and p[:1] == b'\x02']
    if not check(len(to_vel) == 7 and len({t for t, _ in to_vel}) == 1,
                 f"plan start: one tick switches all 7 arm joints to velocity mode ({len(to_vel)} frames)"):
        return
    t0 = to_vel[0][0]
    # Every step's VELOCITY_MOVEs: joint 3 at vel, the others 0, one tick each, steps ticks.
    vm = {}
    for t, j, c, p in L.commands:
        if c == canlog.VELOCITY_MOVE and j < 7:
            vm.setdefault(t, {})[j] = canlog.vel_deg_s(p)
    plan_ticks = [t for t in sorted(vm) if t >= t0 and any(abs(v) > 1e-9 for v in vm[t].values())]
    check(plan_ticks == list(range(t0, t0 + steps)),
          f"CAN log: {steps} consecutive ticks of plan VELOCITY_MOVEs from tick {t0} (got {len(plan_ticks)})")
    check(all(abs(vm[t][elbow] - vel) < 0.01 and all(abs(vm[t][j]) < 1e-9 for j in range(7) if j != elbow)
              for t in plan_ticks), f"CAN log: every step commands joint {elbow} at {vel} deg/s, the others 0")
    tel_steps = {r['plan_step']: t for t, r in tel.items() if r['plan_step'] >= 0}
    check(all(tel_steps.get(k) == t0 + k for k in range(steps)),
          f"telemetry: plan_step k at tick {t0}+k for k = 0..{steps - 1} ({len(tel_steps)} steps recorded)")
    t_release = t0 + release

    # Hand open: POSITION_MOVE to joints 7..15 (board 4 axis 1, boards 5..8), all in one tick.
    opens = [(t, j) for t, j, c, p in L.commands if c == canlog.POSITION_MOVE and j >= 7 and t >= t0]
    check(sorted(j for _, j in opens) == list(range(7, 16)), f"hand-open: one POSITION_MOVE to each of joints 7..15 "
          f"(joints {sorted(j for _, j in opens)})")
    open_ticks = sorted({t for t, _ in opens})
    if check(len(open_ticks) == 1, f"hand-open frames in one tick ({open_ticks})"):
        t_open = open_ticks[0]
        n = L.ticks_between(t_open, t_release)
        print(f"      measured: hand-open frames at tick {t_open} (plan step {t_open - t0}), release step {release} at tick "
              f"{t_release}: {n} TICK frames between")
        check(n == lead, f"CAN log: hand-open exactly {lead} ticks before the release step (measured {n})")
        check(tel.get(t_open, {}).get('flags', 0) & 1 == 1, "telemetry: hand_open_sent flag in the hand-open tick")

    # Elbow travel from the boards' POSITION frames (board 2 axis 1): the state before step 0 and after the last.
    q_start, q_end = L.position_deg(elbow, t0 - 1), L.position_deg(elbow, t0 + steps - 1)
    travel = q_end - q_start
    print(f"      measured: joint {elbow} {q_start:.4f} -> {q_end:.4f} deg over the plan: {travel:.4f} deg "
          f"(planned {vel * steps * 0.01:.1f})")
    check(abs(travel - vel * steps * 0.01) <= 0.3, f"elbow travel {travel:.3f} deg within 0.3 deg of {vel * steps * 0.01:.1f}")
    others = max(abs(L.position_deg(j, t0 + steps - 1) - L.position_deg(j, t0 - 1)) for j in range(7) if j != elbow)
    check(others <= 0.3, f"the other arm joints moved at most {others:.3f} deg (bound 0.3)")
    tq = tel.get(t0 + steps, {}).get(f'q{elbow}_deg')
    if tq is not None:
        check(abs(tq - q_end) < 0.05, f"telemetry joint {elbow} after the plan {tq:.4f} deg matches the CAN log")

    # The ball: held until it goes flying, where the palm is; near the palm at the release step.
    flying = [b for b in L.ball if b[4] == 1]
    if not check(bool(flying), "BALL frames: the ball goes flying"):
        return
    t_free, bx, by, bz, _ = flying[0]
    held_before = all(b[4] == 0 for b in L.ball if b[0] < t_free)
    check(held_before, "BALL frames: held until then")
    ball = (bx, by, bz)
    palm_free = L.palm[t_free]
    palm_release = L.palm[t_release]
    d_release = dist(ball, palm_release)
    d_palm = dist(ball, palm_free)
    d_plan = dist(ball, SETUP_PALM)
    # The hand-open goes out before TICK(t_open): ticks t_open..t_free are the hand's opening time.
    open_time_ticks = t_free - t_open + 1
    print(f"      measured: ball free at the end of tick {t_free} (plan step {t_free - t0}): the hand opened for "
          f"{open_time_ticks} ticks ({open_time_ticks * 10} ms), {t_release - t_free} ticks before the release step's "
          f"commands; at ({bx:.4f}, {by:.4f}, {bz:.4f}) m")
    print(f"      measured: palm then ({palm_free[0]:.4f}, {palm_free[1]:.4f}, {palm_free[2]:.4f}), at the release step "
          f"({palm_release[0]:.4f}, {palm_release[1]:.4f}, {palm_release[2]:.4f}) m")
    print(f"      measured: ball-leave distance to the palm at the release step {d_release * 1000:.1f} mm, to the palm "
          f"then {d_palm * 1000:.1f} mm, to the plan's release point (SETUP, no px,py,pz) {d_plan * 1000:.1f} mm")
    check(36 <= open_time_ticks <= 38, f"ball free {open_time_ticks} ticks after the hand-open (ideal: 0.37 s)")
    check(d_palm <= 0.005, f"ball leaves from the palm ({d_palm * 1000:.1f} mm <= 5 mm)")
    # Palm speed ~0.045 m/s (10 deg/s, ~0.26 m lever) over the ~9 ticks the ball leaves early: ~4 mm; bound 15 mm.
    check(d_release <= 0.015, f"ball leaves near the release point ({d_release * 1000:.1f} mm <= 15 mm)")


# ---------------------------------------------------------------------------------------------------------------
def case_mute(d):
    """Board 3 (joints 4, 5) muted at 0.5 s of a velocity plan: board_silent within 3 ticks, zero velocity to
    every velocity joint after it."""
    board, silence = 3, 3
    L = canlog.Log(os.path.join(d, 'can.log'))
    rows = telemetry(os.path.join(d, 'rt.csv'))
    rt_out = open(os.path.join(d, 'rt.out')).read()
    check('FAULT board_silent' in rt_out, "lancio-rt logs 'FAULT board_silent'")
    faulted = [r for r in rows if r['fault'] != 0]
    if not check(bool(faulted), "telemetry: a fault is latched"):
        return
    f = faulted[0]
    check(f['fault'] == 5, f"telemetry: the fault is board_silent (code {f['fault']})")
    check(f['flags'] & 0x80 != 0, "telemetry: fault_latched flag in the fault tick")
    t_fault = f['tick']
    seen = sorted(t for t, boards in L.positions.items() if board in boards)
    t_last = max(t for t in seen if t < t_fault)
    # Frames answering TICK(t) are drained for controller tick t + 1 (the board manager stamps them t + 1): the
    # last fresh POSITION of the board was in tick t_last + 1; ticks t_last + 2 .. t_fault had none.
    stamp = t_last + 1
    latency = t_fault - stamp
    step_at_mute = next((r['plan_step'] for r in rows if r['tick'] == stamp), None)
    print(f"      measured: board {board}'s last POSITION answered TICK {t_last} (state of controller tick {stamp}, plan "
          f"step {step_at_mute}); fault board_silent latched in controller tick {t_fault}: {latency} ticks without a "
          f"POSITION frame from board {board}")
    check(step_at_mute is not None and step_at_mute >= 0, "the plan was executing when the board went silent")
    check(not [t for t in seen if t >= t_last + 1 and t < t_fault], "board 3 silent from then on")
    check(1 <= latency <= silence, f"board_silent within {silence} ticks of the mute (measured {latency})")
    other_boards = all(b in L.positions.get(t_last + 1, {}) for b in (1, 2, 4, 5, 6, 7, 8))
    check(other_boards, "the other boards kept streaming")
    # Every velocity joint (0..6): the plan's commands before, zero velocity in the fault tick and after.
    vm = {}
    for t, j, c, p in L.commands:
        if c == canlog.VELOCITY_MOVE and j < 7:
            vm.setdefault(j, []).append((t, canlog.vel_deg_s(p)))
    for j in range(7):
        before = [v for t, v in vm.get(j, []) if t < t_fault]
        after = [v for t, v in vm.get(j, []) if t >= t_fault]
        in_fault_tick = [v for t, v in vm.get(j, []) if t == t_fault]
        check(bool(before) and abs(before[-1]) > 0.1 and in_fault_tick == [0.0] and after and all(v == 0.0 for v in after)
              and vm[j][-1][1] == 0.0,
              f"joint {j}: last plan command {before[-1] if before else None:.2f} deg/s; VELOCITY_MOVE 0 in the fault "
              f"tick and in all {len(after)} after it; last VELOCITY_MOVE 0")
    ticks_after = sorted({t for j in vm for t, _ in vm[j] if t >= t_fault})
    print(f"      measured: zero-velocity VELOCITY_MOVEs in {len(ticks_after)} ticks from the fault tick {t_fault}")
    nonzero_after = [(t, j, v) for j in vm for t, v in vm[j] if t > t_fault and v != 0.0]
    check(not nonzero_after, "no non-zero VELOCITY_MOVE after the fault")
    # The arm stopped: joint positions at the end within a fraction of a degree of those at the fault.
    last = max(L.positions)
    moved = max(abs(L.position_deg(j, last) - L.position_deg(j, t_fault)) for j in (0, 1, 2, 3, 6))
    check(moved < 1.0, f"the joints of the streaming boards stopped: moved at most {moved:.3f} deg after the fault")


# ---------------------------------------------------------------------------------------------------------------
def case_ifdown(d):
    """The interface went down mid-plan for ~0.5 s: a fault latched while the plan ran, and lancio-rt's lockstep
    loop neither hung nor spun meanwhile: a TICK that cannot be sent costs one period, a TICK_DONE that does not
    come costs the lockstep timeout (1 s). The script checks the recovery (same process, reset, a new plan)."""
    lockstep_timeout_s, period_s = 1.0, 0.010
    rows = telemetry(os.path.join(d, 'rt.csv'))
    L = canlog.Log(os.path.join(d, 'can.log'))
    ev = dict((k, float(v)) for k, v in (line.split() for line in open(os.path.join(d, 'events'))))
    faulted = [r for r in rows if r['fault'] != 0]
    if not check(bool(faulted), "telemetry: a fault is latched"):
        return
    f = faulted[0]
    names = {8: 'interface_down', 5: 'board_silent', 13: 'lockstep_timeout', 6: 'can_error'}
    check(f['fault'] in (8, 5, 13), f"fault {names.get(f['fault'], f['fault'])} (interface_down, board_silent or "
          f"lockstep_timeout)")
    before = [r for r in rows if r['tick'] < f['tick']]
    check(bool(before) and before[-1]['plan_step'] > 0,
          f"the plan was executing (step {before[-1]['plan_step'] if before else None}) when the fault latched in tick "
          f"{f['tick']}")
    # The outage in the CAN log (lancio-rt logs the frames that went out): the longest pause between two TICK
    # frames that overlaps the ip link down..up window.
    pauses = [(L.tick_time[b] - L.tick_time[a], a, b) for a, b in zip(L.ticks, L.ticks[1:])
              if L.tick_time[a] < ev['up_done'] and L.tick_time[b] > ev['down_start']]
    if not check(bool(pauses), "CAN log: TICK frames around the outage"):
        return
    wall, a, b = max(pauses)
    ta, tb = L.tick_time[a], L.tick_time[b]
    n = b - a
    check(wall >= 0.3, f"CAN log: the outage is seen as a {wall:.3f} s pause between TICK {a} and TICK {b}")
    how = (f"TICK {a}'s TICK_DONE never came: the lockstep wait timed out" if n == 1 else
           f"{n - 1} TICKs could not be sent (interface down), one tick per period")
    print(f"      measured: ip link down..up took {ev['up_done'] - ev['down_start']:.2f} s (wall clock, from the spawn "
          f"of `ip link set down` to the return of `ip link set up`)")
    print(f"      measured: TICK {a} at {ta - ev['down_start']:+.3f} s, next TICK {b} at {tb - ev['up_done']:+.3f} s after "
          f"`ip link set up` returned: {wall:.3f} s, {n} tick(s): {how}; fault {names.get(f['fault'], f['fault'])} in "
          f"tick {f['tick']}")
    check(a < f['tick'] <= b + 1, "the fault latched at the outage")
    check(n <= wall / period_s + 5, f"no spinning: {n} ticks in {wall:.3f} s (at most one per {period_s * 1000:.0f} ms)")
    check(tb <= ev['up_done'] + lockstep_timeout_s + 0.5,
          f"no hang: ticking again {tb - ev['up_done']:.3f} s after the interface came back (<= the "
          f"{lockstep_timeout_s:.0f} s lockstep timeout + 0.5 s)")
    after = [r for r in rows if r['tick'] > b]
    check(bool(after) and after[-1]['fault'] == 0 and any(r['plan_step'] >= 0 for r in after),
          "telemetry after the outage: the fault cleared and a plan executed")


def main():
    case, d = sys.argv[1], sys.argv[2]
    {'throw': case_throw, 'mute': case_mute, 'ifdown': case_ifdown}[case](d)
    if FAILURES:
        print(f"{case}: {len(FAILURES)} check(s) failed")
        sys.exit(1)
    print(f"{case}: all checks passed")


if __name__ == '__main__':
    main()
