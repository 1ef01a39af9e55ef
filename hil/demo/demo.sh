#!/bin/bash
# The whole job on lancio-sim (`make demo`): babble -> split -> train NARX and LSTM -> held-out evaluation -> reach the
# thesis's ten targets at three horizons -> throw babbling, an NFIR model of the throw regime, the throwing envelope,
# practice throws and the landing calibration (out/demo/throw.lncm), throws at five floor targets ->
# out/demo/report.md and a one-screen summary. Every stage keeps its output in $OUT and is skipped when that output exists, so a
# second run reuses the dataset and the models (DEMO_FRESH=1 starts over).
#
# The bus parts (babbling, experiments) run inside hil/with-vcan; training runs on the host, with every core
# (a user-mode Linux guest has one CPU). Babbling runs on DEMO_STACKS stacks at once (`lancio babble --stacks`,
# a hil/with-vcan guest each; every trial from lancio-sim's start state, the same dataset for any number);
# DEMO_STACKS=0 babbles on one stack through hil/demo/with-stack as before (trials start where the last
# one's setup move settled).
#
# Configuration (environment): DEMO_TRIALS (default 350 babbling trials: the thesis's 500 would not fit the
# 15-minute budget on 2 cores), DEMO_AMPLITUDE (60 deg/s), DEMO_FREQ (0.1,1.5 Hz), DEMO_PROFILE (ideal), DEMO_OUT
# (out/demo), DEMO_THREADS (2), DEMO_THROW_TRIALS (300 throw babbling trials), DEMO_THROW_HIDDEN (32),
# DEMO_THROW_EPOCHS (40), DEMO_THROW_SAMPLES (20000: the NFIR's training samples per epoch at most),
# DEMO_PRACTICE (40 practice throws per calibration round, 4 rounds, 8 throw families), DEMO_STACKS (2 babbling stacks; 0: one,
# without the simulator reset).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
BUILD=${1:-$ROOT/build/default}
BUILD=$(cd "$BUILD" && pwd)
CLI=$BUILD/host/cli/lancio
OUT=${DEMO_OUT:-$ROOT/out/demo}
TRIALS=${DEMO_TRIALS:-350}
AMPLITUDE=${DEMO_AMPLITUDE:-60}
FREQ=${DEMO_FREQ:-0.1,1.5}
PROFILE=${DEMO_PROFILE:-ideal}
THREADS=${DEMO_THREADS:-2}
THROW_TRIALS=${DEMO_THROW_TRIALS:-300}
THROW_HIDDEN=${DEMO_THROW_HIDDEN:-32}
THROW_EPOCHS=${DEMO_THROW_EPOCHS:-40}
PRACTICE=${DEMO_PRACTICE:-40}
THROW_SAMPLES=${DEMO_THROW_SAMPLES:-20000}
STACKS=${DEMO_STACKS:-2}
WITH_VCAN=$ROOT/hil/with-vcan
export LANCIO_VCAN_TIMEOUT=${LANCIO_VCAN_TIMEOUT:-3600}  # with-vcan kills its command after 600 s by default
[[ "${DEMO_FRESH:-0}" == 1 ]] && rm -rf "$OUT"
mkdir -p "$OUT/logs"
T0=$SECONDS
declare -A STAGE_S
stage() { printf '\n== %s ==\n' "$*"; STAGE_T=$SECONDS; }
done_stage() { STAGE_S[$1]=$((SECONDS - STAGE_T)); }
# babble NAME ARGS...: `lancio babble ARGS` on $STACKS stacks of its own (a hil/with-vcan guest each), or on one
# through with-stack; lancio-sim's and lancio-rt's output in $OUT/logs/NAME.
babble() {
  local name=$1
  shift
  if [[ "$STACKS" -gt 0 ]]; then
    "$CLI" babble --stacks "$STACKS" --stack-wrapper "$WITH_VCAN" --profile "$PROFILE" --logs "$OUT/logs/$name" \
      --sim "$BUILD/hil/sim/lancio-sim" --rt "$BUILD/firmware/app/lancio-rt" "$@"
  else
    LANCIO_PROFILE=$PROFILE LANCIO_STACK_LOGS=$OUT/logs/$name "$WITH_VCAN" "$HERE/with-stack" "$BUILD" -- babble "$@"
  fi
}

