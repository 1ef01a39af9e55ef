#!/bin/bash
# HIL: lancio-sim (lockstep) + lancio-rt --plan: discover 8 boards, configure, setup, run a plan with a
# hand-open, hold, exit 0; telemetry and the candump log are written. lancio-rt ends by itself
# (--exit-after-plan) and its exit status is the verdict, so this shell owns both processes (tests/rt_hil/common.sh
# start_sim / start_rt: lancio-rt starts once lancio-sim is on the bus). Args: SIM RT - - MAKE_PLAN TOOL (the four
# of common.sh; the lancio CLI and python are not used here).
MAKE_PLAN=$5 TOOL=$6
source "$(dirname "$0")/../rt_hil/common.sh"

"$MAKE_PLAN" "$DIR/p.plan" 150 120 10
start_sim
start_rt --plan "$DIR/p.plan" --exit-after-plan --telemetry "$DIR/t.bin" --log-can "$DIR/can.log"
rc=0
wait "$RT_PID" || rc=$?
RT_PID=""
stop_sim
cat "$DIR/rt.out"
[[ $rc -eq 0 ]] || fail "lancio-rt exited $rc"
content=$(<"$DIR/rt.out")
[[ "$content" == *"running -> holding"* ]] || fail "no 'running -> holding' in lancio-rt's output"
[[ "$content" == *"fault none"* ]] || fail "no 'fault none' in lancio-rt's stop line"
"$TOOL" "$DIR/t.bin" "$DIR/t.csv"
[[ $(wc -l <"$DIR/t.csv") -gt 150 ]] || fail "$(wc -l <"$DIR/t.csv") telemetry lines, expected more than 150"
grep -q "#" "$DIR/can.log" || fail "no frame in the candump log"
echo "rt_sim_e2e: ok"
