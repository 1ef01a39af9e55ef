#!/bin/sh
# lancio-rt's loop wake-up latency against cyclictest (Debian rt-tests), run the same way one after the other on
# the same machine: one thread, SCHED_FIFO priority PRIO, period PERIOD_US, LOOPS wake-ups, memory locked,
# absolute clock_nanosleep on CLOCK_MONOTONIC (cyclictest's default; -r would make it relative).
#   1. wakeup_latency --work tick  (the loop with one Controller::tick per period, NARX plan, fake robot)
#   2. wakeup_latency --work none  (the loop's timer alone, as cyclictest)
#   3. cyclictest -t1 -p PRIO -i PERIOD_US -l LOOPS -m -q -h 20000   (-h only to get its p99 from the histogram)
# Prints one markdown table row per run (min / avg / p99 / max in us) and the ratios lancio / cyclictest.
# cyclictest counts each sample truncated to whole microseconds (its avg and p99 here are of those values);
# wakeup_latency's are in ns, its "truncated" avg is computed the cyclictest way.
#
#   tests/bench/wakeup_compare.sh build/r5 1000 30000 [PRIO]
set -eu
build=${1:?usage: wakeup_compare.sh BUILD_DIR PERIOD_US LOOPS [PRIO]}
period=${2:?period in us}
loops=${3:?loops}
prio=${4:-80}
tool="$build/tests/bench/wakeup_latency"
command -v cyclictest >/dev/null || { echo "cyclictest missing: apt-get install rt-tests" >&2; exit 2; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

load() { cut -d' ' -f1-3 /proc/loadavg; }

l1=$(load); "$tool" --period-us "$period" --loops "$loops" --priority "$prio" --work tick > "$out/tick.txt"
l2=$(load); "$tool" --period-us "$period" --loops "$loops" --priority "$prio" --work none > "$out/none.txt"
l3=$(load); cyclictest -t1 -p "$prio" -i "$period" -l "$loops" -m -q -h 20000 > "$out/ct.txt" 2> "$out/ct.err"
l4=$(load)

# wakeup_latency line 2: latency_us min A avg B p50 C p99 D p999 E max F
row_lancio() {  # name file load
  awk -v name="$1" -v load="$3" '
    /^wakeup_latency:/ { hdr = $0 }
    /^latency_us / { min = $3; avg = $5; p99 = $9; max = $13 }
    /^latency_us_truncated/ { tavg = $3 }
    END { printf "| %s | %.1f | %.2f (trunc. %.2f) | %.1f | %.1f | %s |\n", name, min, avg, tavg, p99, max, load }' "$2"
}
ct_stats() {  # prints: min avg p99 max total overflows
  awk '
    /^# Total:/ { total = $3 + 0 }
    /^# Min Latencies:/ { min = $4 + 0 }
    /^# Max Latencies:/ { max = $4 + 0 }
    /^# Histogram Overflows:/ { over = $4 + 0 }
    /^[0-9]+ [0-9]+$/ { b = $1 + 0; c = $2 + 0; n += c; sum += b * c; cnt[b] = c; if (b > top) top = b }
    END {
      need = 0.99 * total; cum = 0; p99 = -1
      for (b = 0; b <= top; b++) { cum += cnt[b]; if (cum >= need) { p99 = b; break } }
      if (p99 < 0) p99 = ">20000"
      printf "%d %.2f %s %d %d %d\n", min, n ? sum / n : 0, p99, max, total, over }' "$out/ct.txt"
}

echo "period $period us, $loops loops, priority $prio"
sed -n 1p "$out/tick.txt"
sed -n 1p "$out/none.txt"
grep -h '^# /dev' "$out/ct.txt" || true
echo "| run | min | avg | p99 | max | load (1/5/15 min) before |"
echo "|---|---|---|---|---|---|"
row_lancio "lancio loop + tick" "$out/tick.txt" "$l1"
row_lancio "lancio loop, no work" "$out/none.txt" "$l2"
set -- $(ct_stats)
echo "| cyclictest | $1 | $2 (overflows $6) | $3 | $4 | $l3 |"
echo "load after: $l4"
ratio() {  # name file
  awk -v name="$1" -v cavg="$cavg" -v cmax="$cmax" '
    /^latency_us / { avg = $5; max = $13 }
    /^latency_us_truncated/ { tavg = $3 }
    END { printf "ratio %s / cyclictest: avg %.2f (truncated avg %.2f), max %.2f\n", name, avg / cavg, tavg / cavg, max / cmax }' "$2"
}
cavg=$2 cmax=$4
ratio "lancio loop + tick" "$out/tick.txt"
ratio "lancio loop, no work" "$out/none.txt"