stage "1/6 babbling: $TRIALS trials of 5 s, amplitude $AMPLITUDE deg/s, ${FREQ/,/-} Hz, lancio-rt on lancio-sim ($PROFILE), $STACKS stacks"
if [[ -f "$OUT/babble.done" ]]; then
  echo "reusing $OUT/babble.lncd"
else
  resume=()
  [[ -f "$OUT/babble.lncd" ]] && resume=(--resume)
  babble babble --out "$OUT/babble.lncd" --trials "$TRIALS" --max-amplitude-deg-s "$AMPLITUDE" \
    --freq-min "${FREQ%,*}" --freq-max "${FREQ#*,}" --seed 1 "${resume[@]}"
  touch "$OUT/babble.done"
fi
"$CLI" --json dataset info "$OUT/babble.lncd" >"$OUT/babble-info.json"
done_stage babble

stage "2/6 split 70:30 by trial and train NARX-32 (3 delays, with the command integral; LM open loop, then closed loop) and LSTM-41 (thesis defaults, with the command integral)"
[[ -f "$OUT/test.lncd" ]] || "$CLI" dataset split "$OUT/babble.lncd" --train "$OUT/train.lncd" --test "$OUT/test.lncd" \
  --ratio 0.7 --seed 1
if [[ ! -f "$OUT/narx.lncm" ]]; then
  # The command integral as for the LSTM below: held-out free run at 1 s 0.9 mm against 2.0 mm without it, open
  # loop reach 9 / 9 / 9 of 10 against 6 / 8 / 8 (docs/performance.md "NARX with the command integral").
  "$CLI" train narx --data "$OUT/train.lncd" --out "$OUT/narx-ol.lncm" --hidden 32 --ny 3 --nu 3 --command-integral \
    --epochs 30 --cl-epochs 0 --max-samples 30000 --threads "$THREADS" --seed 2
  "$CLI" train narx --data "$OUT/train.lncd" --init "$OUT/narx-ol.lncm" --out "$OUT/narx.lncm.tmp" --epochs 0 \
    --cl-epochs 10 --cl-horizon 50 --cl-stride 50 --threads "$THREADS" --seed 2
  mv "$OUT/narx.lncm.tmp" "$OUT/narx.lncm"
fi
if [[ ! -f "$OUT/lstm.lncm" ]]; then
  # The command integral (the commands summed since the plan start) tells the network where the arm is: held-out
  # free run at 1 s 1.3 mm against 8.6 mm without it (docs/performance.md "LSTM with the command integral").
  "$CLI" train lstm --data "$OUT/train.lncd" --out "$OUT/lstm.lncm.tmp" --threads "$THREADS" --max-epochs 60 \
    --command-integral --quiet
  mv "$OUT/lstm.lncm.tmp" "$OUT/lstm.lncm"
fi
done_stage train

stage "3/6 held-out free run of both models (the firmware kernel)"
"$CLI" --json eval --model "$OUT/narx.lncm" --data "$OUT/test.lncd" >"$OUT/eval-narx.json"
"$CLI" --json eval --model "$OUT/lstm.lncm" --data "$OUT/test.lncd" >"$OUT/eval-lstm.json"
done_stage eval

stage "4/6 reach: the thesis's ten targets x 50/100/200 steps x both models, run by lancio-rt on lancio-sim, corrected online (the headline) and open loop (as the thesis ran them)"
resume=()
[[ -f "$OUT/reach/results.json" ]] && resume=(--resume)
"$WITH_VCAN" "$CLI" --json experiment reach --model "$OUT/narx.lncm" --model "$OUT/lstm.lncm" --out "$OUT/reach" \
  --profile "$PROFILE" --compensation on "${resume[@]}" >"$OUT/reach-summary.json"
resume=()
[[ -f "$OUT/reach-open/results.json" ]] && resume=(--resume)
"$WITH_VCAN" "$CLI" --json experiment reach --model "$OUT/narx.lncm" --model "$OUT/lstm.lncm" --out "$OUT/reach-open" \
  --profile "$PROFILE" --compensation off "${resume[@]}" >"$OUT/reach-open-summary.json"
done_stage reach

