# Sourced by the rt_hil cases (tests/rt_hil/*.sh), the babble and fault cases. Args of every case: SIM RT CLI PYTHON.
# Runs inside ONE hil/with-vcan call (the processes that share the bus must): lancio-sim and lancio-rt in
# lockstep on $LANCIO_CAN, lancio-rt's command server on a UNIX socket in a temp dir, the `lancio` CLI against it.
# Two ways to start them:
#   start_stack [lancio stack flags]   through `lancio stack`, the one launcher (lancio::launch): what a case uses
#                                      when it only talks to the stack, signals its processes at most, and stops it
#                                      at the end (stop_stack);
#   start_sim / start_rt [flags]       as children of this shell, for a case that must own them: it waits for
#                                      lancio-rt's own exit status (--plan --exit-after-plan, --max-ticks), or kills
#                                      and restarts one of them mid-case. wait_ready then waits as the launcher does
#                                      (`lancio status --wait-ready`).
# In a user-mode Linux guest every process start costs ~0.3-0.5 s: the other waits here use shell builtins only.
# LANCIO_RT_HIL_KEEP=1 keeps the temp dir (it is also kept, and named, when a case fails).
set -euo pipefail

SIM=$1 RT=$2 CLI=$3 PY=$4
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
CAN=${LANCIO_CAN:-vcan0}
CASE=$(basename "$0" .sh)
DIR=$(mktemp -d "${TMPDIR:-/tmp}/rt_hil_${CASE}.XXXXXX")
SOCK=$DIR/rt.sock
SIM_PID="" RT_PID="" STACK_PID=""

T_START=$EPOCHREALTIME
# snooze SECONDS: sleep without starting a process (a read that times out on a FIFO nobody writes to).
mkfifo "$DIR/.snooze"
exec {SNOOZE_FD}<>"$DIR/.snooze"
snooze() { read -r -t "$1" -u "$SNOOZE_FD" _ || true; }

log() { printf '%s: [%5.1f s] %s\n' "$CASE" "$(elapsed)" "$*"; }
elapsed() {
  local now=${EPOCHREALTIME/[.,]/} start=${T_START/[.,]/}
  printf '%d.%d' $(((now - start) / 1000000)) $((((now - start) / 100000) % 10))
}
fail() {
  printf '%s: FAIL: %s\n' "$CASE" "$*" >&2
  exit 1
}

on_exit() {
  local rc=$?
  if [[ -n "$STACK_PID" ]]; then  # lancio stack stops its children (lancio-rt first)
    tell_stack_to_stop
    wait "$STACK_PID" 2>/dev/null || true
  else
    [[ -n "$RT_PID" ]] && kill "$RT_PID" 2>/dev/null && wait "$RT_PID" 2>/dev/null
    [[ -n "$SIM_PID" ]] && kill "$SIM_PID" 2>/dev/null && wait "$SIM_PID" 2>/dev/null
  fi
  if [[ $rc -ne 0 ]]; then
    for f in "$DIR"/stack.err "$DIR"/rt.out "$DIR"/sim.out; do
      [[ -f "$f" ]] && { echo "--- $f (last lines)"; tail -n 15 "$f"; } >&2
    done
    echo "$CASE: exit $rc; files kept in $DIR" >&2
  elif [[ "${LANCIO_RT_HIL_KEEP:-0}" == 1 ]]; then
    echo "$CASE: files kept in $DIR"
  else
    rm -rf "$DIR"
  fi
  return $rc
}
trap on_exit EXIT

# Lockstep runs as fast as the CPU allows, and the user-mode Linux guest has one CPU: the simulator and
# lancio-rt run niced so that the test's own processes (the CLI, the checks) start without waiting for them.
# Lockstep results do not depend on speed.
NICE=(nice -n 10)

# start_stack [lancio stack flags...]: lancio-sim and lancio-rt through `lancio stack`, the one launcher: it starts
# both in lockstep on $CAN (niced; output in $DIR/sim.out and $DIR/rt.out, lancio-rt's socket $DIR/rt.sock) and
# waits until lancio-rt is up. It runs in the background, its command a placeholder that reports the stack and
# waits for stop_stack, so that the rest of the case runs in this shell (two FIFOs: the placeholder's stdin and
# stdout). Returns once lancio-rt is up, with SOCK, SIM_PID and RT_PID set (the stack's children: a case may signal
# them, the stack stops them). Pass-through flags: --sim-arg=FLAG / --rt-arg=FLAG, one argument each.
start_stack() {
  mkfifo "$DIR/.stack_in" "$DIR/.stack_out"
  "$CLI" stack --sim "$SIM" --rt "$RT" --can "$CAN" --logs "$DIR" --check-stop "$@" -- \
    bash -c 'echo "$LANCIO_SIM_PID $LANCIO_RT_PID $LANCIO_SOCKET"; read -r _' \
    <"$DIR/.stack_in" >"$DIR/.stack_out" 2>"$DIR/stack.err" &
  STACK_PID=$!
  exec {STACK_IN}>"$DIR/.stack_in" {STACK_OUT}<"$DIR/.stack_out"
  read -r -t 180 -u "$STACK_OUT" SIM_PID RT_PID SOCK || {
    SIM_PID="" RT_PID=""
    fail "lancio stack did not start the stack: $(<"$DIR/stack.err")"
  }
  log "lancio stack: lancio-sim (pid $SIM_PID) and lancio-rt (pid $RT_PID) up on $CAN"
}

