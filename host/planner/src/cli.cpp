// `lancio plan reach|throw|bench`: load the model, plan, write PLAN + PLAN.json, print the summary.
#include <fmt/format.h>
#include <fmt/ostream.h>
#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <sstream>

#include "lancio/common/quote.hpp"
#include "lancio/host/planio.hpp"
#include "lancio/host/planner.hpp"

namespace lancio::planner {
robot::PerArmJoint<bool> parse_joint_list(const std::string& text, const std::string& option) {
  robot::PerArmJoint<bool> on{};
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const long j = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || j < 0 || j > 6)
      throw std::invalid_argument(fmt::format("{}: {} is not a joint 0..6", option, quote_user_text(item)));
    on[static_cast<std::size_t>(j)] = true;
  }
  return on;
}

namespace {

using json = nlohmann::json;
using host::ExitCode;

struct Usage : std::runtime_error {
  using std::runtime_error::runtime_error;
};

std::unique_ptr<model::Model> load(const std::string& path) {
  if (path.empty()) throw Usage("--model is required");
  const auto bytes = host::read_file(path);
  auto m = std::make_unique<model::Model>();
  model::ModelError e;
  if (!model::parse(bytes, *m, e))
    throw std::runtime_error(fmt::format("{}: not a model file: {} {}", path, e.field, e.reason));
  return m;
}

robot::PerArmJoint<bool> parse_joints(const std::string& text) {
  try {
    return parse_joint_list(text, "--joints");
  } catch (const std::invalid_argument& e) {
    throw Usage(e.what());
  }
}

Vec3 parse3(const std::string& text, const std::string& what) {
  try {
    return host::parse_vector3(text, what);
  } catch (const host::ImportError& e) {
    throw Usage(e.what());
  }
}

// The tuning options every planning command shares (not the horizon, the algorithm or the limits).
void apply_tuning(const CliArgs& a, CommonOptions& o) {
  o.beta = a.beta;
  if (a.knots >= 0) o.knots = a.knots;
  o.joints = parse_joints(a.joints);
  o.max_command_deg_s = a.max_command_deg_s;
  o.model_range_sigma = a.model_range_sigma;
  o.rest_ends = a.rest_ends;
  if (a.max_seconds > 0) o.max_seconds = a.max_seconds;
  o.max_palm_speed_m_s = a.max_palm_speed_m_s;
  if (a.max_evaluations > 0) o.max_evaluations = a.max_evaluations;
  o.force = a.force;
}

// Fills the options of reach and throw; default_steps when neither --steps nor --horizon is given.
void common_from(const CliArgs& a, CommonOptions& o, int default_steps) {
  if (!a.config_path.empty()) o.limits = limits_from_config(a.config_path);
  if (a.steps > 0 && a.horizon_s > 0) throw Usage("give --steps or --horizon, not both");
  o.steps = a.steps > 0
                ? a.steps
                : (a.horizon_s > 0 ? static_cast<int>(std::lround(a.horizon_s / kDt)) : default_steps);
  o.algorithm = parse_algorithm(a.algorithm);
  apply_tuning(a, o);
}

std::vector<int> parse_knots_list(const std::string& text) {
  std::vector<int> knots;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const long k = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || k < 0 || k == 1 || k > plan::kMaxSteps)
      throw Usage(fmt::format("--knots-list: {} is not 0 (per step) or a knot count of at least 2",
                              quote_user_text(item)));
    knots.push_back(static_cast<int>(k));
  }
  if (knots.empty()) throw Usage("--knots-list: empty");
  return knots;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n == 0 ? 0.0 : (n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]));
}

// Wall time, evaluations and the planner's own error over one row of the benchmark.
struct BenchRow {
  std::vector<double> seconds, evaluations, error_mm;
  int variables = 0, reached = 0;
  void add(const Solve& s, double error_m) {
    seconds.push_back(s.seconds);
    evaluations.push_back(s.evaluations);
    error_mm.push_back(error_m * 1e3);
    variables = s.variables;
    reached += error_m <= kSuccessToleranceM;
  }
  double max_seconds() const {
    return seconds.empty() ? 0 : *std::max_element(seconds.begin(), seconds.end());
  }
};

std::string knots_text(int k) {
  return k == 0 ? std::string("per step") : std::to_string(k);
}

void write_outputs(const std::string& out_path, const plan::Plan& p, const std::string& summary) {
  if (out_path.empty()) throw Usage("--out is required");
  host::write_file(out_path, host::serialize_plan(p));
  const std::string side = summary + "\n";
  host::write_file(out_path + ".json", std::vector<std::uint8_t>(side.begin(), side.end()));
}

