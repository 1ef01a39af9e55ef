#!/bin/bash
# Fault case: a flood of idle connections during a plan. lancio-rt's command server listens on its UNIX socket
# and on TCP (with a key); fault_tool.py opens 40 idle connections to each and keeps them open (re-opening those
# the server closes), and a 10 s plan is uploaded and started through them. Must happen: `lancio abort` from
# another client gets in and stops the plan (answered accepted, state holding, the plan's step count short of its
# end), `lancio status` works too. Then the flood ends, `lancio reset` and a new plan runs to the end. Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
source "$(dirname "$0")/lib.sh"

KEY=$DIR/rt.key
(
  umask 077
  printf '%s' 6c616e63696f2d72742d68696c2d746573742d6b65792d303132333435363738 >"$KEY"
)
PORT=$((20000 + RANDOM % 20000))
start_stack --rt-arg=--listen --rt-arg="tcp:127.0.0.1:$PORT" --rt-arg=--key --rt-arg="$KEY" \
  --rt-arg=--telemetry-csv --rt-arg="$DIR/rt.csv"
# The flood first (lockstep runs a 10 s plan in a few seconds of wall time), then the plan, under the flood.
"${TOOL[@]}" flood --unix "$SOCK" --tcp "127.0.0.1:$PORT" --count 40 >"$DIR/flood.out" 2>&1 &
FLOOD_PID=$!
trap 'rc=$?; set +e; kill "$FLOOD_PID" 2>/dev/null; (exit $rc); on_exit' EXIT
wait_for_text "$DIR/flood.out" "open" 30
log "$(head -n 1 "$DIR/flood.out")"
lancio --json upload "$DIR/long.plan" >"$DIR/upload.json" 2>&1 || fail "upload during the flood: $(<"$DIR/upload.json")"
lancio --json start >"$DIR/start.json" 2>&1 || fail "start during the flood: $(<"$DIR/start.json")"
wait_step 20 30

t0=$EPOCHREALTIME
status
t_status=$(since "$t0")
step=$(json_get "$DIR/status.json" plan_step)
[[ "$(state)" == running ]] || fail "not running before the abort: $(<"$DIR/status.json")"
t0=$EPOCHREALTIME
rc=0
lancio --json abort >"$DIR/abort.json" 2>&1 || rc=$?
t_abort=$(since "$t0")
[[ $rc -eq 0 ]] || fail "lancio abort failed (exit $rc) during the flood: $(<"$DIR/abort.json")"
[[ "$(json_get "$DIR/abort.json" code)" == accepted && "$(state "$DIR/abort.json")" == holding ]] ||
  fail "the abort was not accepted, or did not leave lancio-rt holding: $(<"$DIR/abort.json")"
abort_tick=$(json_get "$DIR/abort.json" tick)
measured "during the flood: lancio status answered in $t_status s (plan step $step), lancio abort in $t_abort s"
snooze 0.5
status
[[ "$(state)" == holding ]] || fail "the plan did not stay stopped: $(<"$DIR/status.json")"
kill "$FLOOD_PID" 2>/dev/null
wait "$FLOOD_PID" 2>/dev/null
log "$(tail -n 1 "$DIR/flood.out")"
measured "command server: $(counters | grep -o 'clients_dropped.*')"
recover
stop_stack

# The telemetry: the last plan step sent, the tick the loop stopped the plan, against the abort's answer.
last_step=-1 stop_tick=""
while IFS=, read -r tick _ state _ _ plan_step _; do
  [[ $tick == tick ]] && continue
  ((plan_step >= 0)) && last_step=$plan_step last_tick=$tick
  if ((last_step >= 0 && state == 5)); then
    stop_tick=$tick
    break
  fi
done <"$DIR/rt.csv"
[[ -n "$stop_tick" ]] || fail "no tick in the telemetry where the plan stopped (holding)"
measured "plan stopped at step $last_step of 1000 (last command tick $last_tick), holding from tick $stop_tick; the abort's answer reports tick $abort_tick"
((last_step < 999)) || fail "the plan ran to its end"
((stop_tick <= abort_tick)) || fail "the abort was answered (tick $abort_tick) before the plan stopped (tick $stop_tick)"
