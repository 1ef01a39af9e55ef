#!/usr/bin/env python3
"""Assertions of the experiment HIL tests on what `lancio experiment` wrote, with each run's CAN log re-read here
independently of the C++ analysis (the same tick rule as tests/rt_hil/canlog.py: a state frame after TICK(t) is the
state at the end of tick t, a command after TICK(t - 1) goes out in tick t). Prints what it measured; exits 1 with
the failed assertions.

  check.py reach DIR   (DIR/summary.json, DIR/out/{results.json,report.md,plots,runs,logs})
  check.py throw DIR
"""
import json
import math
import os
import re
import struct
import sys

FAILURES = []
TICK, TRUTH, BALL = 0x601, 0x6F4, 0x6F3
POSITION_MOVE = 27


def check(ok, what):
    print(("ok    " if ok else "FAIL  ") + what)
    if not ok:
        FAILURES.append(what)
    return ok


def dist(a, b):
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


def close(a, b, tol=1e-9):
    return a is not None and b is not None and all(abs(x - y) <= tol for x, y in zip(a, b))


def read_log(path):
    """TRUTH by tick, BALL samples (tick, xyz, state), hand POSITION_MOVEs (tx tick, joint)."""
    truth, ball, hand, ticks = {}, [], [], 0
    last = None
    with open(path) as f:
        for line in f:
            parts = line.split()
            if len(parts) != 3 or '#' not in parts[2]:
                continue
            ident, _, hexdata = parts[2].partition('#')
            if len(ident) != 3:  # error frames have 8-digit ids
                continue
            ident, d = int(ident, 16), bytes.fromhex(hexdata)
            if ident == TICK and len(d) == 8:
                last = struct.unpack_from('<I', d, 0)[0]
                ticks += 1
            elif last is None:
                continue
            elif ident == TRUTH and len(d) >= 6:
                truth[last] = tuple(v * 1e-4 for v in struct.unpack_from('<hhh', d, 0))
            elif ident == BALL and len(d) >= 7:
                ball.append((last, tuple(v * 1e-4 for v in struct.unpack_from('<hhh', d, 0)), d[6]))
            elif (ident >> 8) == 0 and ((ident >> 4) & 0xF) == 0 and len(d) >= 1 and (d[0] & 0x7F) == POSITION_MOVE:
                joint = ((ident & 0xF) - 1) * 2 + (d[0] >> 7)
                if joint >= 7:
                    hand.append((last + 1, joint))
    return truth, ball, hand, ticks


def polylines(path):
    with open(path) as f:
        return len(re.findall(r'<polyline ', f.read()))


def load(d):
    out = os.path.join(d, 'out')
    results = json.load(open(os.path.join(out, 'results.json')))
    summary = json.load(open(os.path.join(d, 'summary.json')))
    report = open(os.path.join(out, 'report.md')).read()
    return out, results, summary, report


def common_run_checks(out, run, steps):
    ex = run['execution']
    check(ex['outcome'] == 'done', f"{run['id']}: outcome {ex['outcome']} ({ex['message']}; fault {ex['fault']})")
    check(ex['steps_seen'] == steps, f"{run['id']}: telemetry saw {ex['steps_seen']} of {steps} plan steps")
    check(ex['last_step_tick'] - ex['first_step_tick'] == steps - 1,
          f"{run['id']}: steps in consecutive ticks {ex['first_step_tick']}..{ex['last_step_tick']}")
    check(os.path.isfile(run['plan']['file']) and os.path.isfile(run['plan']['file'][:-5] + '.json'),
          f"{run['id']}: plan file {run['plan']['file']} and its .json")
    check(len(run['trajectory']['predicted']) == steps, f"{run['id']}: {steps} predicted steps")
    for kind, n in (('palm', 6), ('diff', 3)):
        p = os.path.join(out, 'plots', f"{run['id']}-{kind}.svg")
        check(os.path.isfile(p) and polylines(p) == n, f"{run['id']}: {kind} plot with {n} polylines")
    log = ex['can_log']
    if not check(log is not None and os.path.isfile(log), f"{run['id']}: CAN log {log}"):
        return None
    truth, ball, hand, ticks = read_log(log)
    print(f"      {run['id']}: CAN log: {ticks} TICKs, {len(truth)} TRUTH, {len(ball)} BALL, {len(hand)} hand commands, "
          f"{ex['can_frames']} frames recorded, {ex['can_dropped']} dropped")
    check(ex['can_dropped'] == 0, f"{run['id']}: no CAN frame dropped by the recorder's socket")
    return truth, ball, hand


