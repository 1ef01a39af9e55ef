#!/bin/bash
# HIL: crash safety and --resume of `lancio babble` against lancio-rt + lancio-sim
# (lockstep, `ideal`) under one hil/with-vcan. A run of 8 trials x 100 steps is killed with SIGKILL once its third
# trial is written (mid-trial: lancio-rt is left running the orphaned plan); `lancio dataset info` reads the
# complete trials back. `--resume` is then interrupted with SIGINT after its first new trial (exit 130, the plan
# aborted), and a second `--resume` reaches 8 trials. check.py resume asserts the final dataset as check.py basic
# does (8 trials, indices 0..7 once each, palm at step 0 at SETUP, joints moving). Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
BABBLE_DIR=$(cd "$(dirname "$0")" && pwd)
TRIALS=8
ARGS=(babble --out "$DIR/b.lncd" --trials $TRIALS --steps 100)

start_stack --profile ideal

# 1. kill -9 mid-run.
# The CLI itself in the background (not the `lancio` function: $! would be a subshell's pid).
"$CLI" --socket "$SOCK" "${ARGS[@]}" >"$DIR/run1.out" 2>"$DIR/run1.err" &
pid=$!
# Killed as soon as the third trial is reported (a trial takes ~0.1 s in lockstep: any pause here lets the run
# write more of them), so the kill lands in trial 4 or 5.
wait_for_text "$DIR/run1.err" "babble: trial 3/$TRIALS" 60
kill -KILL "$pid"
wait "$pid" 2>/dev/null || true
log "killed babble (-9) after: $(grep -c '^babble: trial' "$DIR/run1.err") trials reported"
"$CLI" --json dataset info "$DIR/b.lncd" >"$DIR/info_killed.json" || fail "dataset info after kill -9 failed"

# 2. --resume, interrupted with SIGINT.
"$CLI" --socket "$SOCK" "${ARGS[@]}" --resume >"$DIR/run2.out" 2>"$DIR/run2.err" &
pid=$!
# Interrupted once it has written its first new trial, whichever that is (the kill above can land a trial late).
wait_for_text "$DIR/run2.err" "trials to run" 60
in_file=$(sed -n 's/^babble: [0-9]* of [0-9]* trials to run (\([0-9]*\) in the file).*/\1/p' "$DIR/run2.err")
[[ -n "$in_file" ]] || fail "run 2 did not say how many trials the file holds"
((in_file + 1 < TRIALS)) || fail "kill -9 landed too late: $in_file of $TRIALS trials already in the file"
wait_for_text "$DIR/run2.err" "babble: trial $((in_file + 1))/$TRIALS" 60
kill -INT "$pid"
rc=0
wait "$pid" || rc=$?
cat "$DIR/run2.err"
[[ $rc -eq 130 ]] || fail "babble --resume after SIGINT exited $rc, expected 130"
log "SIGINT: exit 130"

# 3. --resume to the end.
rc=0
lancio --json "${ARGS[@]}" --resume >"$DIR/run3.json" 2>"$DIR/run3.err" || rc=$?
cat "$DIR/run3.err" "$DIR/run3.json"
[[ $rc -eq 0 ]] || fail "babble --resume exited $rc"
"$CLI" --json dataset info "$DIR/b.lncd" >"$DIR/info.json" || fail "dataset info failed"
"$CLI" dataset export-csv "$DIR/b.lncd" --out "$DIR/b.csv" >/dev/null || fail "dataset export-csv failed"
stop_stack
"$PY" -B "$BABBLE_DIR/check.py" resume "$DIR" $TRIALS
