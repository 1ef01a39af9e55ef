#!/bin/bash
# Fault case: a second bus master. lancio-rt runs (lockstep, so it sends TICKs all the time) with a 10 s plan.
#   1. A second lancio-rt started on the same bus must refuse to start, naming what it heard (the first one's
#      TICK), before it sends anything; the first one is not disturbed.
#   2. Mid-plan, a command from another master (fault_tool.py sends GET_CONTROL_MODE to board 3 from address 0):
#      the first one latches foreign_master naming the frame.
# Then `lancio reset`, a new plan runs to the end, no wrong_mode frame. Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
source "$(dirname "$0")/lib.sh"

start_stack --rt-arg=--plan --rt-arg="$DIR/long.plan"
rc=0
# (Bounded: were it to start, it would exit once ready, with 0.)
timeout 60 "${NICE[@]}" "$RT" --can "$CAN" --mode lockstep --no-realtime --socket "$DIR/second.sock" --exit-when-ready \
  >"$DIR/second.out" 2>&1 || rc=$?
second=$(<"$DIR/second.out")
log "second lancio-rt: exit $rc: ${second//$'\n'/ | }"
[[ $rc -eq 1 ]] || fail "the second lancio-rt exited $rc, expected 1"
[[ "$second" =~ "another bus master is driving this bus: received "[^\;]*"(0x"[0-9a-f]{3}")" ]] ||
  fail "the second lancio-rt did not name a frame of the other master"
[[ "$second" != *"board 1: type"* ]] || fail "the second lancio-rt discovered the boards"
measured "second lancio-rt refused: ${second##*discovery failed on $CAN: }"
status
[[ "$(state)" == running ]] || fail "the first lancio-rt is not running its plan any more: $(<"$DIR/status.json")"

wait_step 20 30
"${TOOL[@]}" send "$CAN" "003#07" || fail "could not send the foreign frame"
expect_fault foreign_master 10
reason=$(json_get "$DIR/status.json" fault_reason)
[[ "$reason" == *"command 7 to board 3 (0x003)"* ]] || fail "the reason does not name the frame: $reason"
measured "foreign_master: $reason"
recover
stop_stack
expect_no_wrong_mode
