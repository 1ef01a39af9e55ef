#!/bin/bash
# HIL: `lancio experiment reach` with the fixture's tiny NARX, targets SETUP and 02 of Table 4.1,
# horizon 50, profile ideal; the experiment starts lancio-sim and lancio-rt itself on $LANCIO_CAN (it finds them
# beside the `lancio` binary of the build tree). check.py reach asserts on results.json, report.md, the plots, and
# re-reads each run's CAN log itself. Runs inside hil/with-vcan. Args: CLI PYTHON MODEL.
set -euo pipefail
CLI=$1 PY=$2 MODEL=$3
CONFIG=$(dirname "$MODEL")/rt.toml  # the fixture's: lancio-rt's model-deviation fault at 0.25 m
HERE=$(cd "$(dirname "$0")" && pwd)
DIR=$(mktemp -d "${TMPDIR:-/tmp}/experiment_reach.XXXXXX")
trap 'rc=$?; if [[ $rc -ne 0 ]]; then echo "experiment_reach: exit $rc; files kept in $DIR" >&2; tail -n 20 "$DIR/out/logs/rt.out" "$DIR/out/logs/sim.out" >&2 2>/dev/null || true; elif [[ "${LANCIO_EXPERIMENT_KEEP:-0}" == 1 ]]; then echo "files kept in $DIR"; else rm -rf "$DIR"; fi' EXIT
printf 'name,x,y,z\nSETUP,0.1141,0.5582,0.2639\n02,0.1172,0.5698,0.2724\n' >"$DIR/targets.csv"
rc=0
# --socket: a path where no lancio-rt answers, so the experiment starts its own stack (never a real robot's).
"$CLI" --socket "$DIR/nobody.sock" --json experiment reach --model "$MODEL" --targets "$DIR/targets.csv" \
  --horizons 50 --profile ideal --config "$CONFIG" --out "$DIR/out" >"$DIR/summary.json" 2>"$DIR/err" || rc=$?
cat "$DIR/err"
[[ $rc -eq 0 ]] || { cat "$DIR/summary.json"; echo "experiment_reach: lancio experiment reach exited $rc" >&2; exit 1; }
"$PY" -B "$HERE/check.py" reach "$DIR"
