#!/bin/bash
# Fault case: lancio-sim killed (-9) mid-plan (as if the bus or every board went away at once). Must happen:
# lancio-rt latches lockstep_timeout (no TICK_DONE within its lockstep timeout) and stays up and answering. Then
# a fresh lancio-sim, `lancio reset`, a new plan runs to the end, every command from the reset on matching the
# boards' modes. Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
source "$(dirname "$0")/lib.sh"

start_sim
start_rt --socket "$SOCK" --plan "$DIR/long.plan" --log-can "$DIR/can.log"
wait_ready
wait_step 20 30
kill -9 "$SIM_PID"
wait "$SIM_PID" 2>/dev/null || true
SIM_PID=""
t0=$EPOCHREALTIME
expect_fault lockstep_timeout 30
measured "lancio status shows lockstep_timeout $(since "$t0") s after kill -9 (lockstep timeout 1 s)"
start_sim
wait_ticking
recover
stop_rt
stop_sim
expect_modes_after_reset
