#!/bin/bash
# HIL: an imported plan on lancio-sim (lockstep, `ideal`): 1 s of joint 3 (elbow) at
# 10 deg/s, the others 0, release at step 80. `lancio plan import` makes it, `lancio run --telemetry --json` runs
# it through lancio-rt's command server. check.py throw asserts: the elbow moved ~10 deg; the hand-open
# POSITION_MOVEs (joints 7..15) went out exactly 46 TICKs before step 80's commands; the ball went flying from
# the palm, near the palm's position at the release step. Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/common.sh"

write_plan_csv "$DIR/throw.csv" 100 0 0 0 10 0 0 0
"$CLI" plan import "$DIR/throw.csv" --out "$DIR/throw.plan" --release-step 80 --json >"$DIR/plan.json"

start_stack --sim-arg=--log --sim-arg="$DIR/sim.log" --rt-arg=--log-can --rt-arg="$DIR/can.log"
rc=0
lancio --json run "$DIR/throw.plan" --telemetry "$DIR/tel.csv" >"$DIR/run.json" || rc=$?
[[ $rc -eq 0 ]] || { cat "$DIR/run.json"; fail "lancio run exited $rc"; }
stop_stack
"$PY" -B "$HERE/check.py" throw "$DIR"