template <typename F>
ExitCode guarded(std::ostream& err, F&& f) {
  try {
    return f();
  } catch (const Usage& e) {
    err << "lancio: " << e.what() << "\n";
    return ExitCode::usage;
  } catch (const PlanRefused& e) {
    err << "lancio: refused: " << e.what() << "\n";
    return ExitCode::refused;
  } catch (const std::invalid_argument& e) {
    err << "lancio: " << e.what() << "\n";
    return ExitCode::refused;
  } catch (const std::runtime_error& e) {
    err << "lancio: " << e.what() << "\n";
    return ExitCode::refused;
  }
}

void print_warnings(const Solve& s, std::ostream& err) {
  for (const auto& w : s.warnings) err << "lancio: warning: " << w << "\n";
}

}  // namespace

host::ExitCode cli_plan_reach(const CliArgs& a, bool json_out, std::ostream& out, std::ostream& err) {
  return guarded(err, [&] {
    const auto m = load(a.model_path);
    ReachOptions o;
    common_from(a, o, 100);
    if (a.target.empty()) throw Usage("--target is required");
    o.target = parse3(a.target, "--target");
    if (a.tolerance_m > 0) o.tolerance_m = a.tolerance_m;
    if (!a.quiet) o.progress = &err;
    auto fm = ForwardModel::create(*m, o.limits.setup_palm);
    const ReachResult r = plan_reach(*fm, o);
    const std::string summary = to_json(r);
    write_outputs(a.out_path, *to_plan(r, fm->fingerprint()), summary);
    print_warnings(r.solve, err);
    if (json_out) {
      out << summary << "\n";
    } else {
      const auto K = r.predicted.rows();
      fmt::print(out,
                 "{}: reach ({:.4f}, {:.4f}, {:.4f}) in {} steps ({:.2f} s): predicted final ({:.4f}, "
                 "{:.4f}, {:.4f}), "
                 "error {:.2f} mm; {} {} variables, {} evaluations, {:.2f} s ({})\n",
                 a.out_path, r.target[0], r.target[1], r.target[2], K, static_cast<double>(K) * kDt,
                 r.predicted(K - 1, 0), r.predicted(K - 1, 1), r.predicted(K - 1, 2),
                 r.predicted_error_m * 1e3, r.solve.algorithm, r.solve.variables, r.solve.evaluations,
                 r.solve.seconds, r.solve.nlopt_result);
    }
    return ExitCode::ok;
  });
}

namespace {
// The knot planner (the thesis's formulation): `lancio plan throw --planner knots`.
host::ExitCode cli_plan_throw_knots(const CliArgs& a, bool json_out, std::ostream& out, std::ostream& err) {
  return guarded(err, [&] {
    const auto m = load(a.model_path);
    ThrowOptions o;
    common_from(a, o, 100);
    if (a.target.empty()) throw Usage("--target is required");
    o.target = parse3(a.target, "--target");
    if (!a.ball_offset.empty()) o.ball_offset = parse3(a.ball_offset, "--ball-offset");
    o.hand_open_lead_s = a.lead_s;
    o.hand_open_delay_s = a.delay_s;
    if (a.tolerance_m > 0) o.tolerance_m = a.tolerance_m;
    if (!a.quiet) o.progress = &err;
    auto fm = ForwardModel::create(*m, o.limits.setup_palm);
    const ThrowResult r = plan_throw(*fm, o);
    const std::string summary = to_json(r);
    write_outputs(a.out_path, *to_plan(r, fm->fingerprint()), summary);
    print_warnings(r.solve, err);
    if (json_out) {
      out << summary << "\n";
    } else {
      fmt::print(
          out,
          "{}: throw to ({:.3f}, {:.3f}, {:.3f}): release step {} (hand open at step {}, ball expected to "
          "leave at step {}) from ({:.3f}, {:.3f}, {:.3f}) at ({:.2f}, {:.2f}, {:.2f}) m/s; predicted "
          "landing "
          "({:.3f}, {:.3f}, {:.3f}), miss {:.1f} mm; {:.2f} s ({})\n",
          a.out_path, r.target[0], r.target[1], r.target[2], r.release_step,
          r.release_step - static_cast<int>(std::lround(r.hand_open_lead_s / kDt)), r.leave_step,
          r.release_point[0], r.release_point[1], r.release_point[2], r.release_velocity[0],
          r.release_velocity[1], r.release_velocity[2], r.predicted_landing[0], r.predicted_landing[1],
          r.predicted_landing[2], r.predicted_miss_m * 1e3, r.solve.seconds, r.solve.nlopt_result);
    }
    return ExitCode::ok;
  });
}

}  // namespace

