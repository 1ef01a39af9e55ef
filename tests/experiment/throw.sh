#!/bin/bash
# HIL: `lancio experiment throw` with the fixture's tiny NARX, one floor target, 100 steps,
# profile ideal, the experiment's own lancio-sim + lancio-rt. check.py throw asserts: a landing point read from BALL
# frames, the hand-open lead measured from the CAN log is 46 ticks, the ideal hand's delay, and re-reads the CAN log
# itself. Runs inside hil/with-vcan. Args: CLI PYTHON MODEL.
set -euo pipefail
CLI=$1 PY=$2 MODEL=$3
CONFIG=$(dirname "$MODEL")/rt.toml  # the fixture's: lancio-rt's model-deviation fault at 0.25 m
HERE=$(cd "$(dirname "$0")" && pwd)
DIR=$(mktemp -d "${TMPDIR:-/tmp}/experiment_throw.XXXXXX")
trap 'rc=$?; if [[ $rc -ne 0 ]]; then echo "experiment_throw: exit $rc; files kept in $DIR" >&2; tail -n 20 "$DIR/out/logs/rt.out" "$DIR/out/logs/sim.out" >&2 2>/dev/null || true; elif [[ "${LANCIO_EXPERIMENT_KEEP:-0}" == 1 ]]; then echo "files kept in $DIR"; else rm -rf "$DIR"; fi' EXIT
# T3 of the default floor targets: 0.5 m forward of the setup palm, on the floor (Y = 0).
printf 'name,x,y,z\nT3,0.1141,0.0,0.7639\n' >"$DIR/targets.csv"
rc=0
"$CLI" --socket "$DIR/nobody.sock" --json experiment throw --model "$MODEL" --targets "$DIR/targets.csv" \
  --steps 100 --max-command-deg-s 30 --profile ideal --config "$CONFIG" --out "$DIR/out" >"$DIR/summary.json" 2>"$DIR/err" || rc=$?
cat "$DIR/err"
[[ $rc -eq 0 ]] || { cat "$DIR/summary.json"; echo "experiment_throw: lancio experiment throw exited $rc" >&2; exit 1; }
"$PY" -B "$HERE/check.py" throw "$DIR"
