// report.md and the summaries, rendered from the results alone (so a resumed or re-rendered report is the
// same).
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <set>

#include "lancio/host/experiment.hpp"

namespace lancio::experiment {

namespace {

using json = nlohmann::json;

const char* kCheck = "✓";
const char* kCross = "×";

std::optional<double> median(std::vector<double> v) {
  if (v.empty()) return std::nullopt;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
std::optional<double> maximum(const std::vector<double>& v) {
  if (v.empty()) return std::nullopt;
  return *std::max_element(v.begin(), v.end());
}
// The p-quantile (nearest rank), nullopt when empty.
std::optional<double> quantile(std::vector<double> v, double p) {
  if (v.empty()) return std::nullopt;
  std::sort(v.begin(), v.end());
  const auto k = static_cast<std::size_t>(std::ceil(p * static_cast<double>(v.size())));
  return v[std::min(v.size() - 1, k == 0 ? 0 : k - 1)];
}
int hits(const std::vector<double>& errors) {
  return static_cast<int>(
      std::count_if(errors.begin(), errors.end(), [](double e) { return e <= kThrowHitM; }));
}
std::string vel(const std::optional<Vec3>& v) {
  return v ? fmt::format("{:.2f}, {:.2f}, {:.2f}", (*v)[0], (*v)[1], (*v)[2]) : "–";
}
std::string mm(const std::optional<double>& m) {
  return m ? fmt::format("{:.1f}", *m * 1000.0) : "–";
}
std::string m4(double v) {
  return fmt::format("{:.4f}", v);
}
std::string xyz(const Vec3& v) {
  return fmt::format("{:.4f} | {:.4f} | {:.4f}", v[0], v[1], v[2]);
}
std::string xyz_or_dash(const std::optional<Vec3>& v) {
  return v ? xyz(*v) : "– | – | –";
}
std::string point(const Vec3& v) {
  return fmt::format("({:.4f}, {:.4f}, {:.4f})", v[0], v[1], v[2]);
}
double dist(const Vec3& a, const Vec3& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

const ModelInfo* model_of(const Results& r, const std::string& label) {
  for (const auto& m : r.models)
    if (m.label == label) return &m;
  return nullptr;
}
std::string kind_of(const Results& r, const std::string& label) {
  const ModelInfo* m = model_of(r, label);
  return m ? m->kind : "";
}
std::string upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

// The models that have runs of a task, in the order of Results::models (then any unknown label).
template <typename Run>
std::vector<std::string> labels_with_runs(const Results& r, const std::vector<Run>& runs) {
  std::vector<std::string> out;
  for (const auto& m : r.models)
    if (std::any_of(runs.begin(), runs.end(), [&](const Run& x) { return x.model == m.label; }))
      out.push_back(m.label);
  for (const auto& x : runs)
    if (std::find(out.begin(), out.end(), x.model) == out.end()) out.push_back(x.model);
  return out;
}

std::string settings_line(const std::map<std::string, std::string>& s) {
  std::string t;
  for (const auto& [k, v] : s) t += fmt::format("{}{} `{}`", t.empty() ? "" : ", ", k, v);
  return t;
}

// Why a run has no measurement, in a cell.
std::string outcome_text(const Executed& e) {
  if (e.outcome == "fault") return "fault: " + e.fault;
  return e.outcome;
}

struct ReachView {
  std::vector<ReachTarget> targets;                             // in the order of first appearance
  std::vector<int> horizons;                                    // ascending
  std::map<std::pair<std::string, int>, const ReachRun*> runs;  // (target name, steps) -> run
};
ReachView reach_view(const Results& r, const std::string& label) {
  ReachView v;
  std::set<int> h;
  for (const auto& run : r.reach) {
    if (run.model != label) continue;
    if (std::none_of(v.targets.begin(), v.targets.end(),
                     [&](const ReachTarget& t) { return t.name == run.target.name; }))
      v.targets.push_back(run.target);
    h.insert(run.steps);
    v.runs[{run.target.name, run.steps}] = &run;
  }
  v.horizons.assign(h.begin(), h.end());
  return v;
}

struct HorizonStats {
  int runs = 0, successes = 0;
  std::vector<double> errors, settled, planned;
};
HorizonStats stats_of(const ReachView& v, int steps) {
  HorizonStats s;
  for (const auto& t : v.targets) {
    const auto it = v.runs.find({t.name, steps});
    if (it == v.runs.end()) continue;
    const ReachRun& run = *it->second;
    ++s.runs;
    if (run.success) ++s.successes;
    if (run.error_m) s.errors.push_back(*run.error_m);
    if (run.settled_error_m) s.settled.push_back(*run.settled_error_m);
    s.planned.push_back(run.predicted_error_m);
  }
  return s;
}

std::string percent(int num, int den) {
  return den ? fmt::format("{}", static_cast<int>(std::lround(100.0 * num / den))) : "–";
}

// The throws of a model the planner would have planned without --force (no refusal recorded: in practice its
// expected miss within tolerance, as an experiment's targets lie inside the envelope; `lancio plan throw`
// refuses the others), and how many of them landed within 5 cm: the share a user who throws only where the
// planner agrees can expect.
struct Accepted {
  int throws = 0, hits = 0;
};
Accepted accepted_of(const Results& r, const std::string& label) {
  Accepted a;
  for (const auto& run : r.throws) {
    if (run.model != label || !run.planned.refused.empty()) continue;
    ++a.throws;
    if (run.landing_error_m && *run.landing_error_m <= kThrowHitM) ++a.hits;
  }
  return a;
}

// What the arm's measured motions allowed (ThrowRun::arm_within_5cm_share): over the throws whose palm was
// measured through the whole release window, the expected number within 5 cm had each been released at every
// instant of the delay distribution, and the median landing spread over it, measured and as planned.
struct ArmView {
  int throws = 0;
  double expected_hits = 0;
  std::vector<double> spreads, planned_spreads;
};
ArmView arm_of(const Results& r, const std::string& label) {
  ArmView a;
  for (const auto& run : r.throws) {
    if (run.model != label || !run.arm_within_5cm_share || !run.arm_landing_spread_m) continue;
    ++a.throws;
    a.expected_hits += *run.arm_within_5cm_share;
    a.spreads.push_back(*run.arm_landing_spread_m);
    if (run.planner == "primitive") a.planned_spreads.push_back(run.landing_spread_m);
  }
  return a;
}
std::string arm_text(const ArmView& a) {
  if (a.throws == 0) return "";
  return fmt::format(
      "Released at every instant of the release-delay distribution planned with (results.json "
      "models[].release_delay: measured by throw calibrate, or the configuration's [hand] release_delay_*), "
      "the arm's measured motions would have put "
      "{:.1f} of {} throws within 5 cm (landing spread over the delay: median {} mm measured, {} mm planned)",
      a.expected_hits, a.throws, mm(median(a.spreads)), mm(median(a.planned_spreads)));
}

void render_reach(const Results& r, const std::string& plots_dir, std::string& md) {
  md += "## Reach\n\n";
  md += fmt::format("Controller: {}.  \nSettings: {}.\n\n", r.reach_stack.empty() ? "–" : r.reach_stack,
                    settings_line(r.reach_settings));
  md +=
      "The reached point is the true palm (lancio-sim's TRUTH frames, read back from each run's CAN log) at "
      "the end "
      "of the plan's last step; where there were none (a real robot) lancio-rt's measured palm, as the "
      "`source` "
      "column says. Success: error ≤ 9 mm, the thesis's tolerance. *Settled*: the error 0.3 s after the "
      "plan. "
      "Rows labelled *thesis* are the thesis's results on the iCub (Tables 4.2–4.13) for the same target and "
      "horizon, with the thesis model of the same kind.\n\n";
  for (const auto& label : labels_with_runs(r, r.reach)) {
    const ModelInfo* m = model_of(r, label);
    const std::string kind = kind_of(r, label);
    const ReachView v = reach_view(r, label);
    md += fmt::format(
        "### {} ({})\n\n", label,
        m ? fmt::format("{} model `{}`, fingerprint `{:016x}`", upper(m->kind), m->file, m->fingerprint)
          : "unknown model");
    md += "Targets: ";
    for (std::size_t i = 0; i < v.targets.size(); ++i)
      md += fmt::format("{}{} = {} {}", i ? ", " : "", i + 1, v.targets[i].name, point(v.targets[i].xyz));
    md += ".\n\n";

    // Table 4.12 / 4.13 layout: rows = horizons, columns = targets, ✓/× at 9 mm, % success; the thesis's
    // beside.
    md += fmt::format("Success at 9 mm (laid out like Table {}):\n\n", kind == "lstm" ? "4.13" : "4.12");
    md += fmt::format("| {} |", upper(label));
    for (std::size_t i = 0; i < v.targets.size(); ++i) md += fmt::format(" {} |", i + 1);
    md += " % Succ |\n|---|";
    for (std::size_t i = 0; i < v.targets.size(); ++i) md += "---|";
    md += "---|\n";
    for (const int h : v.horizons) {
      md += fmt::format("| {} |", h);
      int ok = 0, n = 0;
      for (const auto& t : v.targets) {
        const auto it = v.runs.find({t.name, h});
        if (it == v.runs.end()) {
          md += " |";
          continue;
        }
        ++n;
        const ReachRun& run = *it->second;
        if (run.success) ++ok;
        md += fmt::format(" {} |", run.error_m ? (run.success ? kCheck : kCross) : "F");
      }
      md += fmt::format(" {} |\n", percent(ok, n));
      bool any = false;
      std::string row = fmt::format("| {} thesis |", h);
      ok = n = 0;
      for (const auto& t : v.targets) {
        // The thesis's cell where we have a run to compare with: its % is then over the same targets.
        const auto th = v.runs.count({t.name, h}) ? thesis_result(kind, t, h) : std::nullopt;
        if (!th) {
          row += " |";
          continue;
        }
        any = true;
        ++n;
        if (th->success) ++ok;
        row += fmt::format(" {} |", th->success ? kCheck : kCross);
      }
      if (any) md += row + fmt::format(" {} |\n", percent(ok, n));
    }
    md +=
        "\n✓ error ≤ 9 mm, × above, F no measurement (the run faulted or was refused: see the per-target "
        "table). "
        "The thesis's cells and % are for the targets run at that horizon.\n\n";

    // Error per horizon.
    md +=
        "| steps | runs | successes | success % | median error (mm) | max error (mm) | median settled (mm) | "
        "median "
        "planned (mm) | thesis median (mm) | thesis max (mm) |\n|---|---|---|---|---|---|---|---|---|---|\n";
    for (const int h : v.horizons) {
      const HorizonStats s = stats_of(v, h);
      std::vector<double> th;
      for (const auto& t : v.targets)
        if (v.runs.count({t.name, h}))
          if (const auto x = thesis_result(kind, t, h)) th.push_back(x->d_xyz);
      md += fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n", h, s.runs, s.successes,
                        percent(s.successes, s.runs), mm(median(s.errors)), mm(maximum(s.errors)),
                        mm(median(s.settled)), mm(median(s.planned)), mm(median(th)), mm(maximum(th)));
    }
    md += "\n";

    // Per target, like Tables 4.2-4.11.
    md +=
        "#### Per target (like Tables 4.2–4.11)\n\nIn the TARGET row dXYZ and dYZ are the target's distance "
        "from "
        "SETUP (Table 4.1's AmpMove columns); in the others the distance of the reached point from the "
        "target (m).\n\n";
    const Vec3 setup = thesis_targets().front().xyz;
    for (std::size_t i = 0; i < v.targets.size(); ++i) {
      const ReachTarget& t = v.targets[i];
      md += fmt::format("**{}: {}**\n\n", i + 1, t.name);
      md +=
          "| | STEP | X | Y | Z | dXYZ | dYZ | planned (mm) | settled (mm) | source | outcome | plots |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
      const double amp = dist(t.xyz, setup), amp_yz = std::hypot(t.xyz[1] - setup[1], t.xyz[2] - setup[2]);
      md += fmt::format("| TARGET | | {} | {} | {} | | | | | |\n", xyz(t.xyz), m4(amp), m4(amp_yz));
      for (const int h : v.horizons) {
        const auto it = v.runs.find({t.name, h});
        if (it != v.runs.end()) {
          const ReachRun& run = *it->second;
          std::string plots = "";
          if (!plots_dir.empty() && !run.trajectory.predicted.empty())
            plots = fmt::format("[palm]({0}/{1}-palm.svg) [diff]({0}/{1}-diff.svg)", plots_dir, run.id);
          md += fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n", upper(label), h,
                            xyz_or_dash(run.reached), run.error_m ? m4(*run.error_m) : "–",
                            run.error_yz_m ? m4(*run.error_yz_m) : "–", mm(run.predicted_error_m),
                            mm(run.settled_error_m), run.source.empty() ? "–" : run.source,
                            outcome_text(run.executed), plots);
        }
        if (const auto th = thesis_result(kind, t, h))
          md += fmt::format("| {} thesis | {} | {} | {} | {} | | | | | |\n", upper(kind), h, xyz(th->reached),
                            m4(th->d_xyz), m4(th->d_yz));
      }
      md += "\n";
      for (const int h : v.horizons) {
        const auto it = v.runs.find({t.name, h});
        if (it == v.runs.end()) continue;
        const ReachRun& run = *it->second;
        if (!run.planned.refused.empty())
          md += fmt::format("- {} steps: the planner would have refused it: {}\n", h, run.planned.refused);
        if (!run.executed.message.empty())
          md += fmt::format("- {} steps: {}: {}\n", h, outcome_text(run.executed), run.executed.message);
        if (!run.executed.fault.empty())
          md += fmt::format("- {} steps: lancio-rt fault {}: {}\n", h, run.executed.fault,
                            run.executed.fault_reason);
      }
      md += "\n";
    }
  }
}

void render_throw(const Results& r, const std::string& plots_dir, std::string& md) {
  md += "## Throw\n\n";
  md += fmt::format("Controller: {}.  \nSettings: {}.\n\n", r.throw_stack.empty() ? "–" : r.throw_stack,
                    settings_line(r.throw_settings));
  md +=
      "*Landing*: where the ball touched the floor (lancio-sim's BALL frame when its state became *landed*), "
      "read back from the run's CAN log; *error* = its distance to the target, a hit within 5 cm. *Expected "
      "miss*: the planner's, over the hand's release-delay distribution. *Delay*: from the start of the "
      "hand-open tick to the measured release (where the ball's parabola leaves the palm's path). *Velocity* "
      "(m/s): the palm's at the release instant, planned by the model / measured. *Model* and *timing*: the "
      "miss split into the model's error at the actual release instant (landing - the landing the model "
      "predicts for that instant) and what the release timing moved (that prediction - the planned "
      "landing).\n\n";
  for (const auto& label : labels_with_runs(r, r.throws)) {
    const ModelInfo* m = model_of(r, label);
    md += fmt::format(
        "### {} ({})\n\n", label,
        m ? fmt::format("{} model `{}`, fingerprint `{:016x}`", upper(m->kind), m->file, m->fingerprint)
          : "unknown model");
    md +=
        "| target | X, Y, Z | landing | error (mm) | planned landing | expected miss (mm) | lead (ticks) | "
        "delay (s) | velocity planned | velocity measured | model (mm) | timing (mm) | outcome | plots |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    std::vector<double> errors, vel_errors;
    std::string notes;
    int thrown = 0;
    for (const auto& run : r.throws) {
      if (run.model != label) continue;
      ++thrown;
      if (run.landing_error_m) errors.push_back(*run.landing_error_m);
      if (run.release_velocity_error_m_s) vel_errors.push_back(*run.release_velocity_error_m_s);
      std::string plots;
      if (!plots_dir.empty() && !run.trajectory.predicted.empty())
        plots = fmt::format("[views]({0}/{1}-throw.svg) [palm]({0}/{1}-palm.svg)", plots_dir, run.id);
      md += fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                        run.target.name, point(run.target.xyz), run.landing ? point(*run.landing) : "–",
                        mm(run.landing_error_m), point(run.predicted_landing),
                        mm(run.planner == "primitive" ? run.expected_miss_m : run.predicted_miss_m),
                        run.lead_ticks ? std::to_string(*run.lead_ticks) : "–",
                        run.release_delay_s ? fmt::format("{:.3f}", *run.release_delay_s) : "–",
                        vel(run.model_release_velocity), vel(run.palm_release_velocity),
                        mm(run.model_error_m), mm(run.timing_error_m), outcome_text(run.executed), plots);
      if (!run.planned.refused.empty())
        notes += fmt::format("- {}: the planner would have refused it: {}\n", run.target.name,
                             run.planned.refused);
      if (!run.executed.message.empty())
        notes +=
            fmt::format("- {}: {}: {}\n", run.target.name, outcome_text(run.executed), run.executed.message);
      if (!run.executed.fault.empty())
        notes += fmt::format("- {}: lancio-rt fault {}: {}\n", run.target.name, run.executed.fault,
                             run.executed.fault_reason);
    }
    const Accepted accepted = accepted_of(r, label);
    md += fmt::format(
        "\nLanding error over {} landings of {} throws: median {} mm, p90 {} mm, max {} mm; within 5 cm: {} "
        "({} % of the landings, {} % of the throws; {} of the {} throws the planner expected within its "
        "tolerance, {} %). "
        "Release velocity error (model at the release instant vs measured): median {} m/s.\n\n",
        errors.size(), thrown, mm(median(errors)), mm(quantile(errors, 0.9)), mm(maximum(errors)),
        hits(errors), percent(hits(errors), static_cast<int>(errors.size())), percent(hits(errors), thrown),
        accepted.hits, accepted.throws, percent(accepted.hits, accepted.throws),
        median(vel_errors) ? fmt::format("{:.3f}", *median(vel_errors)) : "–");
    if (const std::string t = arm_text(arm_of(r, label)); !t.empty())
      md += t + ": what the release timing allowed, against what landed.\n\n";
    if (!notes.empty()) md += notes + "\n";
  }
}

}  // namespace