host::ExitCode cli_plan_throw(const CliArgs& a, bool json_out, std::ostream& out, std::ostream& err) {
  if (a.planner == "knots") return cli_plan_throw_knots(a, json_out, out, err);
  return guarded(err, [&] {
    if (a.planner != "primitive")
      throw Usage("--planner: primitive or knots, not " + quote_user_text(a.planner));
    if (a.model_path.empty()) throw Usage("--model is required");
    if (a.target.empty()) throw Usage("--target is required");
    const ModelFile mf = read_model_file(a.model_path);
    Limits limits;
    if (!a.config_path.empty()) limits = limits_from_config(a.config_path);
    // The release delay throw calibrate measured, when the model carries one, over the configuration's.
    std::string delay_from;
    limits = with_release_delay(limits, mf.release_delay, &delay_from);
    std::optional<throwing::EnvelopeFile> env;
    if (!a.envelope_path.empty()) {
      try {
        env = throwing::read_envelope(a.envelope_path);
      } catch (const std::invalid_argument& e) {
        throw PlanRefused(e.what());
      }
    } else if (mf.envelope) {
      env = mf.envelope;  // stored by lancio throw calibrate
    }
    const Vec3 target = parse3(a.target, "--target");
    auto fm = ForwardModel::create(*mf.model, limits.setup_palm);
    ThrowGuessOptions g;
    g.seed = a.guess_seed;
    std::string source;
    const throwing::Calibration* cal = !mf.calibration ? nullptr : &*mf.calibration;
    g.calibrate = !a.no_calibration;
    // The model's throw families (lancio throw calibrate) unless a guess is given: that one is planned
    // freely.
    const auto* families = a.primitive_path.empty() && !mf.families.empty() ? &mf.families : nullptr;
    PrimitiveThrowOptions o =
        primitive_throw_options(*fm, target, limits, env ? &*env : nullptr, cal, g, &source, families);
    if (!a.primitive_path.empty()) {
      try {
        const auto bytes = host::read_file(a.primitive_path);
        o.initial = throwing::primitive_from_json(std::string(bytes.begin(), bytes.end()));
        source = "--primitive " + a.primitive_path;
      } catch (const std::invalid_argument& e) {
        throw PlanRefused(fmt::format("{}: {}", a.primitive_path, e.what()));
      }
    }
    auto adjust = [&a](PrimitiveThrowOptions& to) {
      if (a.tolerance_m > 0) to.tolerance_m = a.tolerance_m;
      if (a.max_evaluations > 0) to.max_evaluations = a.max_evaluations;
      if (a.max_seconds > 0) to.max_seconds = a.max_seconds;
      to.hand_open_lead_s = a.lead_s;
      to.force = a.force;
    };
    adjust(o);
    // With the model's families: planned from the nearest family's base, with its calibration.
    const PrimitiveThrowResult r = families != nullptr
                                       ? plan_throw_from_families(*fm, target, limits, env ? &*env : nullptr,
                                                                  cal, g, *families, adjust, &source, &o)
                                       : plan_throw_primitive(*fm, o);
    if (!a.quiet)
      err << fmt::format("plan throw: started from {}{}; the release delay {}\n", source,
                         o.calibration != nullptr ? "; with the model's calibration" : "", delay_from);
    const std::string summary = to_json(r);
    write_outputs(a.out_path, *to_plan(r, fm->fingerprint()), summary);
    print_warnings(r.solve, err);
    if (json_out) {
      out << summary << "\n";
    } else {
      fmt::print(
          out,
          "{}: throw to ({:.3f}, {:.3f}, {:.3f}): hand open at step {}, release step {}; ball from ({:.3f}, "
          "{:.3f}, {:.3f}) at ({:.2f}, {:.2f}, {:.2f}) m/s (mean delay); predicted landing ({:.3f}, {:.3f}, "
          "{:.3f}); expected miss over the release delay {:.1f} mm (spread {:.1f} mm){}; {:.2f} s\n",
          a.out_path, r.target[0], r.target[1], r.target[2], r.primitive.hand_open_step, r.release_step,
          r.release_point[0], r.release_point[1], r.release_point[2], r.release_velocity[0],
          r.release_velocity[1], r.release_velocity[2], r.predicted_landing[0], r.predicted_landing[1],
          r.predicted_landing[2], r.expected_miss_m * 1e3, r.landing_spread_m * 1e3,
          r.calibrated ? ", calibrated" : "", r.solve.seconds);
    }
    return ExitCode::ok;
  });
}