# ---------------------------------------------------------------------------------------------------------------
def case_reach(d):
    out, results, summary, report = load(d)
    runs = results['reach']['runs']
    check(len(runs) == 2 and [r['id'] for r in runs] == ['narx-SETUP-50', 'narx-02-50'],
          f"results.json: 2 reach runs ({[r['id'] for r in runs]})")
    check('started by lancio experiment' in results['reach']['stack'], f"own stack: {results['reach']['stack']}")
    for f in ('sim.out', 'rt.out', 'sim-can.log', 'rt-can.log'):
        check(os.path.isfile(os.path.join(out, 'logs', f)), f"logs/{f}")
    cells = []
    for run in runs:
        err, target = run['error_m'], run['target']['xyz']
        print(f"      {run['id']}: planned {run['predicted_error_m'] * 1e3:.1f} mm, reached {run['reached']}, "
              f"error {err if err is None else round(err * 1e3, 2)} mm, settled {run['settled_error_m']}")
        check(err is not None and math.isfinite(err) and err < 0.5, f"{run['id']}: finite error_m ({err})")
        check(run['source'] == 'truth', f"{run['id']}: reached point from TRUTH frames (source {run['source']})")
        if err is None:
            continue
        check(abs(err - dist(run['reached'], target)) < 1e-12, f"{run['id']}: error_m = |reached - target|")
        yz = math.hypot(run['reached'][1] - target[1], run['reached'][2] - target[2])
        check(abs(run['error_yz_m'] - yz) < 1e-12, f"{run['id']}: error_yz_m = the Y-Z distance")
        check(run['success'] == (err <= 0.009), f"{run['id']}: success {run['success']} at 9 mm")
        cells.append('✓' if run['success'] else '×')
        check(close(run['predicted_final'], run['trajectory']['predicted'][-1]), f"{run['id']}: predicted_final = last row")
        check(len(run['trajectory']['actual']) == 50 + 30, f"{run['id']}: actual palm for 50 steps + 0.3 s")
        logs = common_run_checks(out, run, 50)
        if logs:
            truth = logs[0]
            last = run['execution']['last_step_tick']
            first = run['execution']['first_step_tick']
            check(close(truth.get(last), run['reached']),
                  f"{run['id']}: reached = TRUTH after TICK({last}) in the CAN log ({truth.get(last)})")
            check(close(truth.get(last + 30), run['settled']), f"{run['id']}: settled = TRUTH 30 ticks later")
            check(all(close(truth.get(first + k), run['trajectory']['actual'][k]) for k in range(50)),
                  f"{run['id']}: the per-step actual palm is the CAN log's TRUTH at each step's tick")
    h = summary['models'][0]['horizons'] if summary.get('models') else []
    check(summary.get('task') == 'reach' and len(h) == 1 and h[0]['steps'] == 50 and h[0]['runs'] == 2,
          f"--json summary: 1 model, 50 steps, 2 runs ({h})")
    if h:
        check(h[0]['successes'] == cells.count('✓'), f"--json summary: {h[0]['successes']} successes")
    # Table 4.12's layout, ours and the thesis's (NARX, SETUP and 02 at 50 steps: both ✓).
    check('| NARX | 1 | 2 | % Succ |' in report, "report.md: the success table's header (targets 1, 2)")
    if len(cells) == 2:
        pct = round(100 * cells.count('✓') / 2)
        row = f"| 50 | {cells[0]} | {cells[1]} | {pct} |"
        check(row in report, f"report.md: our row {row}")
    check('| 50 thesis | ✓ | ✓ | 100 |' in report, "report.md: the thesis's row beside it")
    check('| NARX thesis | 50 | 0.1183 | 0.5562 | 0.2619 | 0.0051 | 0.0028 |' in report,
          "report.md: Table 4.2's NARX 50 row in the per-target table")
    check('**2: 02**' in report and '(plots/narx-02-50-palm.svg)' in report, "report.md: target 02 with its plots")


