#!/bin/bash
# Fault case: `lancio babble` killed with SIGKILL at random points, resumed each time (`--resume`), against
# lancio-rt + lancio-sim (lockstep, `ideal`) under one hil/with-vcan. The first session runs 20 trials x 100 steps
# uninterrupted (the reference, T s of wall time); the second is killed KILLS times, each at a random moment
# 0.05 s .. T/3 after it started (before the file exists, mid-trial, mid-write: wherever it falls), then resumed to
# the end. Passes when the killed session holds the same 20 trials as the reference: every index once, no
# unreadable or torn record, the same seed, outcome, step count and bit-identical commands per trial, and the
# measured joints within 0.5 deg (lancio-rt's setup settle tolerance: each trial starts wherever the setup move
# settled, so two uninterrupted sessions differ too, by about 0.09 deg / 0.25 mm) and the palm within 5 mm.
# LANCIO_FAULT_SEED=N replays a run's kill points (printed). Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
FAULTS_DIR=$(cd "$(dirname "$0")" && pwd)
TRIALS=20
KILLS=${LANCIO_FAULT_KILLS:-6}
SEED=${LANCIO_FAULT_SEED:-$((EPOCHSECONDS % 100000))}
RANDOM=$SEED
log "kill points seeded with LANCIO_FAULT_SEED=$SEED"
ARGS=(babble --trials $TRIALS --steps 100 --quiet)

start_stack --profile ideal

t0=${EPOCHREALTIME/[.,]/}
lancio "${ARGS[@]}" --out "$DIR/ref.lncd" >"$DIR/ref.out" 2>"$DIR/ref.err" || { cat "$DIR/ref.err"; fail "reference session failed"; }
window_ms=$(((${EPOCHREALTIME/[.,]/} - t0) / 3000))
log "reference: $(<"$DIR/ref.out"); kill points within ${window_ms} ms of each start"

for ((k = 1; k <= KILLS; k++)); do
  resume=()
  [[ -f "$DIR/k.lncd" ]] && resume=(--resume)
  after_ms=$((50 + (RANDOM * 32768 + RANDOM) % window_ms))
  "$CLI" --socket "$SOCK" "${ARGS[@]}" --out "$DIR/k.lncd" "${resume[@]}" >"$DIR/k$k.out" 2>"$DIR/k$k.err" &
  pid=$!
  snooze "$((after_ms / 1000)).$(printf '%03d' $((after_ms % 1000)))"
  if kill -KILL "$pid" 2>/dev/null; then
    wait "$pid" 2>/dev/null || true
    n=$("$CLI" --json dataset info "$DIR/k.lncd" 2>/dev/null | grep -c '"index"' || true)
    log "kill $k: SIGKILL ${after_ms} ms after start (${resume[*]:-new}): $n records in the file"
  else
    wait "$pid" || { cat "$DIR/k$k.err"; fail "session $k ended on its own with an error"; }
    log "kill $k: the session ended before its kill point (${after_ms} ms)"
    break
  fi
done
lancio "${ARGS[@]}" --out "$DIR/k.lncd" --resume >"$DIR/last.out" 2>"$DIR/last.err" || { cat "$DIR/last.err"; fail "the last --resume failed"; }
log "last --resume: $(<"$DIR/last.out")"

for s in ref k; do
  "$CLI" --json dataset info "$DIR/$s.lncd" >"$DIR/$s.info.json" || fail "dataset info $s.lncd failed"
  "$CLI" dataset export-csv "$DIR/$s.lncd" --out "$DIR/$s.csv" >/dev/null || fail "export-csv $s.lncd failed"
done
stop_stack
"$PY" -B "$FAULTS_DIR/dataset_tool.py" same "$DIR/ref" "$DIR/k" 0.5 0.005
