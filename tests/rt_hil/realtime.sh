#!/bin/bash
# HIL: realtime mode (no lockstep). lancio-sim --mode realtime free-runs on the wall clock; lancio-rt --mode
# realtime ticks on absolute 10 ms deadlines (SCHED_FIFO + mlockall where permitted) and runs a 200-step plan
# (--plan, --exit-after-plan). check.py realtime asserts: exit 0 (plan done, held, no fault), the 200 steps once
# each in order, one per tick, and realtime pacing: the plan took at least 1.98 s of wall time and at most
# (200 + overruns) x 10 ms (each tick wakes less than a period after its deadline); lancio-sim lost no
# simulated time (no re-base). Inside user-mode Linux the guest cannot keep time on a loaded host, so there
# lancio-rt runs with realtime_uml.toml (0.5 s of board/tracker silence tolerated; see that file and
# docs/reliability.md); on a native vcan the defaults apply. Args: SIM RT CLI PYTHON.
source "$(dirname "$0")/common.sh"

write_plan_csv "$DIR/p.csv" 200 -5 5 5 10 5 5 5
"$CLI" plan import "$DIR/p.csv" --out "$DIR/p.plan" >/dev/null
config=()
if [[ "${LANCIO_VCAN_BACKEND:-}" == uml ]]; then
  config=(--config "$HERE/realtime_uml.toml")
  log "user-mode Linux: silence limits of realtime_uml.toml"
fi

# Not niced (common.sh's start_* are for lockstep): in realtime the simulator is the hardware's clock.
"$SIM" --can "$CAN" --mode realtime >"$DIR/sim.out" 2>&1 &
SIM_PID=$!
wait_for_text "$DIR/sim.out" "realtime on $CAN" 20
"$RT" --can "$CAN" --mode realtime "${config[@]}" --plan "$DIR/p.plan" --exit-after-plan \
  --telemetry-csv "$DIR/rt.csv" >"$DIR/rt.out" 2>&1 &
RT_PID=$!
rc=0
wait "$RT_PID" || rc=$?
RT_PID=""
stop_sim
grep -E "FAULT|SCHED_FIFO|mlockall|stopped after" "$DIR/rt.out" || true
grep -o "clock={.*}" "$DIR/sim.out" || true
[[ $rc -eq 0 ]] || fail "lancio-rt exited $rc (3: a fault during the plan)"
# The simulator kept the wall clock: no stall over 1 s made it re-base and lose simulated time.
[[ "$(<"$DIR/sim.out")" == *"rebases=0,lost_ms=0}"* ]] || fail "lancio-sim lost simulated time: $(grep -o 'clock={.*}' "$DIR/sim.out")"
overruns=$(grep -o "overruns [0-9]*" "$DIR/rt.out" | tail -1 | cut -d' ' -f2)
"$PY" -B "$HERE/../faults/check_timing.py" realtime "$DIR/rt.csv" 200 "${overruns:-0}"