def release_checks(d, run):
    """The measured release (ideal hand: 0.37 s after the hand-open tick began; the ball leaves with the palm's
    velocity), the ballistic check, the miss split and the throw's views."""
    if run['landing'] is None:
        return
    check(run['release_delay_s'] is not None and abs(run['release_delay_s'] - 0.37) <= 0.002,
          f"measured release delay {run['release_delay_s']} s = the ideal hand's 0.37 s")
    bv, pv = run['ball_release_velocity'], run['palm_release_velocity']
    check(bv is not None and pv is not None and dist(bv, pv) <= 0.03,
          f"the ball leaves with the palm's velocity ({bv} vs {pv} m/s)")
    bl = run['ballistic_landing']
    check(bl is not None and math.hypot(bl[0] - run['landing'][0], bl[2] - run['landing'][2]) <= 0.003,
          f"ballistic landing from the measured release state {bl} = the BALL landing {run['landing']}")
    pl, target = run['planned_landing_at_release'], run['landing']
    check(pl is not None and abs(run['model_error_m'] - math.hypot(target[0] - pl[0], target[2] - pl[2])) < 1e-9,
          "model error = |landing - the model's landing at the measured release instant|")
    check(len(run['ball_path']) >= 2 and close(run['ball_path'][-1], run['landing']), "the ball's path ends at the landing")
    share, spread = run.get('arm_within_5cm_share'), run.get('arm_landing_spread_m')
    check(share is not None and 0 <= share <= 1 and spread is not None and spread >= 0,
          f"what the release timing allowed, from the measured palm: share {share} within 5 cm, spread {spread} m")
    svg = os.path.join(d, 'out', 'plots', run['id'] + '-throw.svg')
    check(os.path.exists(svg) and open(svg).read().count('<polyline') >= 3, f"{svg}: side and top views")


def case_throw(d):
    out, results, summary, report = load(d)
    runs = results['throw']['runs']
    if not check(len(runs) == 1 and runs[0]['id'] == 'narx-T3-100', f"results.json: 1 throw run"):
        return
    run = runs[0]
    ex = run['execution']
    print(f"      {run['id']}: release step {run['release_step']} (leave {run['leave_step']}), predicted landing "
          f"{run['predicted_landing']}, landing {run['landing']}, error {run['landing_error_m']}, hand-open tick "
          f"{run['hand_open_tick']}, release-step tick {run['release_step_tick']}, flying {run['flying_tick']}, landed "
          f"{run['landed_tick']}, lead {run['lead_ticks']}, delay {run['delay_ticks']}")
    logs = common_run_checks(out, run, 100)
    check(run['source'] == 'ball' and run['landing'] is not None, f"landing point from BALL frames ({run['landing']})")
    check(run['hand_open_frames'] == 9, f"hand-open: a POSITION_MOVE to each of joints 7..15 in one tick "
          f"({run['hand_open_frames']})")
    check(run['lead_ticks'] == 46, f"measured hand-open lead {run['lead_ticks']} ticks = 46 (0.46 s)")
    check(run['delay_ticks'] is not None and 36 <= run['delay_ticks'] <= 38,
          f"measured hand delay {run['delay_ticks']} ticks (ideal hand: 0.37 s)")
    if run['landing'] is not None:
        check(abs(run['landing'][1]) <= 0.05, f"the ball landed on the floor (Y = {run['landing'][1]:.4f} m)")
        check(abs(run['landing_error_m'] - dist(run['landing'], run['target']['xyz'])) < 1e-12,
              "landing_error_m = |landing - target|")
    if logs:
        truth, ball, hand = logs
        first, last = ex['first_step_tick'], ex['last_step_tick']
        opens = sorted({t for t, _ in hand if first <= t <= last})
        check(bool(opens) and opens[0] == run['hand_open_tick'],
              f"CAN log re-read: hand-open in tick {opens[0] if opens else None}")
        check(run['release_step_tick'] == first + run['release_step'], "release-step tick = step 0's tick + release step")
        flying = [b for b in ball if b[2] == 1 and b[0] >= (opens[0] if opens else first)]
        landed = [b for b in ball if b[2] == 2 and flying and b[0] >= flying[0][0]]
        check(bool(flying) and flying[0][0] == run['flying_tick'] and close(flying[0][1], run['ball_release_point']),
              "CAN log re-read: the first flying BALL frame")
        check(bool(landed) and landed[0][0] == run['landed_tick'] and close(landed[0][1], run['landing']),
              "CAN log re-read: the first landed BALL frame is the landing point")
    release_checks(d, run)
    t = summary['models'][0]['targets'] if summary.get('models') else []
    check(summary.get('task') == 'throw' and len(t) == 1 and t[0]['lead_ticks'] == 46,
          f"--json summary: 1 throw, lead 46 ({t})")
    check('## Throw' in report and re.search(r'^\| T3 \|.*\| 46 \|', report, re.M) is not None,
          "report.md: the throw table's T3 row with lead 46")


