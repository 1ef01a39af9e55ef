# Sourced by the fault cases (tests/faults/*.sh) after tests/rt_hil/common.sh, whose helpers they use (start_stack
# and stop_stack, or start_sim, start_rt and wait_ready for a case that kills and restarts a process; lancio,
# json_get, write_plan_csv, snooze, log, fail). What the cases add: the injection
# tool, waiting for states, restarting the simulator, and the recovery every case ends with (the fault cleared,
# `lancio reset`, a new plan runs to the end). Figures go to stdout as "measured: ..." lines (docs/reliability.md).
FAULTS=$(cd "$(dirname "$0")" && pwd)
TOOL=("$PY" -B "$FAULTS/fault_tool.py")

measured() { log "measured: $*"; }
# since T0: seconds (2 decimals) from the $EPOCHREALTIME value T0 to now.
since() {
  local now=${EPOCHREALTIME/[.,]/} start=${1/[.,]/}
  printf '%d.%02d' $(((now - start) / 1000000)) $((((now - start) / 10000) % 100))
}

# status: `lancio status --json` into $DIR/status.json; status_has TEXT: it contains TEXT.
status() { lancio --json status >"$DIR/status.json" || fail "lancio status failed: $(<"$DIR/status.json")"; }
status_has() {
  status
  [[ "$(<"$DIR/status.json")" == *"$1"* ]]
}
# state [FILE]: lancio-rt's state in a `lancio --json` answer (default the last status; the ball has a "state" too).
state() {
  local line
  while IFS= read -r line; do
    if [[ $line =~ \"state\":\ \"(boot|discovering|configuring|ready|running|holding|fault|stopped)\" ]]; then
      echo "${BASH_REMATCH[1]}"
      return 0
    fi
  done <"${1:-$DIR/status.json}"
  return 1
}

# wait_state STATE SECONDS: until lancio-rt reports STATE (ready|holding|running|fault...).
wait_state() {
  local deadline=$((SECONDS + $2))
  until status_has "\"state\": \"$1\""; do
    ((SECONDS < deadline)) || fail "not $1 within $2 s: $(<"$DIR/status.json")"
    snooze 0.1
  done
}
# wait_step STEP SECONDS: until the running plan is past STEP.
wait_step() {
  local deadline=$((SECONDS + $2))
  until status_has '"state": "running"' && (($(json_get "$DIR/status.json" plan_step) > $1)); do
    ((SECONDS < deadline)) || fail "the plan is not past step $1 within $2 s: $(<"$DIR/status.json")"
    snooze 0.05
  done
}
# expect_fault NAME SECONDS: lancio-rt latches fault NAME (and no other) within SECONDS.
expect_fault() {
  wait_state fault "$2"
  local got
  got=$(json_get "$DIR/status.json" fault)
  [[ "$got" == "$1" ]] || fail "fault $got, expected $1: $(json_get "$DIR/status.json" fault_reason)"
  log "fault $got: $(json_get "$DIR/status.json" fault_reason)"
}

# run_plan NAME: `lancio run DIR/NAME.plan --json` into DIR/NAME.run.json; fails unless it ran to the end.
run_plan() {
  local rc=0
  lancio --json run "$DIR/$1.plan" --telemetry "$DIR/$1.csv" >"$DIR/$1.run.json" 2>"$DIR/$1.run.err" || rc=$?
  [[ $rc -eq 0 && "$(json_get "$DIR/$1.run.json" outcome)" == done ]] ||
    fail "plan $1 did not run to the end (exit $rc): $(<"$DIR/$1.run.json") $(<"$DIR/$1.run.err")"
  log "plan $1 ran to the end: $(json_get "$DIR/$1.run.json" ticks) ticks"
}

# recover: the injected fault has cleared: `lancio reset`, holding again, and a new plan runs to the end.
recover() {
  lancio --json reset >"$DIR/reset.json" || fail "lancio reset refused: $(<"$DIR/reset.json")"
  local deadline=$((SECONDS + 30))
  until status_has '"state": "holding"' || status_has '"state": "ready"'; do
    ((SECONDS < deadline)) || fail "not holding after lancio reset: $(<"$DIR/status.json")"
    snooze 0.1
  done
  [[ "$(json_get "$DIR/status.json" fault_code)" == 0 ]] || fail "a fault is still latched after the reset"
  run_plan short
}

# wait_ticking: until lancio-rt's loop has run 5 more ticks (in lockstep: it gets TICK_DONEs again).
wait_ticking() {
  status
  local t0 deadline=$((SECONDS + 30))
  t0=$(json_get "$DIR/status.json" tick)
  until status && (($(json_get "$DIR/status.json" tick) > t0 + 5)); do
    ((SECONDS < deadline)) || fail "lancio-rt's loop is not ticking (tick $t0)"
    snooze 0.1
  done
}

# restart_sim [flags]: the simulator is killed (-9) and a fresh one started (its arm at the setup posture); returns
# once lancio-rt ticks with it.
restart_sim() {
  if [[ -n "$SIM_PID" ]]; then
    kill -9 "$SIM_PID" 2>/dev/null || true
    wait "$SIM_PID" 2>/dev/null || true
  fi
  SIM_PID=""
  [[ -f "$DIR/sim.out" ]] && mv "$DIR/sim.out" "$DIR/sim.before.out"
  start_sim "$@"
  wait_ticking
}

# sim_ignored REASON: how many frames the (stopped) simulator ignored for REASON (0 if none), from its summary.
sim_ignored() {
  local line
  line=$(grep 'lancio-sim: mode=' "$DIR/sim.out" | tail -n 1) || fail "no summary line in $DIR/sim.out"
  if [[ "$line" =~ [{,]$1=([0-9]+) ]]; then echo "${BASH_REMATCH[1]}"; else echo 0; fi
}
# expect_no_wrong_mode: the simulator (stopped) counted no command that did not match its boards' modes.
expect_no_wrong_mode() {
  local n
  n=$(sim_ignored wrong_mode)
  measured "lancio-sim wrong_mode frames: $n"
  [[ $n -eq 0 ]] || fail "lancio-sim ignored $n frames as wrong_mode (commands that do not match the boards' modes)"
}
# expect_modes_after_reset: a simulator restarted while lancio-rt was faulted also counts the fault reaction's
# zero-velocity commands that reached it before its boards' STATUS told lancio-rt their mode (the restart is
# invisible until then). What must hold is that from the reset on every command matches the boards' modes: checked
# on lancio-rt's CAN log (lancio-rt must run with --log-can DIR/can.log, and be stopped); the simulator's count
# is printed.
expect_modes_after_reset() {
  measured "lancio-sim (the restarted one) wrong_mode frames, the reset and before: $(sim_ignored wrong_mode)"
  "$PY" -B "$FAULTS/check.py" modes_after_reset "$DIR/can.log" || fail "commands after the reset that do not match the boards' modes"
}

# counters: `lancio status --json`'s counters, one line.
counters() {
  status
  local k line=""
  for k in implausible_joint implausible_palm unconfirmed_status foreign_frames resent_commands clients_dropped \
    clients_evicted clients_refused; do
    line+="$k=$(json_get "$DIR/status.json" "$k") "
  done
  echo "${line% }"
}

# The plans of the cases: a long one for a fault to fall into (10 s of the elbow at 3 deg/s) and a short one
# for the recovery (0.5 s of the elbow at -5 deg/s).
write_plan_csv "$DIR/long.csv" 1000 0 0 0 3 0 0 0
write_plan_csv "$DIR/short.csv" 50 0 0 0 -5 0 0 0
"$CLI" plan import "$DIR/long.csv" --out "$DIR/long.plan" >/dev/null
"$CLI" plan import "$DIR/short.csv" --out "$DIR/short.plan" >/dev/null
