#!/bin/bash
# Fault case: lancio-rt killed (-9) mid-plan. Its plan moves the elbow (joint 3) at 20 deg/s; once it executes,
# kill -9. In lockstep nothing advances without TICKs, so fault_tool.py then drives lancio-sim alone (TICK by TICK,
# as if time went on) and reads the elbow's velocity from the boards' VELOCITY frames.
# Must happen: the boards' velocity timeout (100 ms, sent by lancio-rt at configuration) stops the joint: its
# velocity under 10 % of 20 deg/s within 100 ms + one tick (11 ticks). Then a new lancio-rt starts (no foreign
# master: the old one is gone), configures the boards and runs a new plan to the end. Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
source "$(dirname "$0")/lib.sh"

write_plan_csv "$DIR/fast.csv" 200 0 0 0 20 0 0 0
"$CLI" plan import "$DIR/fast.csv" --out "$DIR/fast.plan" >/dev/null
start_sim
start_rt --socket "$SOCK" --plan "$DIR/fast.plan"
wait_ready
wait_step 30 30
kill -9 "$RT_PID"
wait "$RT_PID" 2>/dev/null || true
RT_PID=""
log "lancio-rt killed (-9) at plan step $(json_get "$DIR/status.json" plan_step)"
"${TOOL[@]}" ticks "$CAN" 1000000 20 3 >"$DIR/ticks.jsonl" || fail "fault_tool.py ticks failed"
"$PY" -B "$FAULTS/check.py" kill_rt "$DIR/ticks.jsonl" 20.0 11 || fail "the joint did not stop in time"

mv "$DIR/rt.out" "$DIR/rt.killed.out"  # the killed one's output apart from the new one's
start_rt --socket "$SOCK"
wait_ready
run_plan short
stop_rt
stop_sim
