#!/bin/bash
# HIL: a muted board. lancio-sim --mute-board 3@0.5 (joints 4 and 5) while lancio-rt
# runs a velocity plan (every arm joint moving; started by --plan once ready, so the mute falls mid-plan at a
# reproducible tick). check.py mute asserts: fault board_silent within 3 ticks of board 3's last POSITION frame
# (telemetry tick numbers vs the CAN log), and every velocity joint gets VELOCITY_MOVE 0 from the fault tick on
# (the last VELOCITY_MOVE of each joint is 0). Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/common.sh"

write_plan_csv "$DIR/mute.csv" 200 -5 5 5 10 5 5 5
"$CLI" plan import "$DIR/mute.csv" --out "$DIR/mute.plan" >/dev/null

start_sim --mute-board 3@0.5
# 150 ticks: ready ~10, plan from ~20, mute at 0.5 s (~tick 50), then ~100 ticks of the fault reaction.
start_rt --plan "$DIR/mute.plan" --max-ticks 150 --log-can "$DIR/can.log" --telemetry-csv "$DIR/rt.csv"
rc=0
wait "$RT_PID" || rc=$?
RT_PID=""
[[ $rc -eq 0 ]] || fail "lancio-rt exited $rc (expected 0 after --max-ticks, still alive with the fault latched)"
stop_sim
"$PY" -B "$HERE/check.py" mute "$DIR"
