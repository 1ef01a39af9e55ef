#!/bin/bash
# HIL: uploads lancio-rt must refuse, each with its reason (asserted in the CLI's or
# the server's answer), after which `lancio status --json` still shows the previous plan's fingerprint.
# lancio-rt runs in lockstep with lancio-sim, its command server on a UNIX socket (and, for `auth`, on TCP with
# a key file of mode 0600).
#   plan: a plan over the velocity limit (joint 3, the elbow, at 250 deg/s > 200), one leaving the safety zone (predicted
#         py = 0.46 < 0.47 at step 25), one with a flipped byte (the CLI refuses it before sending; rt_hil_msg
#         sends it anyway: the server refuses it on its CRC)
#   auth: the CLI over TCP with the wrong key (HMAC; the server's own answer via rt_hil_msg), a recorded signed
#         upload sent twice (accepted, then "replayed sequence"), a message signed before a later CLI request
#         and sent after it (an old sequence)
# Args: SIM RT CLI PYTHON MSG_TOOL plan|auth.
source "$(dirname "$0")/common.sh"
MSG=$5 MODE=$6
case "$MODE" in plan | auth) ;; *) fail "mode must be plan or auth, not '$MODE'" ;; esac
CASE=reject_$MODE

# expect_refused NAME EXPECTED_RC TEXT CMD...: CMD exits EXPECTED_RC with TEXT in its output (stdout+stderr).
expect_refused() {
  local name=$1 want=$2 text=$3 rc=0 out
  shift 3
  "$@" >"$DIR/$name.out" 2>&1 || rc=$?
  out=$(<"$DIR/$name.out")
  log "$name: exit $rc: ${out//$'\n'/ | }"
  [[ $rc -eq $want ]] || fail "$name: exit $rc, expected $want"
  [[ "$out" == *"$text"* ]] || fail "$name: no '$text' in the output"
}
# expect_loaded AFTER FINGERPRINT: `lancio status --json` reports that plan loaded.
expect_loaded() {
  local fp
  lancio --json status >"$DIR/status.json" || fail "lancio status failed after $1"
  fp=$(json_get "$DIR/status.json" plan_fingerprint) || fail "no plan_fingerprint in lancio status --json"
  [[ "$fp" == "$2" ]] || fail "after $1: lancio status shows plan $fp, expected $2 (the previous plan)"
  log "after $1: lancio status --json: plan_fingerprint $fp (the previous plan, still loaded)"
}
# fingerprint_of NAME: the fingerprint `lancio plan import` printed for DIR/NAME.plan.
fingerprint_of() {
  local t
  t=$(<"$DIR/$1.import")
  printf '%s\n' "${t##*-> }"
}

write_plan_csv "$DIR/a.csv" 50 0 0 0 5 0 0 0
write_plan_csv "$DIR/b.csv" 50 0 0 0 -5 0 0 0
if [[ $MODE == plan ]]; then
  write_plan_csv "$DIR/vel.csv" 50 0 0 0 250 0 0 0
  write_plan_csv "$DIR/zone.csv" 50 0 0 0 5 0 0 0 25 0.46
  plans=(a b vel zone)
else
  plans=(a b)
fi
for p in "${plans[@]}"; do "$CLI" plan import "$DIR/$p.csv" --out "$DIR/$p.plan" >"$DIR/$p.import"; done
FP_A=$(fingerprint_of a) FP_B=$(fingerprint_of b)

if [[ $MODE == plan ]]; then
  # Plan B with one byte of its first step inverted (offset 300: inside the commands, so only the CRC can tell).
  "$MSG" make flip "$DIR/b.plan" 300 "$DIR/crc.plan" - now "$DIR/crc.plan" "$DIR/crc.msg" >"$DIR/make.out"
  start_stack
  lancio --json upload "$DIR/a.plan" >"$DIR/up_a.json" || fail "plan A refused: $(<"$DIR/up_a.json")"
  expect_loaded "the upload of plan A" "$FP_A"

  expect_refused velocity 1 "velocity above the joint's limit" lancio upload "$DIR/vel.plan"
  [[ "$(<"$DIR/velocity.out")" == *"refused (invalid_plan): plan commands[0][3]"* ]] ||
    fail "velocity: not refused as invalid_plan naming commands[0][3]"
  expect_loaded "the velocity plan" "$FP_A"

  expect_refused zone 1 "leaves the safety zone" lancio upload "$DIR/zone.plan"
  [[ "$(<"$DIR/zone.out")" == *"refused (invalid_plan): plan predicted_palm[25][1]"* ]] ||
    fail "zone: not refused as invalid_plan naming predicted_palm[25][1]"
  expect_loaded "the safety-zone plan" "$FP_A"

  expect_refused crc_cli 1 "not a valid plan: crc: does not match the contents" lancio upload "$DIR/crc.plan"
  expect_refused crc_server 0 '"code_name": "invalid_plan", "reason": "plan crc: does not match the contents"' \
    "$MSG" send --unix "$SOCK" "$DIR/crc.msg"
  expect_loaded "the CRC-broken plan" "$FP_A"
