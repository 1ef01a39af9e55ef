#!/bin/bash
# `lancio stack`, the one launcher of lancio-sim + lancio-rt for scripts, and hil/demo/with-stack, its thin
# wrapper (the demo's babbling): the command runs against a lancio-rt that holds the setup posture, gets its
# exit status back, and a stack that cannot start is reported as such (exit 3), not as the command's failure.
# Then what the HIL cases use: --sim-arg / --rt-arg, LANCIO_SIM_PID / LANCIO_RT_PID, a lancio-rt that is up while
# running the plan it was started with, --check-stop, and `lancio status --wait-ready`.
source "$(dirname "$0")/common.sh"
# The controller's state in a `lancio --json status` answer.
state_of() { "$PY" -c 'import json, sys; print(json.load(open(sys.argv[1]))["status"]["state"])' "$1"; }
ROOT=$(cd "$HERE/../.." && pwd)
BUILD=$(cd "$(dirname "$CLI")/../.." && pwd)

# 1. The command sees a ready lancio-rt through LANCIO_SOCKET; the logs are where --logs says.
rc=0
"$CLI" stack --sim "$SIM" --rt "$RT" --can "$CAN" --logs "$DIR/logs" -- "$CLI" --json status >"$DIR/status.json" || rc=$?
[[ $rc -eq 0 ]] || fail "lancio stack -- lancio status exited $rc"
state=$(state_of "$DIR/status.json") || fail "no state in $DIR/status.json"
[[ "$state" == ready || "$state" == holding ]] || fail "lancio-rt was '$state' when the command ran"
content=$(<"$DIR/logs/rt.out")
[[ "$content" == *"configuring -> ready"* ]] || fail "no 'configuring -> ready' in $DIR/logs/rt.out"
log "status through lancio stack: $state"

# 2. The command's own exit status comes back as it is.
rc=0
"$CLI" stack --sim "$SIM" --rt "$RT" --can "$CAN" --logs "$DIR/seven" --quiet -- bash -c 'exit 7' || rc=$?
[[ $rc -eq 7 ]] || fail "lancio stack -- bash -c 'exit 7' exited $rc"
log "the command's status passed through"

# 3. No stack (lancio-rt exits at once): exit 3, the command never runs.
rc=0
"$CLI" stack --sim "$SIM" --rt /bin/false --can "$CAN" --logs "$DIR/bad" -- touch "$DIR/ran" 2>"$DIR/bad.err" || rc=$?
[[ $rc -eq 3 ]] || fail "a stack whose lancio-rt exits: lancio stack exited $rc, not 3 ($(<"$DIR/bad.err"))"
[[ ! -e "$DIR/ran" ]] || fail "the command ran without a stack"
log "no stack: exit 3"

# 4. hil/demo/with-stack BUILD -- ARGS: the demo's command line, lancio ARGS against the stack.
rc=0
LANCIO_STACK_LOGS=$DIR/wrapper "$ROOT/hil/demo/with-stack" "$BUILD" -- --json status >"$DIR/wrapper.json" || rc=$?
[[ $rc -eq 0 ]] || fail "hil/demo/with-stack BUILD -- --json status exited $rc"
state=$(state_of "$DIR/wrapper.json") || fail "no state in $DIR/wrapper.json"
[[ "$state" == ready || "$state" == holding ]] || fail "with-stack: lancio-rt was '$state'"
log "with-stack: $state"
# 5. Pass-through arguments reach both programs; the command gets both process ids; a lancio-rt running the plan
#    --rt-arg=--plan gave it is up (10 s of simulated plan: still running when the command asks).
write_plan_csv "$DIR/long.csv" 1000 0 0 0 3 0 0 0
"$CLI" plan import "$DIR/long.csv" --out "$DIR/long.plan" >/dev/null
rc=0
"$CLI" stack --sim "$SIM" --rt "$RT" --can "$CAN" --logs "$DIR/pass" --quiet \
  --sim-arg=--log --sim-arg="$DIR/pass-sim.log" --rt-arg=--plan --rt-arg="$DIR/long.plan" -- \
  bash -c '"$1" --json status >"$2" && echo "$(</proc/$LANCIO_SIM_PID/comm) $(</proc/$LANCIO_RT_PID/comm)" >"$3"' \
  _ "$CLI" "$DIR/pass.json" "$DIR/pass.comm" || rc=$?
[[ $rc -eq 0 ]] || fail "lancio stack --sim-arg --rt-arg exited $rc"
state=$(state_of "$DIR/pass.json")
[[ "$state" == running ]] || fail "lancio-rt started with --rt-arg=--plan was '$state' when the command ran, not running"
[[ -s "$DIR/pass-sim.log" ]] || fail "--sim-arg=--log: lancio-sim wrote no $DIR/pass-sim.log"
[[ "$(<"$DIR/pass.comm")" == "lancio-sim lancio-rt" ]] || fail "LANCIO_SIM_PID LANCIO_RT_PID are '$(<"$DIR/pass.comm")'"
log "--sim-arg, --rt-arg=--plan (up while running), LANCIO_SIM_PID, LANCIO_RT_PID"

# 6. --check-stop: a lancio-rt that does not exit 0 when stopped (here killed by the command) fails the stack;
#    without it the command's status stands, as before.
rc=0
"$CLI" stack --sim "$SIM" --rt "$RT" --can "$CAN" --logs "$DIR/killed" --quiet --check-stop -- \
  bash -c 'kill -9 $LANCIO_RT_PID' 2>"$DIR/killed.err" || rc=$?
[[ $rc -eq 1 ]] || fail "--check-stop with lancio-rt killed: exit $rc, not 1 ($(<"$DIR/killed.err"))"
[[ "$(<"$DIR/killed.err")" == *"--check-stop: lancio-rt killed by signal 9"* ]] || fail "--check-stop: $(<"$DIR/killed.err")"
rc=0
"$CLI" stack --sim "$SIM" --rt "$RT" --can "$CAN" --logs "$DIR/killed2" --quiet -- bash -c 'kill -9 $LANCIO_RT_PID' || rc=$?
[[ $rc -eq 0 ]] || fail "without --check-stop the command's status 0 stands: exit $rc"
log "--check-stop: exit 1 when lancio-rt did not stop cleanly"

# 7. lancio status --wait-ready: what a case that starts lancio-rt itself waits with.
rc=0
"$CLI" --socket "$DIR/nobody.sock" status --wait-ready 0.5 2>"$DIR/wait.err" || rc=$?
[[ $rc -eq 3 ]] || fail "status --wait-ready with nobody there: exit $rc, not 3"
[[ "$(<"$DIR/wait.err")" == *"gave up waiting until lancio-rt at $DIR/nobody.sock is up after 0.5 s"* ]] ||
  fail "status --wait-ready: $(<"$DIR/wait.err")"
start_sim
start_rt --socket "$SOCK"
wait_ready
[[ "$(state_of "$DIR/ready.json")" == ready || "$(state_of "$DIR/ready.json")" == holding ]] ||
  fail "wait_ready returned with lancio-rt '$(state_of "$DIR/ready.json")'"
stop_rt
stop_sim
log "status --wait-ready: exit 3 after the wait with nobody there; returns once lancio-rt is up"
echo "rt_hil_stack: ok"