stage "5/6 throw: throw babbling ($THROW_TRIALS trials), an NFIR model of the throw regime, the envelope, practice throws, then five floor targets 0.2-0.5 m ahead"
# The throw regime: fast bursts from run-up postures (lancio babble --regime throws), a NARX without output
# feedback on the command integral (NFIR-I: what the palm does at speed follows the commanded joint displacement),
# the envelope swept through it, throw families over the practice region (each a base throw the throws near it
# are planned from) with a landing calibration each, learned from practice throws at their own targets, stored
# in throw.lncm with the envelope. Each step is skipped when its output exists.
if [[ ! -f "$OUT/throws.done" ]]; then
  resume=()
  [[ -f "$OUT/throws.lncd" ]] && resume=(--resume)
  babble throws --regime throws --out "$OUT/throws.lncd" --trials "$THROW_TRIALS" --seed 3 "${resume[@]}"
  touch "$OUT/throws.done"
fi
"$CLI" --json dataset info "$OUT/throws.lncd" >"$OUT/throws-info.json"
[[ -f "$OUT/throws-test.lncd" ]] || "$CLI" dataset split "$OUT/throws.lncd" --train "$OUT/throws-train.lncd" \
  --test "$OUT/throws-test.lncd" --ratio 0.85 --seed 1
if [[ ! -f "$OUT/nfir.lncm" ]]; then
  "$CLI" train narx --data "$OUT/throws-train.lncd" --out "$OUT/nfir.lncm.tmp" --hidden "$THROW_HIDDEN" --ny 0 --nu 5 \
    --command-integral --epochs "$THROW_EPOCHS" --cl-epochs 0 --max-samples "$THROW_SAMPLES" --threads "$THREADS" --seed 2
  mv "$OUT/nfir.lncm.tmp" "$OUT/nfir.lncm"
fi
"$CLI" --json eval --model "$OUT/nfir.lncm" --data "$OUT/throws-test.lncd" >"$OUT/eval-nfir.json"
[[ -f "$OUT/envelope/envelope.json" && -f "$OUT/envelope.done" ]] || {
  "$WITH_VCAN" "$CLI" --json throw envelope --model "$OUT/nfir.lncm" --out "$OUT/envelope" --profile "$PROFILE" \
    --throws 36 $([[ -f "$OUT/envelope/envelope.json" ]] && echo --resume) >"$OUT/envelope-summary.json"
  touch "$OUT/envelope.done"
}
if [[ ! -f "$OUT/throw.lncm" ]]; then
  # A model whose envelope leaves no room for practice ahead of the palm cannot be calibrated: the demo then throws
  # with it uncalibrated (and says so) rather than stopping.
  if "$WITH_VCAN" "$CLI" --json throw calibrate --model "$OUT/nfir.lncm" --envelope "$OUT/envelope/envelope.json" \
    --out "$OUT/calibrate" --out-model "$OUT/throw.lncm.tmp" --practice "$PRACTICE" --rounds 4 --families 8 --ahead 0.15,0.55 \
    --profile "$PROFILE" --seed 5 $([[ -d "$OUT/calibrate" ]] && echo --resume) >"$OUT/calibrate-summary.json"; then
    mv "$OUT/throw.lncm.tmp" "$OUT/throw.lncm"
  else
    echo "demo: the calibration failed (above): throwing with nfir.lncm uncalibrated" >&2
    rm -f "$OUT/calibrate-summary.json"
  fi
fi
THROW_MODEL=$OUT/throw.lncm
[[ -f "$THROW_MODEL" ]] || THROW_MODEL=$OUT/nfir.lncm
resume=()
[[ -f "$OUT/throw/results.json" ]] && resume=(--resume)
"$WITH_VCAN" "$CLI" --json experiment throw --model "$THROW_MODEL" --envelope "$OUT/envelope/envelope.json" \
  --out "$OUT/throw" --profile "$PROFILE" --seed 11 "${resume[@]}" >"$OUT/throw-summary.json"
done_stage throw

stage "6/6 report"
python3 "$HERE/summary.py" "$OUT" "$TRIALS" "$AMPLITUDE" "$FREQ" "$PROFILE" "$((SECONDS - T0))" \
  "babble=${STAGE_S[babble]} train=${STAGE_S[train]} eval=${STAGE_S[eval]} reach=${STAGE_S[reach]} throw=${STAGE_S[throw]}"
