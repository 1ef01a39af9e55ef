#!/bin/bash
# Fault case: replies of the boards delayed, in lockstep (lancio-sim --delay-ticks N). lancio-rt polls the boards
# before its first TICK, so the delay must not hold those replies (it did with --delay-ms: discovery never
# finished). Checks:
#   - --delay-ms in lockstep is refused (exit 2), naming --delay-ticks
#   - --delay-ticks 5: discovery completes, the plan runs to the end; lancio-rt's measured joints at plan step s
#     are those of an undelayed run at step s - 5 (check_timing.py delay)
#   - --delay-ticks 150, beyond [setup] configure_timeout_s (1 s = 100 ticks): discovery completes, then the
#     supervisor faults `configuration` naming the first board whose POSITION frames did not come in time
# Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/../rt_hil/common.sh"
FAULTS_DIR=$(cd "$(dirname "$0")" && pwd)
N=5

rc=0
"$SIM" --can "$CAN" --mode lockstep --delay-ms 20 >"$DIR/refused.out" 2>&1 || rc=$?
[[ $rc -eq 2 && "$(<"$DIR/refused.out")" == *"--delay-ticks 2"* ]] || fail "--delay-ms in lockstep: exit $rc: $(<"$DIR/refused.out")"
log "--delay-ms 20 in lockstep: exit 2 ($(<"$DIR/refused.out"))"

write_plan_csv "$DIR/p.csv" 200 -5 5 5 10 5 5 5
"$CLI" plan import "$DIR/p.csv" --out "$DIR/p.plan" >/dev/null

# run_plan NAME [lancio-sim flags...]: lancio-sim + lancio-rt --plan --exit-after-plan, telemetry in NAME.csv.
run_plan() {
  local name=$1 rc=0
  shift
  start_sim "$@"
  start_rt --plan "$DIR/p.plan" --exit-after-plan --max-ticks 600 --telemetry-csv "$DIR/$name.csv"
  wait "$RT_PID" || rc=$?
  RT_PID=""
  cp "$DIR/rt.out" "$DIR/$name.rt.out"
  stop_sim
  cp "$DIR/sim.out" "$DIR/$name.sim.out"
  return $rc
}

run_plan plain || fail "the plan without delay failed"
run_plan late --delay-ticks $N || fail "the plan with --delay-ticks $N: lancio-rt exit $?"
[[ "$(<"$DIR/late.rt.out")" == *"board 8: type"* ]] || fail "discovery did not complete with --delay-ticks $N"
[[ "$(<"$DIR/late.sim.out")" == *"delayed="* ]] || fail "lancio-sim delayed nothing"
log "--delay-ticks $N: discovery and the plan completed ($(grep -o 'delayed=[0-9]*' "$DIR/late.sim.out"))"
"$PY" -B "$FAULTS_DIR/check_timing.py" delay "$DIR/plain.csv" "$DIR/late.csv" $N

start_sim --delay-ticks 150
start_rt --max-ticks 300
rc=0
wait "$RT_PID" || rc=$?
RT_PID=""
stop_sim
[[ "$(<"$DIR/rt.out")" == *"board 8: type"* ]] || fail "discovery did not complete with --delay-ticks 150"
[[ "$(<"$DIR/rt.out")" == *"FAULT configuration: board 1 sent no POSITION frame within 1.0 s"* ]] ||
  fail "--delay-ticks 150: no configuration fault: $(grep -E 'FAULT|ready' "$DIR/rt.out")"
log "--delay-ticks 150: $(grep -o 'FAULT configuration.*' "$DIR/rt.out")"
