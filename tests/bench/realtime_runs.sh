#!/bin/bash
# Realtime mode on this machine's bus: RUNS plans of STEPS steps (10 ms each), lancio-sim --mode realtime and
# lancio-rt --mode realtime with its default configuration (board silence 3 ticks), one pair per run. Prints per
# run lancio-rt's outcome and overruns and lancio-sim's clock figures, then the totals. The figures of
# docs/reliability.md "Realtime mode inside user-mode Linux"; run it through hil/with-vcan:
#   hil/with-vcan tests/bench/realtime_runs.sh build/default 15 500
#   OTHER_SIM=/path/to/older/lancio-sim hil/with-vcan tests/bench/realtime_runs.sh build/default 15 500
# With OTHER_SIM, each run is made twice, interleaved: with that simulator ("other") and with BUILD's ("this").
set -u
build=${1:?usage: realtime_runs.sh BUILD_DIR RUNS STEPS}
runs=${2:-10}
steps=${3:-500}
can=${LANCIO_CAN:-vcan0}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
cli=$build/host/cli/lancio
{
  echo "step,c0,c1,c2,c3,c4,c5,c6"
  for ((k = 0; k < steps; k++)); do echo "$k,-2,2,2,4,2,2,2"; done
} >"$dir/p.csv"
"$cli" plan import "$dir/p.csv" --out "$dir/p.plan" >/dev/null || exit 1

declare -A faults total
one() {  # name sim
  "$2" --can "$can" --mode realtime --quiet >"$dir/sim.out" 2>&1 &
  local sp=$! rc=0
  sleep 0.3
  "$build/firmware/app/lancio-rt" --can "$can" --mode realtime --plan "$dir/p.plan" --exit-after-plan \
    >"$dir/rt.out" 2>&1 || rc=$?
  kill "$sp"
  wait "$sp"
  local fault
  fault=$(grep -o "FAULT [a-z_]*" "$dir/rt.out" | head -1)
  total[$1]=$((${total[$1]:-0} + 1))
  [[ -n "$fault" ]] && faults[$1]=$((${faults[$1]:-0} + 1))
  printf '%-5s exit %d, %s, %s; lancio-sim %s\n' "$1" "$rc" "$(grep -o 'overruns [0-9]*' "$dir/rt.out" | tail -1)" \
    "${fault:-no fault}" "$(grep -o 'clock={.*}' "$dir/sim.out" || grep -o 'sim_time=[0-9.]*s' "$dir/sim.out")"
}
for ((r = 0; r < runs; r++)); do
  [[ -n "${OTHER_SIM:-}" ]] && one other "$OTHER_SIM"
  one this "$build/hil/sim/lancio-sim"
done
for k in "${!total[@]}"; do echo "$k: ${faults[$k]:-0} of ${total[$k]} runs faulted ($steps-step plans)"; done
