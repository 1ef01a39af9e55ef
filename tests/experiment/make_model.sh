#!/bin/bash
# Fixture of the experiment HIL tests (no bus needed): a tiny NARX model from a short synthetic babble.
# lancio-sim-babble simulates the arm directly (no CAN, seconds), `lancio train narx` fits 8 hidden units open loop
# only, on one thread (the result depends on the thread count). The model is poor, and that is fine: the HIL tests
# check the experiment's machinery (plans run, TRUTH / BALL read back, timing), not the model's accuracy.
# Also writes rt.toml: lancio-rt's model-deviation fault at 0.5 m instead of 0.05 m, so such a model's plans run to
# their end. Args: BABBLE_TOOL CLI OUT_DIR.
set -euo pipefail
BABBLE=$1 CLI=$2 OUT=$3
mkdir -p "$OUT"
rm -f "$OUT/babble.lncd" "$OUT/narx.lncm"
"$BABBLE" --out "$OUT/babble.lncd" --trials 20 --steps 300 --seed 1 >"$OUT/babble.out" 2>&1 || { cat "$OUT/babble.out"; exit 1; }
"$CLI" train narx --data "$OUT/babble.lncd" --out "$OUT/narx.lncm" --hidden 8 --epochs 20 --cl-epochs 0 --seed 1 --threads 1 \
  >"$OUT/train.out" 2>&1 || { cat "$OUT/train.out"; exit 1; }
printf '# lancio experiment HIL tests: a tiny model deviates more than a real one\n[safety]\nmodel_deviation_m = 0.5\n' \
  >"$OUT/rt.toml"
tail -n 3 "$OUT/train.out"
