#!/bin/bash
# HIL: the CAN interface goes down mid-plan. lancio-rt runs a 10 s plan (started by
# --plan once ready); when `lancio status` shows it executing, `ip link set vcan0 down` for ~0.5 s, then up.
# Asserted: lancio-rt latches a fault (interface_down, board_silent or lockstep_timeout), stays alive, keeps
# ticking at its period while no TICK can be sent (the lockstep wait times out: no hang, no spinning; check.py
# ifdown measures it in the CAN log), and after `lancio reset` returns to holding, and a new plan run with
# `lancio run` completes. Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/common.sh"

write_plan_csv "$DIR/long.csv" 1000 0 0 0 3 0 0 0
write_plan_csv "$DIR/short.csv" 50 0 0 0 -5 0 0 0
"$CLI" plan import "$DIR/long.csv" --out "$DIR/long.plan" >/dev/null
"$CLI" plan import "$DIR/short.csv" --out "$DIR/short.plan" >/dev/null

start_stack --rt-arg=--plan --rt-arg="$DIR/long.plan" --rt-arg=--log-can --rt-arg="$DIR/can.log" \
  --rt-arg=--telemetry-csv --rt-arg="$DIR/rt.csv"
# status_is TEXT: `lancio status --json` contains TEXT.
status_is() {
  lancio --json status >"$DIR/status.json" || fail "lancio status failed"
  [[ "$(<"$DIR/status.json")" == *"$1"* ]]
}
deadline=$((SECONDS + 20))
until status_is '"state": "running"' && [[ $(json_get "$DIR/status.json" plan_step) -gt 10 ]]; do
  ((SECONDS < deadline)) || fail "the plan is not executing: $(<"$DIR/status.json")"
  snooze 0.1
done
log "plan executing at step $(json_get "$DIR/status.json" plan_step) (tick $(json_get "$DIR/status.json" tick))"

echo "down_start $EPOCHREALTIME" >"$DIR/events"
ip link set "$CAN" down
snooze 0.5
ip link set "$CAN" up
echo "up_done $EPOCHREALTIME" >>"$DIR/events"
log "$CAN was down for ~0.5 s, up again"

kill -0 "$RT_PID" 2>/dev/null || fail "lancio-rt died when $CAN went down"
kill -0 "$SIM_PID" 2>/dev/null || fail "lancio-sim died when $CAN went down"
status_is '"state": "fault"' || fail "no fault after the interface went down: $(<"$DIR/status.json")"
log "lancio-rt alive, state fault: $(json_get "$DIR/status.json" fault): $(json_get "$DIR/status.json" fault_reason)"

lancio --json reset >"$DIR/reset.json" || fail "lancio reset refused: $(<"$DIR/reset.json")"
deadline=$((SECONDS + 20))
until status_is '"state": "holding"' || status_is '"state": "ready"'; do
  ((SECONDS < deadline)) || fail "not holding after the reset: $(<"$DIR/status.json")"
  snooze 0.1
done
[[ "$(json_get "$DIR/status.json" fault_code)" == 0 ]] || fail "fault still latched after the reset"
log "after lancio reset: holding, no fault"

rc=0
lancio --json run "$DIR/short.plan" >"$DIR/run.json" || rc=$?
[[ $rc -eq 0 && "$(json_get "$DIR/run.json" outcome)" == done ]] || fail "the new plan did not complete: $(<"$DIR/run.json")"
log "the new plan ran to completion: outcome done, $(json_get "$DIR/run.json" ticks) ticks"

stop_stack
"$PY" -B "$HERE/check.py" ifdown "$DIR"