std::string render_report(const Results& r, const std::string& plots_dir) {
  std::string md = "# lancio experiment report\n\n";
  md +=
      "Made by `lancio experiment` from `results.json` (every run, with its per-step trajectories). "
      "Positions in "
      "m (world frame, Y up), errors in mm unless marked.\n\n";
  if (!r.models.empty()) {
    md += "| model | kind | file | fingerprint |\n|---|---|---|---|\n";
    for (const auto& m : r.models)
      md += fmt::format("| {} | {} | `{}` | `{:016x}` |\n", m.label, m.kind, m.file, m.fingerprint);
    md += "\n";
  }
  if (!r.reach.empty()) render_reach(r, plots_dir, md);
  if (!r.throws.empty()) render_throw(r, plots_dir, md);
  if (r.reach.empty() && r.throws.empty()) md += "No runs yet.\n";
  return md;
}

std::string summary_json(const Results& r, std::string_view task) {
  json j;
  j["task"] = std::string(task);
  j["models"] = json::array();
  auto nullable = [](const std::optional<double>& v) { return v ? json(*v) : json(nullptr); };
  if (task == "reach") {
    for (const auto& label : labels_with_runs(r, r.reach)) {
      const ReachView v = reach_view(r, label);
      json m = {{"model", label}, {"kind", kind_of(r, label)}, {"horizons", json::array()}};
      for (const int h : v.horizons) {
        const HorizonStats s = stats_of(v, h);
        m["horizons"].push_back(
            {{"steps", h},
             {"runs", s.runs},
             {"successes", s.successes},
             {"success_rate", s.runs ? json(static_cast<double>(s.successes) / s.runs) : json(nullptr)},
             {"median_error_m", nullable(median(s.errors))},
             {"max_error_m", nullable(maximum(s.errors))}});
      }
      j["models"].push_back(m);
    }
  } else {
    for (const auto& label : labels_with_runs(r, r.throws)) {
      json m = {{"model", label}, {"kind", kind_of(r, label)}, {"targets", json::array()}};
      std::vector<double> errors;
      for (const auto& run : r.throws) {
        if (run.model != label) continue;
        if (run.landing_error_m) errors.push_back(*run.landing_error_m);
        m["targets"].push_back(
            {{"target", run.target.name},
             {"outcome", run.executed.outcome},
             {"fault", run.executed.fault.empty() ? json(nullptr) : json(run.executed.fault)},
             {"landing", run.landing ? json::array({(*run.landing)[0], (*run.landing)[1], (*run.landing)[2]})
                                     : json(nullptr)},
             {"landing_error_m", nullable(run.landing_error_m)},
             {"predicted_miss_m", run.predicted_miss_m},
             {"expected_miss_m", run.expected_miss_m},
             {"release_delay_s", nullable(run.release_delay_s)},
             {"model_error_m", nullable(run.model_error_m)},
             {"timing_error_m", nullable(run.timing_error_m)},
             {"release_velocity_error_m_s", nullable(run.release_velocity_error_m_s)},
             {"landing_spread_m", run.landing_spread_m},
             {"arm_landing_spread_m", nullable(run.arm_landing_spread_m)},
             {"arm_within_5cm_share", nullable(run.arm_within_5cm_share)},
             {"lead_ticks", run.lead_ticks ? json(*run.lead_ticks) : json(nullptr)},
             {"delay_ticks", run.delay_ticks ? json(*run.delay_ticks) : json(nullptr)}});
      }
      m["landings"] = errors.size();
      m["median_landing_error_m"] = nullable(median(errors));
      m["p90_landing_error_m"] = nullable(quantile(errors, 0.9));
      m["max_landing_error_m"] = nullable(maximum(errors));
      m["within_5cm"] = hits(errors);
      m["within_5cm_share"] =
          errors.empty() ? json(nullptr) : json(hits(errors) / static_cast<double>(errors.size()));
      // A throw stopped before it landed (a fault) is a miss here, not left out.
      m["throws"] = m["targets"].size();
      m["within_5cm_of_throws_share"] = m["targets"].empty()
                                            ? json(nullptr)
                                            : json(hits(errors) / static_cast<double>(m["targets"].size()));
      const Accepted a = accepted_of(r, label);
      m["accepted_throws"] = a.throws;
      m["within_5cm_of_accepted_share"] =
          a.throws == 0 ? json(nullptr) : json(a.hits / static_cast<double>(a.throws));
      const ArmView arm = arm_of(r, label);
      m["arm_measured_throws"] = arm.throws;
      m["arm_within_5cm_expected"] = arm.throws == 0 ? json(nullptr) : json(arm.expected_hits);
      m["median_arm_landing_spread_m"] = nullable(median(arm.spreads));
      m["median_planned_landing_spread_m"] = nullable(median(arm.planned_spreads));
      j["models"].push_back(m);
    }
  }
  return j.dump(2) + "\n";
}