host::ExitCode cli_plan_bench(const CliArgs& a, const std::vector<NamedPoint>& reach_targets,
                              const std::vector<NamedPoint>& throw_targets, const std::string& knots_list,
                              bool json_out, std::ostream& out, std::ostream& err) {
  return guarded(err, [&] {
    const auto m = load(a.model_path);
    const std::vector<int> knots = parse_knots_list(knots_list);
    const std::vector<int> horizons =
        a.steps > 0 ? std::vector<int>{a.steps} : std::vector<int>{50, 100, 200};
    const std::vector<std::string> algorithms = {"slsqp", "ccsaq", "mma", "lbfgs"};
    Limits limits;
    if (!a.config_path.empty()) limits = limits_from_config(a.config_path);
    auto fm = ForwardModel::create(*m, limits.setup_palm);
    // One row's options: the command line's tuning, then the row's horizon, parametrisation and algorithm.
    auto options_for = [&](CommonOptions& o, int steps, int kn, const std::string& alg) {
      o.limits = limits;
      apply_tuning(a, o);
      o.steps = steps;
      o.knots = kn;
      o.algorithm = parse_algorithm(alg);
      o.force = true;  // a benchmark times every target, reachable or not
    };

    json rows = json::array();
    if (!json_out)
      fmt::print(out,
                 "| steps | algorithm | knots | variables | median s | max s | median evals | reached (pred. "
                 "<= 9 mm) | median pred. error mm |\n"
                 "|---|---|---|---|---|---|---|---|---|\n");
    for (int steps : horizons)
      for (int kn : knots)
        for (const auto& alg : algorithms) {
          BenchRow row;
          for (const auto& t : reach_targets) {
            ReachOptions o;
            options_for(o, steps, kn, alg);
            o.target = t.xyz;
            const auto r = plan_reach(*fm, o);
            row.add(r.solve, r.predicted_error_m);
            if (!a.quiet)
              err << fmt::format(
                  "bench: {} steps, {} knots, {}, target {}: {:.3f} s, {} evaluations, {:.2f} mm\n", steps,
                  kn, alg, t.name, r.solve.seconds, r.solve.evaluations, r.predicted_error_m * 1e3);
          }
          rows.push_back({{"steps", steps},
                          {"algorithm", alg},
                          {"knots", kn},
                          {"variables", row.variables},
                          {"median_s", median(row.seconds)},
                          {"max_s", row.max_seconds()},
                          {"median_evaluations", median(row.evaluations)},
                          {"reached", row.reached},
                          {"targets", reach_targets.size()},
                          {"median_predicted_error_mm", median(row.error_mm)}});
          if (!json_out)
            fmt::print(out, "| {} | {} | {} | {} | {:.3f} | {:.3f} | {:.0f} | {}/{} | {:.2f} |\n", steps, alg,
                       knots_text(kn), row.variables, median(row.seconds), row.max_seconds(),
                       median(row.evaluations), row.reached, reach_targets.size(), median(row.error_mm));
          out.flush();
        }

    // Throw plan time at 100 steps (the throw experiment's default horizon), each algorithm and
    // parametrisation.
    json throw_rows = json::array();
    if (!json_out && !throw_targets.empty())
      fmt::print(out,
                 "\n| throw | algorithm | knots | variables | median s | max s | median evals | median "
                 "predicted miss mm |\n"
                 "|---|---|---|---|---|---|---|---|\n");
    for (int kn : knots)
      for (const auto& alg : algorithms) {
        if (throw_targets.empty()) break;
        BenchRow row;
        for (const auto& t : throw_targets) {
          ThrowOptions o;
          options_for(o, 100, kn, alg);
          o.target = t.xyz;
          const auto r = plan_throw(*fm, o);
          row.add(r.solve, r.predicted_miss_m);
        }
        throw_rows.push_back({{"task", "throw"},
                              {"steps", 100},
                              {"algorithm", alg},
                              {"knots", kn},
                              {"variables", row.variables},
                              {"median_s", median(row.seconds)},
                              {"max_s", row.max_seconds()},
                              {"median_evaluations", median(row.evaluations)},
                              {"median_predicted_miss_mm", median(row.error_mm)}});
        if (!json_out)
          fmt::print(out, "| 100 steps | {} | {} | {} | {:.3f} | {:.3f} | {:.0f} | {:.1f} |\n", alg,
                     knots_text(kn), row.variables, median(row.seconds), row.max_seconds(),
                     median(row.evaluations), median(row.error_mm));
        out.flush();
      }
    if (json_out) out << json{{"reach", rows}, {"throw", throw_rows}}.dump(2) << "\n";
    return ExitCode::ok;
  });
}

}  // namespace lancio::planner
