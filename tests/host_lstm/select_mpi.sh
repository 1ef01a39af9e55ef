#!/bin/bash
# select_mpi.sh MPIRUN LANCIO SYNTH: `lancio select` over two MPI ranks against one process.
#   1. `mpirun -np 2 lancio select` gives the one-process leaderboard (text byte for byte, JSON but for the wall
#      times) and the same model file, and both ranks trained runs.
#   2. Rank 1 killed mid-search: the run fails, rank 0 says how many runs the journal keeps and to --resume; the
#      journal holds them; --resume trains only the rest and gives the one-process leaderboard and model again.
set -euo pipefail
MPIRUN=$1 LANCIO=$2 SYNTH=$3
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1  # ctest may run as root (CI containers)
export OMPI_MCA_btl=self,vader OMPI_MCA_rmaps_base_oversubscribe=1
# Under the asan preset: OpenMPI's plugins leak at MPI_Finalize and are unloaded before LeakSanitizer runs, so
# their leaks cannot be told apart or suppressed by name (stacks end in "<unknown module>"). The ranks run with
# leak detection off (address errors are still caught); the one-process run below checks the same `lancio
# select` code for leaks. No effect in other builds.
# (env execs mpirun: a backgrounded run's $! is mpirun's pid.)
MPIRUN_=(env "ASAN_OPTIONS=${ASAN_OPTIONS:+$ASAN_OPTIONS:}detect_leaks=0" "$MPIRUN")
T=$(mktemp -d "${TMPDIR:-/tmp}/lancio-select-mpi.XXXXXX")
trap 'rm -rf "$T"' EXIT
fail() {
  echo "FAIL: $*" >&2
  for f in "$T"/*.err; do echo "--- $f" >&2; tail -n 15 "$f" >&2; done
  exit 1
}

"$SYNTH" "$T/d.lncd" 12 60 3 >/dev/null
RUNS=6  # 3 configurations x 2
ARGS=(select lstm --data "$T/d.lncd" --trials 3 --repeat 2 --seed 5 --max-epochs 5 --patience 3)
# What the leaderboard JSON must agree on: everything but the wall times.
strip_times() { python3 -c 'import json,sys
def strip(x):
    if isinstance(x, dict): return {k: strip(v) for k, v in x.items() if k != "seconds"}
    if isinstance(x, list): return [strip(v) for v in x]
    return x
print(json.dumps(strip(json.load(open(sys.argv[1]))), sort_keys=True))' "$1"; }
same_as_one() {  # NAME: NAME.txt / NAME.json / NAME.lncm against the one-process run
  diff <(sed 's/ -> [^ ]* / -> MODEL /' "$T/one.txt") <(sed 's/ -> [^ ]* / -> MODEL /' "$T/$1.txt") >&2 ||
    fail "$1: the leaderboard differs from the one-process run"
  [[ "$(strip_times "$T/one.json")" == "$(strip_times "$T/$1.json")" ]] || fail "$1: the leaderboard JSON differs"
  cmp "$T/one.lncm" "$T/$1.lncm" || fail "$1: the best model differs"
}

# One process.
"$LANCIO" "${ARGS[@]}" --leaderboard "$T/one.json" --out "$T/one.lncm" >"$T/one.txt" 2>"$T/one.err" ||
  fail "one process: exit $?"
grep -q '^   1 ' "$T/one.txt" || fail "one process: no leaderboard"

# 1. Two ranks.
"${MPIRUN_[@]}" --oversubscribe -np 2 "$LANCIO" "${ARGS[@]}" --journal "$T/two.runs" --leaderboard "$T/two.json" \
  --out "$T/two.lncm" >"$T/two.txt" 2>"$T/two.err" || fail "two ranks: exit $?"
same_as_one two
grep -q '(rank 0)' "$T/two.err" || fail "two ranks: rank 0 trained no run"
grep -q '(rank 1)' "$T/two.err" || fail "two ranks: rank 1 trained no run"
[[ $(($(wc -l <"$T/two.runs") - 1)) == "$RUNS" ]] || fail "two ranks: the journal does not hold the $RUNS runs"
echo "two ranks: same leaderboard and model as one process"

# 2. Rank 1 killed once the journal holds a run.
"${MPIRUN_[@]}" --oversubscribe -np 2 "$LANCIO" "${ARGS[@]}" --journal "$T/kill.runs" --leaderboard "$T/kill.json" \
  --out "$T/kill.lncm" >"$T/kill.txt" 2>"$T/kill.err" &
MPI_PID=$!
rank1=""
for _ in $(seq 1 600); do
  if [[ -z "$rank1" ]]; then
    for p in $(pgrep -f -- "--journal $T/kill.runs" || true); do
      if tr '\0' '\n' <"/proc/$p/environ" 2>/dev/null | grep -qx 'OMPI_COMM_WORLD_RANK=1'; then rank1=$p; fi
    done
  fi
  [[ -n "$rank1" && -f "$T/kill.runs" && $(wc -l <"$T/kill.runs") -ge 2 ]] && break
  sleep 0.05
done
[[ -n "$rank1" ]] || { kill "$MPI_PID" 2>/dev/null; fail "kill: rank 1 not found"; }
kill -KILL "$rank1"
rc=0
wait "$MPI_PID" || rc=$?
[[ $rc != 0 ]] || fail "kill: mpirun exited 0 after rank 1 was killed"
kept=$(($(wc -l <"$T/kill.runs") - 1))
((kept >= 1 && kept < RUNS)) || fail "kill: the journal holds $kept runs (expected 1..$((RUNS - 1)))"
grep -q "select stopped by a signal" "$T/kill.err" || fail "kill: rank 0 did not say it was stopped"
grep -q -- "--resume" "$T/kill.err" || fail "kill: no word of --resume"
[[ ! -e "$T/kill.lncm" ]] || fail "kill: a best model was written by a failed search"
echo "kill: mpirun exit $rc, $kept runs kept: $(grep 'select stopped' "$T/kill.err" | head -n 1)"

# Resume on two ranks: only the missing runs are trained; the result is the one-process search's.
"${MPIRUN_[@]}" --oversubscribe -np 2 "$LANCIO" "${ARGS[@]}" --journal "$T/kill.runs" --resume --leaderboard "$T/kill.json" \
  --out "$T/kill.lncm" >"$T/kill.txt" 2>"$T/kill.err" || fail "resume: exit $?"
grep -q "resumed $kept of $RUNS runs" "$T/kill.err" || fail "resume: did not resume the $kept runs"
trained=$(grep -c '^\[[0-9]*/[0-9]*\] config' "$T/kill.err" || true)
[[ $trained == $((RUNS - kept)) ]] || fail "resume: trained $trained runs, expected $((RUNS - kept))"
same_as_one kill
echo "resume: trained the $trained missing runs; same leaderboard and model as one process"
