#!/bin/bash
# The bus format held against can-utils alone (cansend, candump), which nobody on lancio wrote:
#  1. board info (0x70b [FF]) to every board 1..8 gets the 0x7b0 reply [FF, type, fw_major, fw_minor, build], type 4
#     (BLL) for boards 1-2 and 3 (4DC) for 3-8, seen with a filtered `candump -L -n 8`;
#  2. SET_CONTROL_MODE velocity + VELOCITY_MOVE on joint 0 (board 1, axis 0) and TICKs, all with cansend, make the
#     POSITION frames 0x111 change the way the command says; every TICK gets its TICK_DONE 0x6F2 [tick], and
#     every tick carries POSITION from the 8 boards and the tracker's PALM 0x3E1.
# Usage (where vcan0 exists): tests/hil/cansend_candump.sh path/to/lancio-sim
# Process start-up costs ~0.5 s in a user-mode Linux guest, so the script starts few processes (bash builtins
# for sleeping and parsing).
set -u
SIM=${1:?usage: cansend_candump.sh path/to/lancio-sim}
IF=${LANCIO_CAN:-vcan0}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/cansend_candump.XXXXXX")
SIM_PID="" DUMP_PID="" PROBE_PID=""
cleanup() {
  local p
  for p in $PROBE_PID $DUMP_PID; do kill "$p" 2>/dev/null; wait "$p" 2>/dev/null; done
  [[ -n "$SIM_PID" ]] && kill -INT "$SIM_PID" 2>/dev/null && wait "$SIM_PID" 2>/dev/null
  rm -rf "$WORK"
}
trap cleanup EXIT
FAIL=0
fail() { echo "FAIL: $*"; FAIL=1; }
mkfifo "$WORK/nap"
exec {NAP}<>"$WORK/nap"             # a fifo that never has data: `nap S` sleeps without starting a process
nap() { read -r -t "$1" -u "$NAP" _ || true; }

