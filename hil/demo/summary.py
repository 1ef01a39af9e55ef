#!/usr/bin/env python3
"""`make demo`'s last stage: out/demo/report.md (the stages' figures, then the reach and throw experiments'
reports with their tables and plots) and a one-screen summary on stdout. Reads only what the stages wrote.
Args: OUT TRIALS AMPLITUDE FREQ PROFILE TOTAL_SECONDS STAGE_TIMES."""
import json
import os
import re
import sys

out, trials, amplitude, freq, profile, total_s, stage_times = sys.argv[1:8]


def load(name):
    with open(os.path.join(out, name)) as f:
        return json.load(f)


def mm(v):
    return "n/a" if v is None else f"{v * 1e3:.1f}"


info = load("babble-info.json")
evals = {k: load(f"eval-{k}.json") for k in ("narx", "lstm")}
reach = load("reach-summary.json")
throw = load("throw-summary.json")

lines = []
lines.append(f"lancio demo on lancio-sim ({profile}): {total_s} s wall ({stage_times})")
note = "" if int(trials) >= 500 else f" (fewer than the thesis's 500, to fit the 15-minute budget)"
lines.append(f"babbling: {trials} trials{note}, amplitude {amplitude} deg/s, {freq.replace(',', '-')} Hz: "
             f"{info['kept']} kept, {info['discarded']} discarded")
for kind, e in evals.items():
    fr = e["free_run"]
    lines.append(f"{kind.upper():5} held-out free run, mean palm error: "
                 + ", ".join(f"{w} {fr[w]['pooled']['mean_mm']:.1f} mm" for w in ("0.5s", "1s", "2s") if w in fr))
reach_open = load("reach-open-summary.json") if os.path.exists(os.path.join(out, "reach-open-summary.json")) else None


def reach_cells(m):
    cells = []
    for h in m["horizons"]:
        rate = "n/a" if h["success_rate"] is None else f"{h['success_rate'] * 100:.0f} %"
        cells.append(f"{h['steps']} steps {h['successes']}/{h['runs']} ({rate}, median {mm(h['median_error_m'])} mm, "
                     f"max {mm(h['max_error_m'])} mm)")
    return "; ".join(cells)


lines.append("reach, corrected online by lancio-rt (success = final palm error <= 9 mm, from TRUTH frames):")
for m in reach["models"]:
    lines.append(f"  {m['kind'].upper():5} " + reach_cells(m))
if reach_open:
    lines.append("reach, open loop (--compensation off, as the thesis ran them):")
    for m in reach_open["models"]:
        lines.append(f"  {m['kind'].upper():5} " + reach_cells(m))
tinfo = load("throws-info.json")
nfir = load("eval-nfir.json")
env = load("envelope-summary.json")
cal = load("calibrate-summary.json") if os.path.exists(os.path.join(out, "calibrate-summary.json")) else None
lines.append(f"throw babbling: {tinfo['kept']} trials kept, {tinfo['discarded']} discarded; NFIR held-out free run "
             + ", ".join(f"{w} {nfir['free_run'][w]['pooled']['mean_mm']:.1f} mm" for w in ("0.5s", "1s") if w in nfir["free_run"]))
if env.get("ahead_m"):
    lines.append(f"envelope: {env['landed']} of {env['throws']} sweep throws landed, {env['ahead_m'][0]:.2f} .. "
                 f"{env['ahead_m'][1]:.2f} m ahead of the setup palm")
if cal and cal.get("families"):
    fams = cal["families"]
    total = sum(f["practice_throws"] for f in fams)
    lines.append(f"calibration: {len(fams)} throw families, {total} practice throws in {len(cal['rounds'])} rounds; per family, "
                 "rms miss by the model alone -> held out (leave one out):")
    for f in fams:
        held = "no calibration" if f["chosen"] == "none" or f["rms_held_out_m"] is None else \
            f"{f['chosen']} {f['rms_held_out_m'] * 1e3:.0f} mm"
        alone = "-" if f["rms_model_m"] is None else f"{f['rms_model_m'] * 1e3:.0f} mm"
        lines.append(f"  family {f['family']} at X {f['centre'][0]:.2f}, Z {f['centre'][2]:.2f} m: {f['practice_throws']} throws, "
                     f"{alone} -> {held}")
    lines.append("throw (landing error of the ball, from BALL frames; throw.lncm, each target with its family's calibration):")
elif cal:
    c = cal["calibration"]
    chosen = cal.get("chosen", "linear")
    kept = "no calibration kept (none beat the model alone)" if chosen == "none" else f"the {chosen} calibration kept"
    lines.append(f"calibration: {c['throws']} practice throws, rms miss {c['rms_before_m'] * 1e3:.0f} mm by the model "
                 f"alone, {c['rms_after_m'] * 1e3:.0f} mm held out (leave one out): {kept}")
    how = "the model alone, no calibration kept" if chosen == "none" else f"with the {chosen} calibration"
    lines.append(f"throw (landing error of the ball, from BALL frames; throw.lncm, {how}):")
else:
    lines.append("throw (landing error of the ball, from BALL frames; nfir.lncm, NOT calibrated: the calibration failed)")
for m in throw["models"]:
    # A throw lancio-rt stopped (e.g. on model_deviation) still lands somewhere: say so beside its error.
    cells = [(f"{t['target']} {mm(t['landing_error_m'])} mm" if t.get("landing_error_m") is not None
              else f"{t['target']} no landing")
             + (f" (stopped: {t['fault']})" if t.get("fault") not in (None, "", "none") else "")
             for t in m["targets"]]
    # Every target counts: a throw that was stopped before it landed is a miss, not left out.
    lines.append(f"  {m['kind'].upper():5} " + ", ".join(cells) + f"  (median of the {m.get('landings', 0)} landings "
                 f"{mm(m['median_landing_error_m'])} mm; within 5 cm: {m.get('within_5cm', 0)} of "
                 f"{len(m['targets'])} targets)")
lines.append(f"report: {os.path.join(out, 'report.md')}")
summary = "\n".join(lines)


def section(sub):
    """A sub-report with its relative links (plots) rebased onto out/demo."""
    path = os.path.join(out, sub, "report.md")
    if not os.path.exists(path):
        return f"\n_{sub}/report.md is missing._\n"
    with open(path) as f:
        text = f.read()
    text = re.sub(r"\]\((?!https?:|/)([^)]+)\)", lambda m: f"]({sub}/{m.group(1)})", text)
    return re.sub(r"^#", "##", text, flags=re.M)


with open(os.path.join(out, "report.md"), "w") as f:
    f.write("# lancio demo report\n\n```\n" + summary + "\n```\n\n")
    f.write("Datasets, models, plans and logs are in this directory for reuse: babble.lncd (train.lncd / test.lncd), "
            "narx.lncm, lstm.lncm, reach/ (corrected online), reach-open/ (open loop); throws.lncd, nfir.lncm, envelope/, calibrate/, throw.lncm (the model it throws with, "
            "its calibration and envelope inside) and throw/ (results.json, plans/, runs/ with the CAN logs, plots/).\n")
    f.write(section("reach"))
    f.write(section("reach-open"))
    f.write(section("throw"))
print(summary)