else
  KEY=$DIR/good.key WRONG=$DIR/wrong.key
  (
    umask 077
    printf '%s' 6c616e63696f2d72742d68696c2d746573742d6b65792d303132333435363738 >"$KEY"
    printf '%s' 0f1e2d3c4b5a69788796a5b4c3d2e1f00f1e2d3c4b5a69788796a5b4c3d2e1f0 >"$WRONG"
  )
  PORT=$((20000 + RANDOM % 20000))
  TCP=127.0.0.1:$PORT
  start_stack --rt-arg=--listen --rt-arg="tcp:$TCP" --rt-arg=--key --rt-arg="$KEY"
  # Recorded now (after lancio-rt started: it refuses sequences older than its own start), i.e. with sequences
  # below every later CLI request: plan B signed with the wrong key, plan B signed with the right key (to be
  # replayed), plan B signed with the right key (to be sent late).
  "$MSG" make "$WRONG" now "$DIR/b.plan" "$DIR/wrong.msg" "$KEY" now "$DIR/b.plan" "$DIR/replay.msg" \
    "$KEY" now "$DIR/b.plan" "$DIR/old.msg" >"$DIR/make.out"
  lancio --json upload "$DIR/a.plan" >"$DIR/up_a.json" || fail "plan A refused: $(<"$DIR/up_a.json")"
  expect_loaded "the upload of plan A" "$FP_A"

  # The CLI with another key: the server refuses, and signs its answer with its own key, which the CLI cannot
  # verify: it reports the wrong tag (exit 3). rt_hil_msg shows the server's own reason.
  expect_refused hmac_cli 3 "wrong HMAC tag" "$CLI" --tcp "$TCP" --key "$WRONG" upload "$DIR/b.plan"
  expect_loaded "the wrong key" "$FP_A"
  # The server's answer to plan B signed with the wrong key (its status report: plan A still loaded), then the
  # recorded upload of plan B with the right key, twice.
  "$MSG" send --tcp "$TCP" "$DIR/wrong.msg" "$DIR/replay.msg" "$DIR/replay.msg" >"$DIR/send.out"
  mapfile -t answers <"$DIR/send.out"
  log "server, plan B with the wrong key: ${answers[0]}"
  [[ "${answers[0]}" == *'"code_name": "unauthenticated", "reason": "wrong HMAC tag"'*"\"plan_fingerprint\": \"$FP_A\""* ]] ||
    fail "wrong key: the server did not refuse with 'wrong HMAC tag' keeping plan A"

  log "server, recorded upload of plan B, first time: ${answers[1]}"
  [[ "${answers[1]}" == *'"code_name": "accepted"'*"\"plan_fingerprint\": \"$FP_B\""* ]] ||
    fail "the recorded upload of plan B was not accepted the first time"
  log "server, the same message again: ${answers[2]}"
  [[ "${answers[2]}" == *'"code_name": "replayed", "reason": "replayed sequence: '*"is not above the last seen"* ]] ||
    fail "the replayed message was not refused as replayed"
  expect_loaded "the replay" "$FP_B"

  # A later CLI request over TCP with the key (sequence: its wall clock), then the message signed before it.
  "$CLI" --tcp "$TCP" --key "$KEY" --state-dir "$DIR/state" --json upload "$DIR/a.plan" >"$DIR/up_a_tcp.json" ||
    fail "plan A over TCP refused: $(<"$DIR/up_a_tcp.json")"
  log "plan A uploaded over TCP with the key"
  expect_refused old_sequence 0 '"code_name": "replayed", "reason": "replayed sequence: ' \
    "$MSG" send --tcp "$TCP" "$DIR/old.msg"
  expect_loaded "the old sequence" "$FP_A"
fi

kill -0 "$RT_PID" 2>/dev/null || fail "lancio-rt died"
stop_stack
log "all rejections refused with their reasons; the previous plan stayed loaded"