def inside(boundary, p):
    """p (X, Y, Z) inside the counter-clockwise polygon of (X, Z) points, or on its edge."""
    n = len(boundary)
    for i in range(n):
        (x1, z1), (x2, z2) = boundary[i], boundary[(i + 1) % n]
        if (x2 - x1) * (p[2] - z1) - (z2 - z1) * (p[0] - x1) < -1e-9:
            return False
    return True


def case_throw_primitive(d):
    env = json.load(open(os.path.join(d, 'env', 'envelope.json')))
    es = json.load(open(os.path.join(d, 'envelope-summary.json')))
    landed = [t for t in env['throws'] if t['landing'] is not None]
    check(env['format'] == 'lancio throw envelope 1' and len(env['throws']) == 6,
          f"envelope.json: the 6 throws of the sweep ({len(env['throws'])})")
    check(es['landed'] == len(landed) and es['throws'] == 6, f"envelope summary: {es['landed']} of 6 landed")
    if len(landed) >= 3:
        check(len(env['boundary']) >= 3, f"envelope.json: a boundary of {len(env['boundary'])} points")
    check(os.path.exists(os.path.join(d, 'env', 'envelope.svg')), "envelope.svg written")
    check(es['ballistic_check_max_m'] is not None and es['ballistic_check_max_m'] <= 0.003,
          f"ballistics from the measured release states = the BALL landings ({es['ballistic_check_max_m']} m)")
    out, results, summary, report = load(d)
    runs = results['throw']['runs']
    if not check(len(runs) == 1 and runs[0]['id'] == 'narx-T1', "results.json: 1 throw run narx-T1"):
        return
    run = runs[0]
    check(run['planner'] == 'primitive' and run['hand_open_step'] >= 0, f"planned by the primitive planner")
    rd = results['models'][0].get('release_delay', '')
    check(rd.startswith("the configuration's: mean 0.370 s, sd 25.0 ms"),
          f"results.json models[0].release_delay: the distribution planned with, the configuration's ({rd})")
    check(any(w.startswith("guess: the envelope's throw") for w in run['plan']['warnings']),
          f"the plan started from the envelope's throw ({run['plan']['warnings'][:1]})")
    # The fixture's tiny model throws roughly: where the arm settled before the plan (within lancio-rt's settle
    # tolerance, which varies with the machine's load) decides whether its follow-through grazes the safety
    # zone after the release. Either way the throw must have happened as planned.
    outcome = run['execution']['outcome']
    fault = run['execution'].get('fault') or ''
    check((outcome == 'done' or (outcome == 'fault' and fault.startswith('safety_zone') and run['landing']))
          and run['lead_ticks'] == 46,
          f"ran to the end or was stopped by the safety zone after the release ({outcome} {fault}), "
          f"hand-open lead {run['lead_ticks']} ticks")
    check(run['expected_miss_m'] >= run['landing_spread_m'] >= 0, "expected miss >= the delay spread >= 0")
    release_checks(d, run)
    m = summary['models'][0] if summary.get('models') else {}
    check(m.get('landings') == (1 if run['landing'] else 0) and 'p90_landing_error_m' in m and 'within_5cm_share' in m,
          f"--json summary: landings, p90, share within 5 cm ({m})")
    cal = json.load(open(os.path.join(d, 'calibrate-summary.json')))
    fams = cal.get('families') or []
    check(len(fams) == 1 and fams[0]['practice_throws'] >= 1 and [r['throws'] for r in cal['rounds']] == [10, 10],
          f"throw calibrate --families 1: one family, fitted on its practice throws ({fams})")
    family = json.load(open(os.path.join(d, 'cal', 'families.json')))
    check(len(family) == 1 and family[0]['base']['hand_open_step'] >= 0,
          "families.json holds the family's base throw with its hand-open step")
    rounds = [json.load(open(os.path.join(d, 'cal', f'round-{r}', 'results.json')))['throw']['runs'] for r in (1, 2)]
    practice = rounds[0] + rounds[1]
    check(all(p['target']['name'].startswith(f'P{r + 1}-') for r in (0, 1) for p in rounds[r]),
          "practice targets are their own")
    check(all(p['family'] == 1 for p in practice), "every practice throw was planned from the family")
    # A family's throws open the hand within hand_open_search steps of its base's step (the default is 2;
    # which step the planner picks depends on the fixture's model, so only the bound is checked). The base
    # in families.json is the one round 2 threw from (planned again after round 1, below).
    search = family[0]['hand_open_search'] if family else -1
    steps = [p['hand_open_step'] - family[0]['base']['hand_open_step'] for p in rounds[1]] if family else []
    check(search == 2 and all(abs(s) <= search for s in steps),
          f"a family's throws open the hand within its hand_open_search ({search}) steps of its base's "
          f"(offsets {steps})")
    # OUT/practice.lncd: one trial per practice throw that ran to the end, as long as its plan.
    info = json.load(open(os.path.join(d, 'practice-info.json')))
    done = [p for p in practice if p['execution']['outcome'] == 'done']
    check(cal.get('practice_data_trials') == len(done) == len(info['trials'])
          and [t['steps'] for t in info['trials']] == [p['steps'] for p in done],
          f"practice.lncd: the {len(done)} practice throws that ran to the end, each its plan's steps "
          f"({cal.get('practice_data_trials')}, {[t['steps'] for t in info['trials']]})")
    check(all('path_residual_throws' in f for f in fams), "calibrate --json: each family's path residual throws")
    again = json.load(open(os.path.join(d, 'cal-again', 'families.json')))
    check([f['base'] for f in again] == [f['base'] for f in family]
          and [f['planned_after_round'] for f in again] == [0] * len(family),
          "throw calibrate --families-from: the earlier calibration's bases (its rounds are not the new one's)")
    bad = open(os.path.join(d, 'cal-bad.err')).read()
    check(open(os.path.join(d, 'cal-bad.rc')).read().strip() == '1' and 'targets.csv' in bad
          and not os.path.exists(os.path.join(d, 'cal-bad')),
          f"throw calibrate --families-from a file that is not families: refused, nothing written ({bad.strip()[:160]})")
    plan = json.load(open(os.path.join(d, 'plan-summary.json')))
    err = open(os.path.join(d, 'plan.err')).read()
    # calibrate keeps a calibration only when it beats none in the leave-one-out test; the plan uses it then.
    kept = fams[0]['chosen'] != 'none' if fams else None
    check(plan['calibrated'] is kept and plan['family'] == 1 and "throw family 1 of 1" in err,
          f"lancio plan throw with the calibrated model: calibrated {plan['calibrated']} as calibrate chose "
          f"({fams[0]['chosen'] if fams else '?'}), from the model's family ({err.strip()[:160]})")
    free = json.load(open(os.path.join(d, 'calibrate-free-summary.json')))
    check('families' not in free and free['chosen'] in ('none', 'offset', 'linear', 'local')
          and (free['chosen'] == 'none' or free['calibration']['basis'] == 'landing'),
          f"throw calibrate --family off: one calibration on the landing basis ({free.get('chosen')})")
    # The release delay. The ideal hand lets go at a fixed 0.37 s: round 1's 10 practice throws measure it,
    # it differs from the configuration's (lancio-rt's default [hand]: 0.37 s, sd 25 ms), so the family's base
    # is planned again over it for round 2, and the calibrated model carries the delay of all 20 to plan throw.
    delays = [[p['release_delay_s'] for p in runs if p['release_delay_s'] is not None] for runs in rounds]
    first, last = cal['rounds'][0].get('release_delay') or {}, cal.get('release_delay') or {}
    check([len(x) for x in delays] == [10, 10],
          f"throw calibrate on the ideal hand: every practice throw's release measured ({[len(x) for x in delays]})")
    if [len(x) for x in delays] == [10, 10]:
        every = delays[0] + delays[1]
        check(first.get('throws') == 10 and abs(first['mean_s'] - sum(delays[0]) / 10) < 1e-9
              and first['min_s'] == min(delays[0]) and first['max_s'] == max(delays[0])
              and abs(first['mean_s'] - 0.37) <= 0.002 and first['sd_s'] <= 0.002
              and cal['rounds'][0].get('release_delay_measured') == first,
              f"throw calibrate: round 1 measured the release delay on its 10 throws, and plans with it ({first})")
        check(last.get('throws') == 20 and abs(last['mean_s'] - sum(every) / 20) < 1e-9
              and cal.get('release_delay_measured') == last,
              f"throw calibrate: the model's release delay is measured on all 20 practice throws ({last})")
    base_delay = family[0].get('base_release_delay') if family else None
    check([r.get('families_replanned') for r in cal['rounds']] == [1, 0]
          and base_delay == {k: first.get(k) for k in ('mean_s', 'sd_s', 'min_s', 'max_s')}
          and 'planned again after round 1' in family[0]['made_with'] and family[0].get('planned_after_round') == 1
          and fams[0]['practice_throws'] == cal['rounds'][1]['calibration_throws'] <= len(rounds[1]),
          f"throw calibrate: the family's base planned again over round 1's measured delay for round 2, its "
          f"calibration fitted on round 2's throws alone ({[r.get('families_replanned') for r in cal['rounds']]}, "
          f"{base_delay}, {fams[0]['practice_throws'] if fams else None} throws)")
    check(plan['release_delay'] == {k: last.get(k) for k in ('mean_s', 'sd_s', 'min_s', 'max_s')}
          and "the release delay measured on 20 practice throws" in err,
          f"plan throw with the calibrated model: its measured delay ({plan.get('release_delay')})")
    # 3 practice throws are too few to measure it: the configuration's is kept, and plan throw uses that.
    check(free.get('release_delay', 'absent') is None and free.get('release_delay_measured', 'absent') is None
          and free['rounds'][0].get('families_replanned') == 0,
          f"throw calibrate with 3 practice throws: no measured release delay ({free.get('release_delay', 'absent')})")
    plan_free = json.load(open(os.path.join(d, 'plan-free-summary.json')))
    err_free = open(os.path.join(d, 'plan-free.err')).read()
    check(plan_free['release_delay'] == {'mean_s': 0.37, 'sd_s': 0.025, 'min_s': 0.32, 'max_s': 0.425}
          and "the release delay the configuration's" in err_free,
          f"plan throw without a measured delay: the configuration's ({plan_free.get('release_delay')})")
    # throw targets: 3 held-out targets inside the envelope, 1 cm or more from every practice target and each other.
    ts = json.load(open(os.path.join(d, 'targets-summary.json')))
    rows = open(os.path.join(d, 'unseen.csv')).read().splitlines()
    unseen = [t['xyz'] for t in ts['targets']]
    check(rows[0] == 'name,x,y,z' and len(rows) == 4 and [r.split(',')[0] for r in rows[1:]] == ['U01', 'U02', 'U03']
          and ts['avoided_practice_targets'] == len(practice),
          f"throw targets: 3 targets U01..U03 in the CSV, {len(practice)} practice targets avoided ({ts})")
    check(all(abs(float(r.split(',')[1]) - u[0]) < 1e-4 and abs(float(r.split(',')[3]) - u[2]) < 1e-4
              for r, u in zip(rows[1:], unseen)), "throw targets: the CSV holds the targets --json lists")
    near = min(math.hypot(u[0] - p['target']['xyz'][0], u[2] - p['target']['xyz'][2]) for u in unseen for p in practice)
    apart = min(math.hypot(a[0] - b[0], a[2] - b[2]) for i, a in enumerate(unseen) for b in unseen[i + 1:])
    check(near >= 0.01 and apart >= 0.01, f"throw targets: {near:.3f} m from the practice targets, {apart:.3f} m apart")
    check(all(inside(env['boundary'], u) for u in unseen), "throw targets: inside the envelope")
    crowded = open(os.path.join(d, 'crowded.err')).read()
    check(open(os.path.join(d, 'crowded.rc')).read().strip() == '1' and 'of 1000 targets fit' in crowded
          and not os.path.exists(os.path.join(d, 'crowded.csv')),
          f"throw targets: a draw that cannot fit is refused, nothing written ({crowded.strip()[:120]})")


def main():
    case, d = sys.argv[1], sys.argv[2]
    {'reach': case_reach, 'throw': case_throw, 'throw_primitive': case_throw_primitive}[case](d)
    if FAILURES:
        print(f"{len(FAILURES)} check(s) failed", file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
