#!/bin/bash
# Fault case: a board lost mid-plan. lancio-rt runs a 10 s plan (started by --plan once ready, so the fault falls
# mid-plan at a reproducible simulated time) while lancio-sim
#   mute:    --mute-board 3@1.0   board 3 (joints 4, 5) neither sends nor receives from 1.0 s on
#   bus_off: --bus-off-at 1.0     every board sends one last STATUS saying bus-off, then nothing
# Must happen: the fault (board_silent naming board 3 / bus_off) while the plan runs. Then the fault clears (a
# fresh lancio-sim), `lancio reset`, a new plan runs to the end, and from the reset on every command matches the
# boards' modes (lib.sh expect_modes_after_reset). Args: SIM RT CLI PYTHON mute|bus_off.
source "$(dirname "$0")/../rt_hil/common.sh"
source "$(dirname "$0")/lib.sh"
KIND=$5
case "$KIND" in
  mute) SIM_FAULT=(--mute-board 3@1.0) FAULT=board_silent REASON="board 3 (joints 4-5) sent no POSITION" ;;
  bus_off) SIM_FAULT=(--bus-off-at 1.0) FAULT=bus_off REASON="bus-off" ;;
  *) fail "kind must be mute or bus_off, not '$KIND'" ;;
esac
CASE=$KIND

start_sim "${SIM_FAULT[@]}"
start_rt --socket "$SOCK" --plan "$DIR/long.plan" --telemetry-csv "$DIR/rt.csv" --log-can "$DIR/can.log"
wait_ready --fault-ok
expect_fault "$FAULT" 60
[[ "$(json_get "$DIR/status.json" fault_reason)" == *"$REASON"* ]] || fail "the reason does not say '$REASON'"
restart_sim
recover
stop_rt
stop_sim
expect_modes_after_reset
# The tick it latched (lancio-rt's tick n is the simulator's n-th 10 ms step: 1.0 s is tick 100).
while IFS=, read -r tick _ _ _ fault _; do
  [[ $tick == tick ]] && continue
  if [[ $fault != 0 ]]; then
    measured "$FAULT latched in tick $tick, the fault injected at 1.0 s of simulated time (tick 100)"
    break
  fi
done <"$DIR/rt.csv"
