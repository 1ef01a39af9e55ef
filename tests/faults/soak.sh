#!/bin/bash
# Soak (not in CI): back-to-back plans on a lossy bus for a given time, lockstep, through hil/with-vcan:
#   LANCIO_VCAN_TIMEOUT=0 hil/with-vcan bash tests/faults/soak.sh SIM RT CLI PYTHON SECONDS [DROP]
# (SIM RT CLI: the lancio-sim, lancio-rt and lancio binaries; DROP default 0.01.) Each plan is 1 s of all seven arm
# joints moving, run with `lancio run --telemetry`; a fault is reset and counted. At the end one line each:
# plans run / ran to the end / faults (by reason), telemetry records received and lost, lancio-rt's memory (VmRSS)
# at the start and at the end, and the counters. Exit 0 when every plan ran to the end or ended in a fault that
# a reset cleared, no telemetry was lost and lancio-rt is still alive.
source "$(dirname "$0")/../rt_hil/common.sh"
source "$(dirname "$0")/lib.sh"
DURATION=${5:?seconds} DROP=${6:-0.01}
CASE=soak

rss_kb() {
  local k v _
  while read -r k v _; do
    if [[ $k == VmRSS: ]]; then
      echo "$v"
      return 0
    fi
  done <"/proc/$RT_PID/status"
  echo "?"
}
write_plan_csv "$DIR/soak.csv" 100 -5 5 5 10 5 5 5
"$CLI" plan import "$DIR/soak.csv" --out "$DIR/soak.plan" >/dev/null
start_stack --sim-arg=--drop --sim-arg="$DROP"
snooze 1
rss0=$(rss_kb)
log "soak: ${DURATION} s of 1 s plans with --drop $DROP; lancio-rt VmRSS $rss0 kB"
declare -A reasons=()
plans=0 ran=0 faults=0 records=0 lost=0
end=$((SECONDS + DURATION))
while ((SECONDS < end)); do
  kill -0 "$RT_PID" 2>/dev/null || fail "lancio-rt died after $plans plans"
  rc=0
  lancio --json run "$DIR/soak.plan" --telemetry "$DIR/tel.csv" >"$DIR/run.json" 2>"$DIR/run.err" || rc=$?
  ((plans += 1))
  outcome=$(json_get "$DIR/run.json" outcome || echo none)
  if [[ $outcome == done ]]; then
    ((ran += 1))
  else
    ((faults += 1))
    why="$outcome $(json_get "$DIR/run.json" fault || echo '?')"
    reasons[$why]=$((${reasons[$why]:-0} + 1))
    log "plan $plans: $why: $(json_get "$DIR/run.json" fault_reason || cat "$DIR/run.err")"
    lancio --json reset >"$DIR/reset.json" || fail "lancio reset refused: $(<"$DIR/reset.json")"
    wait_state holding 30
  fi
  n=$(json_get "$DIR/run.json" records || echo 0) d=$(json_get "$DIR/run.json" dropped || echo 0)
  records=$((records + n)) lost=$((lost + d))
  ((plans % 50 == 0)) && log "soak: $plans plans, $ran to the end, $faults faults, VmRSS $(rss_kb) kB"
done
rss1=$(rss_kb)
status
drops=$(json_get "$DIR/status.json" telemetry_drops)
by=""
for r in "${!reasons[@]}"; do by+="$r: ${reasons[$r]}; "; done
measured "soak ${DURATION} s, --drop $DROP: $plans plans, $ran ran to the end, $faults faults (${by%; })"
measured "telemetry: $records records received by lancio run, $lost lost on the stream, $drops dropped by lancio-rt's ring"
measured "lancio-rt VmRSS: $rss0 kB at the start, $rss1 kB at the end"
measured "counters: $(counters)"
stop_stack
((lost == 0 && drops == 0)) || fail "telemetry lost"
exit 0
