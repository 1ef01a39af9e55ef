#!/bin/bash
# HIL: `lancio babble --stacks 2` writes what one stack writes with the same seed, byte for byte (the same
# trials kept and discarded, the same samples), in both regimes and both ways of getting two buses:
#   sinusoids: one stack (`lancio stack --sim-reset -- lancio babble`, one hil/with-vcan guest) against
#              --stacks 2 --stack-wrapper hil/with-vcan (a user-mode Linux guest, or a namespace, per stack);
#   throws:    --stacks 1 --stack-wrapper hil/with-vcan against --stacks 2 on vcan0 and vcan1 of one
#              hil/with-vcan (LANCIO_CAN_EXTRA=vcan1); DATASET.throws.jsonl the same too, lancio-rt's tick
#              counter (flying_tick) apart.
# Runs outside with-vcan (it starts its own). Args: SIM RT CLI WITH_VCAN PYTHON.
set -euo pipefail
SIM=$1 RT=$2 CLI=$3 WITH_VCAN=$4 PY=$5
DIR=$(mktemp -d "${TMPDIR:-/tmp}/lancio-stacks.XXXXXX")
trap 'rm -rf "$DIR"' EXIT
log() { printf '[stacks %s] %s\n' "$(date +%T)" "$*"; }
fail() { log "FAIL: $*"; exit 1; }
export LANCIO_VCAN_TIMEOUT=${LANCIO_VCAN_TIMEOUT:-120}
SINUS=(--trials 6 --steps 100 --seed 5 --max-amplitude-deg-s 60 --freq-min 0.1 --freq-max 1.5 --quiet)
THROWS=(--regime throws --trials 6 --seed 3 --quiet)
STACK=(--sim "$SIM" --rt "$RT")

t0=$SECONDS
log "sinusoids, one stack (lancio stack --sim-reset)"
"$WITH_VCAN" "$CLI" stack "${STACK[@]}" --sim-reset --quiet -- \
  "$CLI" babble --out "$DIR/one.lncd" "${SINUS[@]}" >"$DIR/one.out" || fail "one-stack babble failed"
log "sinusoids, --stacks 2 --stack-wrapper with-vcan"
"$CLI" --json babble --stacks 2 --stack-wrapper "$WITH_VCAN" "${STACK[@]}" --out "$DIR/two.lncd" "${SINUS[@]}" \
  >"$DIR/two.json" || { cat "$DIR/two.json"; fail "--stacks 2 failed"; }
log "throws, --stacks 1 --stack-wrapper with-vcan"
"$CLI" --json babble --stacks 1 --stack-wrapper "$WITH_VCAN" "${STACK[@]}" --out "$DIR/t1.lncd" "${THROWS[@]}" \
  >"$DIR/t1.json" || { cat "$DIR/t1.json"; fail "throws --stacks 1 failed"; }
log "throws, --stacks 2 on vcan0 + vcan1 of one with-vcan"
LANCIO_CAN_EXTRA=vcan1 "$WITH_VCAN" "$CLI" --json babble --stacks 2 "${STACK[@]}" --out "$DIR/t2.lncd" "${THROWS[@]}" \
  >"$DIR/t2.json" || { cat "$DIR/t2.json"; fail "throws --stacks 2 failed"; }
log "four sessions in $((SECONDS - t0)) s"

for f in two t1 t2; do
  [[ ! -e "$DIR/$f.lncd.stacks" ]] || fail "$f.lncd.stacks left behind after a complete run"
done
"$PY" -B - "$DIR" <<'EOF'
import json, sys
d = sys.argv[1]

def fail(msg):
    print("FAIL:", msg)
    sys.exit(1)

for name in ("two", "t1", "t2"):
    j = json.load(open(f"{d}/{name}.json"))
    want = 1 if name == "t1" else 2
    if j["outcome"] != "done" or j["trials_in_file"] != 6 or j["stacks"] != want:
        fail(f"{name}: {j}")
    if not j["this_run"]["controller_s"] > 0:
        fail(f"{name}: no controller time from its stacks: {j['this_run']}")
for a, b in (("one", "two"), ("t1", "t2")):
    x, y = open(f"{d}/{a}.lncd", "rb").read(), open(f"{d}/{b}.lncd", "rb").read()
    if x != y:
        fail(f"{a}.lncd and {b}.lncd differ ({len(x)} and {len(y)} bytes)")
    print(f"{a}.lncd == {b}.lncd: {len(x)} bytes")

def throws(name):
    out = []
    for line in open(f"{d}/{name}.lncd.throws.jsonl"):
        j = json.loads(line)
        j.pop("flying_tick")
        out.append(j)
    return out
t1, t2 = throws("t1"), throws("t2")
if not t1:
    fail("no throw released the ball: the throws comparison shows nothing")
if t1 != t2:
    fail(f"the throws differ:\n{t1}\n{t2}")
if [t["index"] for t in t1] != sorted(t["index"] for t in t1):
    fail("throws lines not in trial order")
# An interrupted throw may stop before the hand opens or before the ball lands; one at least must have flown.
flown = [t for t in t1 if t["landing"] is not None and t["flying_step"] is not None]
if not flown:
    fail(f"no ball flew and landed: the comparison of landings shows nothing: {t1}")
print(f"throws.jsonl: {len(t1)} hand-opens, {len(flown)} landed, the same in both")
EOF
"$CLI" dataset info "$DIR/one.lncd"
log "PASS"