# tell_stack_to_stop: the line the placeholder waits for (SIGPIPE ignored meanwhile: a stack that already ended has
# no reader on the FIFO, and that must not end this shell).
tell_stack_to_stop() {
  trap '' PIPE
  { echo stop >&"$STACK_IN"; } 2>/dev/null || true
  trap - PIPE
}

# stop_stack: lancio stack stops lancio-rt, then lancio-sim; fails unless it exits 0, which with --check-stop means
# that both exited 0 when stopped (lancio-rt's safe stop).
stop_stack() {
  local rc=0
  tell_stack_to_stop
  wait "$STACK_PID" || rc=$?
  exec {STACK_IN}>&- {STACK_OUT}<&-
  STACK_PID="" SIM_PID="" RT_PID=""
  [[ $rc -eq 0 ]] || fail "lancio stack exited $rc: $(<"$DIR/stack.err")"
}

# start_sim [lancio-sim flags...]: lockstep simulator on $CAN, output in $DIR/sim.out; returns once it is on the
# bus, i.e. once it printed the line the launcher waits for too ("lockstep on IF", lancio::launch::on_bus_line:
# after it lancio-rt's discovery finds the boards).
start_sim() {
  "${NICE[@]}" "$SIM" --can "$CAN" --mode lockstep "$@" >"$DIR/sim.out" 2>&1 &
  SIM_PID=$!
  wait_for_text "$DIR/sim.out" "lockstep on $CAN" 20
  log "lancio-sim on $CAN"
}

# start_rt [lancio-rt flags...]: lockstep controller on $CAN, output in $DIR/rt.out.
start_rt() {
  "${NICE[@]}" "$RT" --can "$CAN" --mode lockstep --no-realtime "$@" >"$DIR/rt.out" 2>&1 &
  RT_PID=$!
}

# wait_for_text FILE TEXT SECONDS: until FILE contains TEXT (builtins only); fails if lancio-rt died.
wait_for_text() {
  local file=$1 text=$2 deadline=$((SECONDS + $3)) content
  while ((SECONDS < deadline)); do
    content=""
    [[ -f "$file" ]] && content=$(<"$file")
    [[ "$content" == *"$text"* ]] && return 0
    [[ -n "$RT_PID" ]] && ! kill -0 "$RT_PID" 2>/dev/null && fail "lancio-rt exited while waiting for '$text'"
    [[ -n "$SIM_PID" ]] && ! kill -0 "$SIM_PID" 2>/dev/null && fail "lancio-sim exited while waiting for '$text'"
    snooze 0.05
  done
  fail "no '$text' in $file within $3 s"
}

# wait_ready [--fault-ok]: the lancio-rt of start_rt --socket "$SOCK" is up (ready, holding, or running its
# --plan), as the launcher sees it: `lancio status --wait-ready`, the same readiness `lancio stack` waits for.
# With --fault-ok a lancio-rt that is up but already faulted also counts (exit 1 of status --wait-ready): a case
# that injects a fault early in a --plan run may find the plan over before the first poll; the case then checks
# the fault itself.
wait_ready() {
  local rc=0
  "$CLI" --socket "$SOCK" --json status --wait-ready 60 >"$DIR/ready.json" 2>"$DIR/ready.err" || rc=$?
  if [[ $rc -eq 1 && "${1:-}" == --fault-ok ]]; then
    log "lancio-rt up, already faulted: $(<"$DIR/ready.err")"
    return 0
  fi
  [[ $rc -eq 0 ]] || fail "lancio-rt not up: $(<"$DIR/ready.err")"
  log "lancio-rt ready"
}

# lancio [args...]: the CLI against lancio-rt's UNIX socket.
lancio() { "$CLI" --socket "$SOCK" "$@"; }

# json_get FILE KEY: the first scalar value of "KEY": in a pretty-printed JSON file (builtins only).
json_get() {
  local line
  while IFS= read -r line; do
    if [[ "$line" =~ ^[[:space:]]*\"$2\":[[:space:]]*(.*[^,])[,]?$ ]]; then
      local v=${BASH_REMATCH[1]}
      v=${v%,}
      v=${v#\"}
      printf '%s\n' "${v%\"}"
      return 0
    fi
  done <"$1"
  return 1
}

# write_plan_csv FILE STEPS C0..C6 [PY_AT_STEP PY_VALUE]: STEPS rows of constant commands (deg/s); with the last
# two arguments the CSV has px,py,pz columns (SETUP palm, except py = PY_VALUE at step PY_AT_STEP).
write_plan_csv() {
  local file=$1 steps=$2 c="$3,$4,$5,$6,$7,$8,$9" at=${10:--1} py=${11:-} k
  {
    if [[ $at -ge 0 ]]; then
      echo "step,c0,c1,c2,c3,c4,c5,c6,px,py,pz"
      for ((k = 0; k < steps; k++)); do
        if ((k == at)); then echo "$k,$c,0.1141,$py,0.2639"; else echo "$k,$c,0.1141,0.5582,0.2639"; fi
      done
    else
      echo "step,c0,c1,c2,c3,c4,c5,c6"
      for ((k = 0; k < steps; k++)); do echo "$k,$c"; done
    fi
  } >"$file"
}

# stop_rt: SIGTERM lancio-rt (safe stop) and check it exits 0.
stop_rt() {
  local rc=0
  kill -TERM "$RT_PID" 2>/dev/null || fail "lancio-rt is not running at the end"
  wait "$RT_PID" || rc=$?
  RT_PID=""
  [[ $rc -eq 0 ]] || fail "lancio-rt exited $rc after SIGTERM"
}
stop_sim() {
  kill -TERM "$SIM_PID" 2>/dev/null || true
  wait "$SIM_PID" 2>/dev/null || true
  SIM_PID=""
}
