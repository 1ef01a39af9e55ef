#!/bin/bash
# Fault case: a damaged dataset record. `lancio babble` records 6 trials x 60 steps on lancio-sim (lockstep,
# `ideal`); one bit of trial 2's record is flipped (its payload), then every reader is run on the file:
#   dataset info        exit 1, naming the record (byte offset) and the counts; exit 0 with --allow-skipped
#   dataset split       the 5 readable trials, a WARNING
#   train narx / eval   a WARNING, trained / evaluated on the 5 readable trials
#   babble --resume     every recorded byte kept (the file only grows), trial 2 recorded again at the end
#   dataset repair      the damaged record moved aside byte for byte; then info is clean with all 6 trials
# and a file whose every record is damaged: eval and split are errors (exit 1), not "0.000 mm".
# Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
FAULTS_DIR=$(cd "$(dirname "$0")" && pwd)
TOOL=("$PY" -B "$FAULTS_DIR/dataset_tool.py")
ARGS=(babble --trials 6 --steps 60 --quiet)
F=$DIR/d.lncd

start_stack --profile ideal
lancio "${ARGS[@]}" --out "$F" >/dev/null 2>"$DIR/babble.err" || { cat "$DIR/babble.err"; fail "babble failed"; }
# (No process substitution: a user-mode Linux guest has no /dev/fd.)
"${TOOL[@]}" records "$F" >"$DIR/records.txt"
mapfile -t REC <"$DIR/records.txt"
[[ ${#REC[@]} -eq 6 ]] || fail "${#REC[@]} records after babbling 6 trials"
read -r start end <<<"${REC[2]}"
cp "$F" "$DIR/clean.lncd"
"${TOOL[@]}" flip "$F" $((start + 200)) 3
cp "$F" "$DIR/damaged.lncd"
log "flipped bit 3 of byte $((start + 200)) (trial record 2: bytes $start..$end)"

# info: exit 1, the counts and the place; --allow-skipped: exit 0.
rc=0
"$CLI" --json dataset info "$F" >"$DIR/info.json" 2>"$DIR/info.err" || rc=$?
cat "$DIR/info.err"
[[ $rc -eq 1 ]] || fail "dataset info exited $rc on a damaged record, expected 1"
[[ "$(<"$DIR/info.err")" == *"at byte $start,"* ]] || fail "dataset info does not name byte $start"
[[ "$(json_get "$DIR/info.json" skipped_records)" == 1 && "$(json_get "$DIR/info.json" records)" == 5 ]] ||
  fail "dataset info: skipped_records $(json_get "$DIR/info.json" skipped_records), records $(json_get "$DIR/info.json" records)"
"$CLI" dataset info --allow-skipped "$F" >"$DIR/info2.out" 2>/dev/null || fail "dataset info --allow-skipped exited non-zero"
log "info: exit 1 naming byte $start; --allow-skipped: exit 0 ($(grep '^records:' "$DIR/info2.out"))"

# split, train, eval: loud, on the 5 readable trials.
"$CLI" dataset split "$F" --train "$DIR/tr.lncd" --test "$DIR/te.lncd" --ratio 0.6 >"$DIR/split.out" 2>"$DIR/split.err" ||
  fail "dataset split failed: $(<"$DIR/split.err")"
[[ "$(<"$DIR/split.err")" == *WARNING* ]] || fail "dataset split did not warn of the skipped record"
[[ "$(<"$DIR/split.out")" == "split 5 kept trials"* ]] || fail "dataset split: $(<"$DIR/split.out")"
"$CLI" --json train narx --data "$F" --out "$DIR/m.lncm" --hidden 4 --epochs 3 --cl-epochs 0 --threads 1 \
  >"$DIR/train.json" 2>"$DIR/train.err" || fail "train narx failed: $(tail -3 "$DIR/train.err")"
[[ "$(<"$DIR/train.err")" == *"WARNING"*"1 unreadable record"* ]] || fail "train narx did not warn of the skipped record"
[[ "$(json_get "$DIR/train.json" trials)" == 5 ]] || fail "train narx used $(json_get "$DIR/train.json" trials) trials"
"$CLI" --json eval --model "$DIR/m.lncm" --data "$F" >"$DIR/eval.json" 2>"$DIR/eval.err" || fail "eval failed: $(<"$DIR/eval.err")"
[[ "$(<"$DIR/eval.err")" == *WARNING* ]] || fail "eval did not warn of the skipped record"
[[ "$(json_get "$DIR/eval.json" trials)" == 5 ]] || fail "eval used $(json_get "$DIR/eval.json" trials) trials"
log "split / train narx / eval: WARNING, 5 trials each"

# resume: nothing removed, trial 2 recorded again.
lancio babble --out "$F" --resume --quiet >"$DIR/resume.out" 2>"$DIR/resume.err" || fail "babble --resume failed: $(<"$DIR/resume.err")"
cmp -n "$(stat -c %s "$DIR/damaged.lncd")" "$F" "$DIR/damaged.lncd" || fail "babble --resume changed recorded bytes"
"$CLI" --json dataset info --allow-skipped "$F" >"$DIR/info3.json" 2>/dev/null || fail "info after resume"
[[ "$(json_get "$DIR/info3.json" records)" == 6 ]] || fail "after --resume: $(json_get "$DIR/info3.json" records) readable records"
log "babble --resume: the $(stat -c %s "$DIR/damaged.lncd") recorded bytes kept, 6 readable trials"

# repair: the damaged record aside, byte for byte.
"$CLI" dataset repair "$F" >"$DIR/repair.out" 2>/dev/null || fail "dataset repair failed"
[[ $(stat -c %s "$F.unreadable-at-$start") -eq $((end - start)) ]] &&
  cmp -n $((end - start)) -i 0:$start "$F.unreadable-at-$start" "$DIR/damaged.lncd" ||
  fail "the bytes moved aside are not the damaged record"
"$CLI" --json dataset info "$F" >"$DIR/info4.json" 2>"$DIR/info4.err" || fail "dataset info after repair exited non-zero"
[[ "$(json_get "$DIR/info4.json" records)" == 6 && "$(json_get "$DIR/info4.json" skipped_records)" == 0 ]] || fail "after repair"
log "repair: $(head -1 "$DIR/repair.out"); info clean, 6 trials"

# Every record damaged: nothing usable is an error.
cp "$DIR/clean.lncd" "$DIR/dead.lncd"
for r in "${REC[@]}"; do read -r s _ <<<"$r"; "${TOOL[@]}" flip "$DIR/dead.lncd" $((s + 100)) 0; done
rc=0
"$CLI" eval --model "$DIR/m.lncm" --data "$DIR/dead.lncd" >"$DIR/eval0.out" 2>"$DIR/eval0.err" || rc=$?
[[ $rc -eq 1 && "$(<"$DIR/eval0.err")" == *"no readable kept trial"* ]] || fail "eval on 0 usable trials exited $rc: $(<"$DIR/eval0.out")"
rc=0
"$CLI" dataset split "$DIR/dead.lncd" --train "$DIR/tr0.lncd" --test "$DIR/te0.lncd" >/dev/null 2>"$DIR/split0.err" || rc=$?
[[ $rc -eq 1 ]] || fail "split on 0 usable trials exited $rc"
log "0 usable trials: eval and split exit 1"
stop_stack
