#!/bin/bash
# HIL: the throwing pipeline with the fixture's tiny NARX on lancio-sim (ideal): `lancio throw envelope` (a sweep of
# random primitives, no model), `lancio experiment throw` with the default primitive planner starting from the
# envelope, `lancio throw calibrate` (two short rounds with one throw family, long enough to measure the release
# delay and plan the base again over it; one round without), `lancio plan throw` with the calibrated models (which hold the envelope, the
# calibration and the measured delay) and `lancio throw targets` (held-out
# targets away from the practice ones). check.py throw_primitive asserts what each wrote. Runs inside
# hil/with-vcan. Args: CLI PYTHON MODEL.
set -euo pipefail
CLI=$1 PY=$2 MODEL=$3
CONFIG=$(dirname "$MODEL")/rt.toml
HERE=$(cd "$(dirname "$0")" && pwd)
DIR=$(mktemp -d "${TMPDIR:-/tmp}/experiment_throw_primitive.XXXXXX")
trap 'rc=$?; if [[ $rc -ne 0 ]]; then echo "throw_primitive: exit $rc; files kept in $DIR" >&2; elif [[ "${LANCIO_EXPERIMENT_KEEP:-0}" == 1 ]]; then echo "files kept in $DIR"; else rm -rf "$DIR"; fi' EXIT
run() { echo "+ lancio $*" >&2; "$CLI" --socket "$DIR/nobody.sock" "$@"; }
run --json throw envelope --out "$DIR/env" --throws 6 --seed 3 --config "$CONFIG" --quiet >"$DIR/envelope-summary.json"
# The target: the first landing of the sweep (inside the envelope, and the guess the planner starts from).
"$PY" - "$DIR" <<'PY'
import json, sys
d = sys.argv[1]
env = json.load(open(f"{d}/env/envelope.json"))
landed = [t for t in env['throws'] if t['landing'] is not None]
if not landed:
    sys.exit("throw_primitive: no throw of the sweep landed")
x, y, z = landed[0]['landing']
open(f"{d}/targets.csv", "w").write(f"name,x,y,z\nT1,{x},{y},{z}\n")
PY
run --json experiment throw --model "$MODEL" --envelope "$DIR/env/envelope.json" --targets "$DIR/targets.csv" \
  --config "$CONFIG" --out "$DIR/out" --quiet >"$DIR/summary.json"
# Two rounds of 10: the first measures the ideal hand's fixed release delay, which differs from the
# configuration's 25 ms spread, so the family's base is planned again over it for the second.
run --json throw calibrate --model "$MODEL" --envelope "$DIR/env/envelope.json" --out "$DIR/cal" \
  --out-model "$DIR/calibrated.lncm" --practice 10 --rounds 2 --min-distance 0 --margin 0 --config "$CONFIG" \
  --families 1 --quiet >"$DIR/calibrate-summary.json"
# The practice throws as a dataset, and a second calibration from the first's families (how a model refined on
# them is calibrated); a --families-from that is not a families file is refused before anything is written.
run --json dataset info "$DIR/cal/practice.lncd" >"$DIR/practice-info.json"
run --json throw calibrate --model "$MODEL" --envelope "$DIR/env/envelope.json" --out "$DIR/cal-again" \
  --out-model "$DIR/calibrated-again.lncm" --practice 3 --rounds 1 --min-distance 0 --margin 0 --config "$CONFIG" \
  --families-from "$DIR/cal/families.json" --quiet >"$DIR/calibrate-again-summary.json"
rc=0
run throw calibrate --model "$MODEL" --envelope "$DIR/env/envelope.json" --out "$DIR/cal-bad" \
  --out-model "$DIR/calibrated-bad.lncm" --practice 3 --rounds 1 --config "$CONFIG" \
  --families-from "$DIR/targets.csv" --quiet 2>"$DIR/cal-bad.err" || rc=$?
echo "$rc" >"$DIR/cal-bad.rc"
# Without families: one calibration for every throw, planned freely (the form before throw families). Its 3
# practice throws are too few to measure the release delay: the configuration's is kept.
run --json throw calibrate --model "$MODEL" --envelope "$DIR/env/envelope.json" --out "$DIR/cal-free" \
  --out-model "$DIR/calibrated-free.lncm" --practice 3 --rounds 1 --min-distance 0 --margin 0 --config "$CONFIG" \
  --family off --quiet >"$DIR/calibrate-free-summary.json"
run --json plan throw --model "$DIR/calibrated.lncm" --target "$(tail -n 1 "$DIR/targets.csv" | cut -d, -f2-)" \
  --config "$CONFIG" --force --out "$DIR/plan.lncp" >"$DIR/plan-summary.json" 2>"$DIR/plan.err"
run --json plan throw --model "$DIR/calibrated-free.lncm" --target "$(tail -n 1 "$DIR/targets.csv" | cut -d, -f2-)" \
  --config "$CONFIG" --force --out "$DIR/plan-free.lncp" >"$DIR/plan-free-summary.json" 2>"$DIR/plan-free.err"
# Held-out targets away from the calibration's practice targets, and a draw that cannot fit (refused, nothing
# written).
run --json throw targets --model "$DIR/calibrated.lncm" --practice "$DIR/cal" --count 3 --min-distance 0.01 \
  --margin 0 --config "$CONFIG" --seed 2 --out "$DIR/unseen.csv" >"$DIR/targets-summary.json"
rc=0
run throw targets --model "$DIR/calibrated.lncm" --practice "$DIR/cal" --count 1000 --min-distance 0.5 \
  --config "$CONFIG" --out "$DIR/crowded.csv" 2>"$DIR/crowded.err" || rc=$?
echo "$rc" >"$DIR/crowded.rc"
"$PY" -B "$HERE/check.py" throw_primitive "$DIR"
