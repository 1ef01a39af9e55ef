# Sourced by the rt_hil cases (tests/rt_hil/*.sh). Args of every case: SIM RT CLI PYTHON.
# Runs inside ONE hil/with-vcan call (the processes that share the bus must): lancio-sim and lancio-rt in
# lockstep on $LANCIO_CAN, lancio-rt's command server on a UNIX socket in a temp dir, the `lancio` CLI against it.
# In a user-mode Linux guest every process start costs ~0.3-0.5 s: the waits here use shell builtins only.
# LANCIO_RT_HIL_KEEP=1 keeps the temp dir (it is also kept, and named, when a case fails).
set -euo pipefail

SIM=$1 RT=$2 CLI=$3 PY=$4
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
CAN=${LANCIO_CAN:-vcan0}
CASE=$(basename "$0" .sh)
DIR=$(mktemp -d "${TMPDIR:-/tmp}/rt_hil_${CASE}.XXXXXX")
SOCK=$DIR/rt.sock
SIM_PID="" RT_PID=""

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
  [[ -n "$RT_PID" ]] && kill "$RT_PID" 2>/dev/null && wait "$RT_PID" 2>/dev/null
  [[ -n "$SIM_PID" ]] && kill "$SIM_PID" 2>/dev/null && wait "$SIM_PID" 2>/dev/null
  if [[ $rc -ne 0 ]]; then
    for f in "$DIR"/rt.out "$DIR"/sim.out; do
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

# start_sim [lancio-sim flags...]: lockstep simulator on $CAN, output in $DIR/sim.out; returns once it is on the
# bus (its first line is printed after the interface is open), so lancio-rt's discovery finds the boards.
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

# lancio-rt is up with its command server and holding the setup posture.
wait_ready() {
  wait_for_text "$DIR/rt.out" "command server on" 30
  wait_for_text "$DIR/rt.out" "configuring -> ready" 30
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
