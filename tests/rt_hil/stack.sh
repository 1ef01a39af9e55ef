#!/bin/bash
# `lancio stack`, the one launcher of lancio-sim + lancio-rt for scripts, and hil/demo/with-stack, its thin
# wrapper (the demo's babbling): the command runs against a lancio-rt that holds the setup posture, gets its
# exit status back, and a stack that cannot start is reported as such (exit 3), not as the command's failure.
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
echo "rt_hil_stack: ok"