le_i32() {  # 8 hex digits, little-endian -> signed integer
  local h=$1 v
  v=$((16#${h:6:2}${h:4:2}${h:2:2}${h:0:2}))
  ((v >= 2147483648)) && v=$((v - 4294967296))
  echo "$v"
}
le_hex32() { printf '%02X%02X%02X%02X' $(($1 & 255)) $((($1 >> 8) & 255)) $((($1 >> 16) & 255)) $((($1 >> 24) & 255)); }
le_hex16() { local v=$(($1 & 65535)); printf '%02X%02X' $((v & 255)) $((v >> 8)); }

"$SIM" --can "$IF" --mode lockstep --profile ideal --quiet >"$WORK/sim.out" 2>&1 &
SIM_PID=$!

# Wait until board 1 answers board info: the simulator is up.
candump -L -n 1 "$IF,710:7FF" >"$WORK/probe" 2>&1 &
PROBE_PID=$!
for ((i = 0; i < 120; i++)); do
  kill -0 "$SIM_PID" 2>/dev/null || { cat "$WORK/sim.out"; echo "FAIL: lancio-sim exited"; exit 1; }
  cansend "$IF" 701#FF
  nap 0.25
  kill -0 "$PROBE_PID" 2>/dev/null || break
done
kill -0 "$PROBE_PID" 2>/dev/null && { cat "$WORK/sim.out"; echo "FAIL: no board info reply from board 1"; exit 1; }
wait "$PROBE_PID"; PROBE_PID=""
nap 0.5  # let late replies to the probes pass

# 1. Board info of every board, checked byte by byte: one candump for the eight 0x7b0 replies.
candump -L -n 8 "$IF,700:70F" >"$WORK/info" 2>&1 &
PROBE_PID=$!
nap 0.3
for b in 1 2 3 4 5 6 7 8; do cansend "$IF" "70${b}#FF"; done
for ((i = 0; i < 40; i++)); do kill -0 "$PROBE_PID" 2>/dev/null || break; nap 0.1; done
kill "$PROBE_PID" 2>/dev/null; wait "$PROBE_PID" 2>/dev/null; PROBE_PID=""
mapfile -t INFO <"$WORK/info"
for b in 1 2 3 4 5 6 7 8; do
  type=3; ((b <= 2)) && type=4
  line=""
  for l in "${INFO[@]}"; do [[ "$l" == *" 7${b}0#"* ]] && line=$l; done
  echo "board $b: ${line:-<no reply>}"
  [[ "$line" =~ ^\([0-9]+\.[0-9]+\)\ $IF\ 7${b}0#FF0${type}[0-9A-F]{6}$ ]] || fail "board $b: expected 7${b}0#FF0${type}xxxxxx, got '$line'"
done

# 2. Motion through cansend; everything on the bus recorded by candump -L.
stdbuf -o0 candump -L "$IF" >"$WORK/dump" 2>&1 &
DUMP_PID=$!
nap 0.5
DUMP=()
tick=0
POS0=()   # joint 0 position (ticks) in the last POSITION frame of board 1 before each TICK_DONE
send_tick() {  # TICK [tick u32, dt_us 10000], then wait for TICK_DONE [tick] in the dump
  local want="6F2#$(le_hex32 $tick)" n=${#DUMP[@]} i last=""
  cansend "$IF" "601#$(le_hex32 $tick)10270000"
  for ((k = 0; k < 300; k++)); do
    mapfile -t DUMP <"$WORK/dump"
    for ((i = n; i < ${#DUMP[@]}; i++)); do
      [[ "${DUMP[i]}" == *" 111#"* ]] && last=${DUMP[i]##*#}
      if [[ "${DUMP[i]}" == *" $want" ]]; then
        [[ ${#last} == 16 ]] && POS0[tick]=$(le_i32 "${last:0:8}") || fail "tick $tick: no POSITION frame from board 1"
        tick=$((tick + 1))
        return 0
      fi
    done
    nap 0.02
  done
  fail "no TICK_DONE $want for tick $tick"
  tick=$((tick + 1))
  return 1
}

send_tick
q0=${POS0[0]:-0}
# Joint 0 limits -95.5..8 deg = -17385..1456 ticks: move towards the farther one at 10 deg/s.
if ((q0 - (-17385) > 1456 - q0)); then dir=-1; else dir=1; fi
vel=$((dir * 466))  # 10 deg/s = 1820.4 ticks/s -> 2^8 * 1820.4 / 1000
acc=4               # 100 deg/s^2 = 18204 ticks/s^2 -> 2^8 * 18204 / 1e6
cansend "$IF" 001#0902  # SET_CONTROL_MODE, axis 0, velocity
for ((s = 0; s < 20; s++)); do
  # VELOCITY_MOVE every 5th tick (well inside the 100 ms velocity timeout)
  ((s % 5 == 0)) && cansend "$IF" "001#1C$(le_hex16 $vel)$(le_hex16 $acc)"
  send_tick
done
q1=${POS0[10]:-0} q2=${POS0[20]:-0}
echo "joint 0: ${q0} ticks (tick 0) -> ${q1} (tick 10) -> ${q2} (tick 20), direction $dir"
# After the 0.1 s ramp: 10 ticks at 10 deg/s = 1 deg = 182 ticks (+-10 %).
moved=$(((q2 - q1) * dir))
((moved > 164 && moved < 200)) || fail "joint 0 moved $moved ticks in 0.1 s at 10 deg/s, expected ~182"
# Every tick answered; POSITION frames of the 8 boards and one PALM each tick.
mapfile -t DUMP <"$WORK/dump"
n_done=0 n_pos=0 n_palm=0
for l in "${DUMP[@]}"; do
  [[ "$l" =~ \ 6F2#[0-9A-F]{8}$ ]] && n_done=$((n_done + 1))
  [[ "$l" =~ \ 1[1-8]1#[0-9A-F]{16}$ ]] && n_pos=$((n_pos + 1))
  [[ "$l" =~ \ 3E1#[0-9A-F]{16}$ ]] && n_palm=$((n_palm + 1))
done
echo "ticks $tick: TICK_DONE $n_done, POSITION $n_pos, PALM $n_palm"
((n_done == tick)) || fail "$n_done TICK_DONE for $tick ticks"
((n_pos == 8 * tick)) || fail "$n_pos POSITION frames for $tick ticks of 8 boards"
((n_palm == tick)) || fail "$n_palm PALM frames for $tick ticks"

if ((FAIL)); then
  echo "--- candump (first 40 lines)"; head -40 "$WORK/dump"; echo "--- sim"; cat "$WORK/sim.out"
  exit 1
fi
echo "cansend/candump: OK"
