#!/usr/bin/env python3
"""Assertions of the fault cases on what fault_tool.py measured. Prints the figures; exits 1 when one fails.

  check.py kill_rt TICKS.jsonl SPEED_DEG_S MAX_TICKS
      After lancio-rt was killed: the joint, commanded at SPEED_DEG_S, below 10 % of it within MAX_TICKS ticks
      of simulated time, and stays there.
  check.py modes_after_reset CAN.log
      From the last configuration lancio-rt sent (the reset's: every joint to position mode) on, every motion
      command it sent matches the mode its own SET_CONTROL_MODEs left the axis in (as lancio-sim would count
      them: VELOCITY_MOVE outside velocity mode, POSITION_MOVE outside position mode, SET_DESIRED_TORQUE outside
      torque mode are wrong_mode). Valid on a bus that loses nothing.
"""
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'rt_hil'))
import canlog  # noqa: E402


def kill_rt(path, speed, max_ticks):
    rows = [json.loads(line) for line in open(path)]
    v = [r['velocity_deg_s'] for r in rows]
    if not rows or any(x is None for x in v):
        print(f"FAIL  no VELOCITY frame of the joint in every tick ({len(rows)} ticks)")
        return 1
    # The first tick from which the joint stays slow (a reversal of the plan passes through zero on its way).
    slow = [k for k in range(1, len(v) + 1) if all(abs(x) < 0.1 * speed for x in v[k - 1:])]
    print("      measured: velocity (deg/s) in the ticks after kill -9: " + ", ".join(f"{x:.1f}" for x in v))
    first = slow[0] if slow else None
    print(f"      measured: below {0.1 * speed:.1f} deg/s for good from tick {first} after the kill "
          f"({first * 10 if first else None} ms of simulated time); moving at {max(abs(x) for x in v[:3]):.1f} deg/s "
          f"before the watchdog")
    ok = first is not None and first <= max_ticks and all(abs(x) < 0.1 * speed for x in v[first - 1:])
    # Still moving right after the kill: the boards, not luck, stopped it (over 3 ticks: the plan goes back and forth,
    # and a kill during a reversal sees the velocity pass through zero first).
    ok = ok and max(abs(x) for x in v[:3]) > 0.5 * speed
    print(("ok    " if ok else "FAIL  ") + f"stopped within {max_ticks} ticks and stayed stopped")
    return 0 if ok else 1


SET_MIN_POSITION, SET_DESIRED_TORQUE = 64, 44
NEEDS = {canlog.VELOCITY_MOVE: 2, canlog.POSITION_MOVE: 1, SET_DESIRED_TORQUE: 3}  # command -> mode byte


def modes_after_reset(path):
    cmds = canlog.Log(path).commands
    starts = [i for i, c in enumerate(cmds) if c[2] == SET_MIN_POSITION]
    if not starts:
        print("FAIL  no configuration in the CAN log")
        return 1
    mode, wrong, motions = {j: 1 for j in range(16)}, [], 0
    for tick, joint, cmd, payload in cmds[starts[-1]:]:
        if cmd == canlog.SET_CONTROL_MODE and payload:
            mode[joint] = 1 if payload[0] == 9 else payload[0]  # forceIdle ends in idle, never used by lancio-rt
        elif cmd in NEEDS:
            motions += 1
            if mode[joint] != NEEDS[cmd]:
                wrong.append((tick, joint, cmd, mode[joint]))
    print(f"      measured: after the reset's configuration (tick {cmds[starts[-1]][0]}): {motions} motion commands, "
          f"{len(wrong)} not matching their axis's mode")
    for w in wrong[:5]:
        print(f"      tick {w[0]}: joint {w[1]} command {w[2]} in mode {w[3]}")
    ok = not wrong and motions > 0
    print(("ok    " if ok else "FAIL  ") + "every command after the reset matches its axis's mode")
    return 0 if ok else 1


def main():
    if sys.argv[1] == 'kill_rt':
        return kill_rt(sys.argv[2], float(sys.argv[3]), int(sys.argv[4]))
    if sys.argv[1] == 'modes_after_reset':
        return modes_after_reset(sys.argv[2])
    print(__doc__)
    return 2


if __name__ == '__main__':
    sys.exit(main())
