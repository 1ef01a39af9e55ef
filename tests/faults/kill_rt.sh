#!/bin/bash
# Fault case: lancio-rt killed (-9) mid-plan. Its plan moves the elbow (joint 3) at 20 deg/s; once it executes,
# kill -9. In lockstep nothing advances without TICKs, so fault_tool.py then drives lancio-sim alone (TICK by TICK,
# as if time went on) and reads the elbow's velocity from the boards' VELOCITY frames.
# Must happen: the boards' velocity timeout (100 ms, sent by lancio-rt at configuration) stops the joint: its
# velocity under 10 % of 20 deg/s within 100 ms + one tick (11 ticks). Then a new lancio-rt starts (no foreign
# master: the old one is gone), configures the boards and runs a new plan to the end. Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
source "$(dirname "$0")/lib.sh"

# The elbow back and forth at 20 deg/s, 1 s each way, for 10 s (the longest plan): in lockstep lancio-rt runs a
# plan as fast as lancio-sim answers, and on a loaded machine a 2 s plan ran from below step 30 to its end between
# two status polls; this one is still moving when the kill comes, and stays within 20 deg of the setup posture.
{
  echo "step,c0,c1,c2,c3,c4,c5,c6"
  for ((k = 0; k < 1000; k++)); do echo "$k,0,0,0,$(((k / 100) % 2 == 0 ? 20 : -20)),0,0,0"; done
} >"$DIR/fast.csv"
"$CLI" plan import "$DIR/fast.csv" --out "$DIR/fast.plan" >/dev/null
start_sim
start_rt --socket "$SOCK" --plan "$DIR/fast.plan"
wait_ready
wait_step 30 30
kill -9 "$RT_PID"
wait "$RT_PID" 2>/dev/null || true
RT_PID=""
log "lancio-rt killed (-9) at plan step $(json_get "$DIR/status.json" plan_step) (of 1000; the status before the kill)"
"${TOOL[@]}" ticks "$CAN" 1000000 20 3 >"$DIR/ticks.jsonl" || fail "fault_tool.py ticks failed"
"$PY" -B "$FAULTS/check.py" kill_rt "$DIR/ticks.jsonl" 20.0 11 || fail "the joint did not stop in time"

mv "$DIR/rt.out" "$DIR/rt.killed.out"  # the killed one's output apart from the new one's
start_rt --socket "$SOCK"
wait_ready
run_plan short
stop_rt
stop_sim
