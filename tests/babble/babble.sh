#!/bin/bash
# HIL: `lancio babble --trials 6 --steps 100` against lancio-rt + lancio-sim (lockstep,
# `ideal`) under one hil/with-vcan. check.py basic asserts: 6 trials in the dataset (kept + discarded = 6, indices
# 0..5 once each, n = 1,1,2,3,4,5 sinusoids), the palm at step 0 of every trial within a few mm of SETUP, the
# joints move, the commands are the plans' (bounded). Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
BABBLE_DIR=$(cd "$(dirname "$0")" && pwd)

start_stack --profile ideal
rc=0
t0=$EPOCHREALTIME
lancio --json babble --out "$DIR/b.lncd" --trials 6 --steps 100 >"$DIR/babble.json" 2>"$DIR/babble.err" || rc=$?
log "babble done in $(( (${EPOCHREALTIME/[.,]/} - ${t0/[.,]/}) / 1000 )) ms"
cat "$DIR/babble.err"
[[ $rc -eq 0 ]] || { cat "$DIR/babble.json"; fail "lancio babble exited $rc"; }
cat "$DIR/babble.json"
"$CLI" --json dataset info "$DIR/b.lncd" >"$DIR/info.json" || fail "lancio dataset info failed"
"$CLI" dataset export-csv "$DIR/b.lncd" --out "$DIR/b.csv" >/dev/null || fail "lancio dataset export-csv failed"
stop_stack
"$PY" -B "$BABBLE_DIR/check.py" basic "$DIR"