std::string summary_text(const Results& r, std::string_view task) {
  std::string s;
  if (task == "reach") {
    s += fmt::format("{:<10} {:>6} {:>5} {:>14} {:>12} {:>10}\n", "model", "steps", "runs", "success",
                     "median mm", "max mm");
    for (const auto& label : labels_with_runs(r, r.reach)) {
      const ReachView v = reach_view(r, label);
      for (const int h : v.horizons) {
        const HorizonStats st = stats_of(v, h);
        s += fmt::format("{:<10} {:>6} {:>5} {:>14} {:>12} {:>10}\n", label, h, st.runs,
                         fmt::format("{} ({} %)", st.successes, percent(st.successes, st.runs)),
                         mm(median(st.errors)), mm(maximum(st.errors)));
      }
    }
  } else {
    s += fmt::format("{:<10} {:<8} {:>18} {:>14} {:>10} {:>10} {:>10}  {}\n", "model", "target",
                     "landing error mm", "expected mm", "delay s", "model mm", "timing mm", "outcome");
    for (const auto& run : r.throws)
      s += fmt::format("{:<10} {:<8} {:>18} {:>14} {:>10} {:>10} {:>10}  {}\n", run.model, run.target.name,
                       mm(run.landing_error_m),
                       mm(run.planner == "primitive" ? run.expected_miss_m : run.predicted_miss_m),
                       run.release_delay_s ? fmt::format("{:.3f}", *run.release_delay_s) : "–",
                       mm(run.model_error_m), mm(run.timing_error_m), outcome_text(run.executed));
    for (const auto& label : labels_with_runs(r, r.throws)) {
      std::vector<double> e;
      int thrown = 0;
      for (const auto& run : r.throws) {
        if (run.model != label) continue;
        ++thrown;
        if (run.landing_error_m) e.push_back(*run.landing_error_m);
      }
      const Accepted a = accepted_of(r, label);
      s += fmt::format(
          "{}: {} landings of {} throws, median {} mm, p90 {} mm, max {} mm, within 5 cm {} ({} % of the "
          "throws); of the {} the planner expected within its tolerance, {} ({} %)\n",
          label, e.size(), thrown, mm(median(e)), mm(quantile(e, 0.9)), mm(maximum(e)), hits(e),
          percent(hits(e), thrown), a.throws, a.hits, percent(a.hits, a.throws));
      if (const std::string t = arm_text(arm_of(r, label)); !t.empty()) s += "  " + t + "\n";
    }
  }
  return s;
}

}  // namespace lancio::experiment
