#!/bin/bash
# Fault case: a lossy or corrupting bus. lancio-sim --drop P (each robot frame, to and from the boards, lost with
# probability P) or --corrupt P (one bit of a frame the boards send flipped, probability P), for the whole run.
# Must happen: three plans of 1 s run to the end one after the other (with --drop 0.05 a board may be silent for
# the 3 ticks board_silent needs, during a plan or while holding: then that fault, `lancio reset`, and the next
# try; three of at most 12 run to the end). Prints
# what the simulator dropped or corrupted and what lancio-rt dropped, resent and counted.
# Args: SIM RT CLI PYTHON drop|corrupt P.
source "$(dirname "$0")/../rt_hil/common.sh"
source "$(dirname "$0")/lib.sh"
KIND=$5 P=$6
case "$KIND" in drop | corrupt) ;; *) fail "kind must be drop or corrupt, not '$KIND'" ;; esac
CASE=${KIND}_$P

write_plan_csv "$DIR/second.csv" 100 -5 5 5 10 5 5 5
"$CLI" plan import "$DIR/second.csv" --out "$DIR/second.plan" >/dev/null

# After a reset lancio-rt moves to its setup posture and holds. With 5 % of the frames lost a board can go silent
# again on the way there (board_silent, about once in 10 s): that fault too is reset, within the same 30 s.
reset_until_holding() {
  local deadline=$((SECONDS + 30))
  lancio --json reset >"$DIR/reset.json" || fail "lancio reset refused: $(<"$DIR/reset.json")"
  until status_has '"state": "holding"'; do
    ((SECONDS < deadline)) || fail "not holding within 30 s: $(<"$DIR/status.json")"
    if status_has '"state": "fault"'; then
      [[ $(json_get "$DIR/status.json" fault) == board_silent ]] ||
        fail "a fault other than board_silent after the reset: $(<"$DIR/status.json")"
      faults=$((faults + 1))
      log "board_silent again before holding: $(json_get "$DIR/status.json" fault_reason); reset"
      lancio --json reset >"$DIR/reset.json" || fail "lancio reset refused: $(<"$DIR/reset.json")"
    fi
    snooze 0.1
  done
}

start_stack --sim-arg="--$KIND" --sim-arg="$P" --rt-arg=--log-can --rt-arg="$DIR/can.log"
# Three plans to the end; with --drop 0.05 up to 12 tries (each fault, board_silent only, is reset).
done_plans=0 faults=0 k=0
tries=3
[[ $KIND == drop && $P != 0.01 ]] && tries=12
while ((done_plans < 3 && k < tries)); do
  k=$((k + 1))
  rc=0
  lancio --json run "$DIR/second.plan" >"$DIR/run$k.json" 2>&1 || rc=$?
  outcome=$(json_get "$DIR/run$k.json" outcome || echo "none")
  if [[ $rc -eq 0 && $outcome == done ]]; then
    done_plans=$((done_plans + 1))
    log "plan $k ran to the end: $(json_get "$DIR/run$k.json" ticks) ticks"
    continue
  fi
  # A fault during the plan (outcome fault), or latched while holding before it (the upload refused).
  fault=$(json_get "$DIR/run$k.json" fault || echo "?")
  [[ $tries -gt 3 && $fault == board_silent ]] || fail "plan $k: outcome $outcome, fault $fault: $(<"$DIR/run$k.json")"
  faults=$((faults + 1))
  log "plan $k ($outcome): fault board_silent (a board's POSITION frames lost 3 ticks in a row): $(json_get "$DIR/run$k.json" fault_reason)"
  reset_until_holding
done
((done_plans == 3)) || fail "only $done_plans plans ran to the end in $k tries"
measured "plans run to the end: $done_plans of $k, faults: $faults (board_silent, each reset)"
measured "lancio-rt counters: $(counters)"
stop_stack
summary=$(grep 'lancio-sim: mode=' "$DIR/sim.out" | tail -n 1)
measured "lancio-sim: ${summary#*frames_in=}"
[[ $KIND == corrupt ]] && expect_no_wrong_mode
exit 0
