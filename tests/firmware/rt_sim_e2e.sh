#!/bin/sh
# HIL: lancio-sim (lockstep) + lancio-rt --plan: discover 8 boards, configure, setup, run a plan with a
# hand-open, hold, exit 0; telemetry and the candump log are written. Args: SIM RT MAKE_PLAN TELEMETRY_TOOL
set -eu
SIM=$1 RT=$2 MAKE_PLAN=$3 TOOL=$4
DIR=$(mktemp -d)
trap 'kill $SIM_PID 2>/dev/null || true; rm -rf "$DIR"' EXIT
"$MAKE_PLAN" "$DIR/p.plan" 150 120 10
"$SIM" --can "${LANCIO_CAN:-vcan0}" --mode lockstep --quiet &
SIM_PID=$!
sleep 0.5
"$RT" --can "${LANCIO_CAN:-vcan0}" --mode lockstep --no-realtime --plan "$DIR/p.plan" --exit-after-plan \
  --telemetry "$DIR/t.bin" --log-can "$DIR/can.log" 2>&1 | tee "$DIR/rt.log"
grep -q "running -> holding" "$DIR/rt.log"
grep -q "fault none" "$DIR/rt.log"
"$TOOL" "$DIR/t.bin" "$DIR/t.csv"
test "$(wc -l < "$DIR/t.csv")" -gt 150
grep -q "#" "$DIR/can.log"
echo "rt_sim_e2e: ok"
