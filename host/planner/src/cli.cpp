// `lancio plan reach|throw|bench`: load the model, plan, write PLAN + PLAN.json, print the summary.
#include <algorithm>
#include <cmath>
#include <fmt/format.h>
#include <fmt/ostream.h>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <ostream>
#include <sstream>

#include "lancio/host/planio.hpp"
#include "lancio/host/planner.hpp"

namespace lancio::planner {
namespace {

using json = nlohmann::json;
constexpr int kExitOk = 0, kExitRefused = 1, kExitUsage = 2;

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

std::array<bool, 7> parse_joints(const std::string& text) {
  std::array<bool, 7> on{};
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const long j = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || j < 0 || j > 6)
      throw Usage(fmt::format("--joints: '{}' is not a joint 0..6", item));
    on[static_cast<std::size_t>(j)] = true;
  }
  return on;
}

Vec3 parse3(const std::string& text, const std::string& what) {
  try {
    return host::parse_vector3(text, what);
  } catch (const host::ImportError& e) {
    throw Usage(e.what());
  }
}

// Fills the options shared by reach and throw; default_steps when neither --steps nor --horizon is given.
void common_from(const CliArgs& a, CommonOptions& o, int default_steps) {
  if (!a.config_path.empty()) o.limits = limits_from_config(a.config_path);
  if (a.steps > 0 && a.horizon_s > 0) throw Usage("give --steps or --horizon, not both");
  o.steps = a.steps > 0 ? a.steps
                        : (a.horizon_s > 0 ? static_cast<int>(std::lround(a.horizon_s / kDt)) : default_steps);
  o.beta = a.beta;
  o.algorithm = parse_algorithm(a.algorithm);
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

void write_outputs(const std::string& out_path, const plan::Plan& p, const std::string& summary) {
  if (out_path.empty()) throw Usage("--out is required");
  host::write_file(out_path, host::serialize_plan(p));
  const std::string side = summary + "\n";
  host::write_file(out_path + ".json", std::vector<std::uint8_t>(side.begin(), side.end()));
}

template <typename F>
int guarded(std::ostream& err, F&& f) {
  try {
    return f();
  } catch (const Usage& e) {
    err << "lancio: " << e.what() << "\n";
    return kExitUsage;
  } catch (const PlanRefused& e) {
    err << "lancio: refused: " << e.what() << "\n";
    return kExitRefused;
  } catch (const std::invalid_argument& e) {
    err << "lancio: " << e.what() << "\n";
    return kExitRefused;
  } catch (const std::runtime_error& e) {
    err << "lancio: " << e.what() << "\n";
    return kExitRefused;
  }
}

void print_warnings(const Solve& s, std::ostream& err) {
  for (const auto& w : s.warnings) err << "lancio: warning: " << w << "\n";
}

}  // namespace

int cli_plan_reach(const CliArgs& a, bool json_out, std::ostream& out, std::ostream& err) {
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
                 "{}: reach ({:.4f}, {:.4f}, {:.4f}) in {} steps ({:.2f} s): predicted final ({:.4f}, {:.4f}, {:.4f}), "
                 "error {:.2f} mm; {} {} variables, {} evaluations, {:.2f} s ({})\n",
                 a.out_path, r.target[0], r.target[1], r.target[2], K, static_cast<double>(K) * kDt, r.predicted(K - 1, 0),
                 r.predicted(K - 1, 1), r.predicted(K - 1, 2), r.predicted_error_m * 1e3, r.solve.algorithm,
                 r.solve.variables, r.solve.evaluations, r.solve.seconds, r.solve.nlopt_result);
    }
    return kExitOk;
  });
}

int cli_plan_throw(const CliArgs& a, bool json_out, std::ostream& out, std::ostream& err) {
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
      fmt::print(out,
                 "{}: throw to ({:.3f}, {:.3f}, {:.3f}): release step {} (hand open at step {}, ball expected to "
                 "leave at step {}) from ({:.3f}, {:.3f}, {:.3f}) at ({:.2f}, {:.2f}, {:.2f}) m/s; predicted landing "
                 "({:.3f}, {:.3f}, {:.3f}), miss {:.1f} mm; {:.2f} s ({})\n",
                 a.out_path, r.target[0], r.target[1], r.target[2], r.release_step,
                 r.release_step - static_cast<int>(std::lround(r.hand_open_lead_s / kDt)), r.leave_step,
                 r.release_point[0], r.release_point[1], r.release_point[2], r.release_velocity[0],
                 r.release_velocity[1], r.release_velocity[2], r.predicted_landing[0], r.predicted_landing[1],
                 r.predicted_landing[2], r.predicted_miss_m * 1e3, r.solve.seconds, r.solve.nlopt_result);
    }
    return kExitOk;
  });
}

int cli_plan_bench(const CliArgs& a, const std::string& targets_csv, const std::string& knots_list, bool json_out,
                   std::ostream& out, std::ostream& err) {
  return guarded(err, [&] {
    const auto m = load(a.model_path);
    // The ten targets of the thesis's Table 4.1 unless --targets (CSV name,x,y,z).
    std::vector<std::pair<std::string, Vec3>> targets = {
        {"SETUP", {0.1141, 0.5582, 0.2639}}, {"02", {0.1172, 0.5698, 0.2724}}, {"03", {0.1155, 0.5792, 0.2783}},
        {"04", {0.1212, 0.5846, 0.2806}},    {"05", {0.1024, 0.6130, 0.2991}}, {"06", {0.1300, 0.6322, 0.2893}},
        {"07", {0.0972, 0.6572, 0.3188}},    {"08", {0.1080, 0.6752, 0.3041}}, {"09", {0.1110, 0.6919, 0.3090}},
        {"10", {0.1284, 0.7003, 0.2972}}};
    if (!targets_csv.empty()) {
      targets.clear();
      std::ifstream f(targets_csv);
      if (!f) throw std::runtime_error(targets_csv + ": cannot open");
      std::string line;
      int n = 0;
      while (std::getline(f, line)) {
        ++n;
        if (line.empty() || line[0] == '#') continue;
        std::stringstream ss(line);
        std::string name, x, y, z;
        std::getline(ss, name, ',');
        std::getline(ss, x, ',');
        std::getline(ss, y, ',');
        std::getline(ss, z, ',');
        try {
          targets.push_back({name, {std::stod(x), std::stod(y), std::stod(z)}});
        } catch (const std::exception&) {
          if (targets.empty() && n == 1) continue;  // a header row
          throw std::runtime_error(fmt::format("{}:{}: expected name,x,y,z", targets_csv, n));
        }
      }
    }
    std::vector<int> knots;
    {
      std::stringstream ss(knots_list);
      std::string item;
      while (std::getline(ss, item, ',')) knots.push_back(std::stoi(item));
    }
    const std::vector<int> horizons = a.steps > 0 ? std::vector<int>{a.steps} : std::vector<int>{50, 100, 200};
    const std::vector<std::string> algorithms = {"slsqp", "ccsaq", "mma", "lbfgs"};
    json rows = json::array();
    CommonOptions base;
    if (!a.config_path.empty()) base.limits = limits_from_config(a.config_path);
    auto fm = ForwardModel::create(*m, base.limits.setup_palm);
    if (!json_out)
      fmt::print(out, "| steps | algorithm | knots | variables | median s | max s | median evals | reached (pred. <= 9 mm) | median pred. error mm |\n"
                      "|---|---|---|---|---|---|---|---|---|\n");
    for (int steps : horizons)
      for (int kn : knots)
        for (const auto& alg : algorithms) {
          std::vector<double> secs, evals, errs;
          int ok = 0, vars = 0;
          for (const auto& [name, xyz] : targets) {
            ReachOptions o;
            o.limits = base.limits;
            o.steps = steps;
            o.knots = kn;
            o.algorithm = parse_algorithm(alg);
            o.beta = a.beta;
            o.force = true;
            o.max_command_deg_s = a.max_command_deg_s;
            o.model_range_sigma = a.model_range_sigma;
            o.rest_ends = a.rest_ends;
            if (a.max_seconds > 0) o.max_seconds = a.max_seconds;
            o.max_palm_speed_m_s = a.max_palm_speed_m_s;
            if (a.max_evaluations > 0) o.max_evaluations = a.max_evaluations;
            o.target = xyz;
            const auto r = plan_reach(*fm, o);
            secs.push_back(r.solve.seconds);
            evals.push_back(r.solve.evaluations);
            errs.push_back(r.predicted_error_m * 1e3);
            vars = r.solve.variables;
            ok += r.predicted_error_m <= kSuccessToleranceM;
            if (!a.quiet)
              err << fmt::format("bench: {} steps, {} knots, {}, target {}: {:.3f} s, {} evaluations, {:.2f} mm\n",
                                 steps, kn, alg, name, r.solve.seconds, r.solve.evaluations,
                                 r.predicted_error_m * 1e3);
          }
          auto median = [](std::vector<double> v) {
            std::sort(v.begin(), v.end());
            const std::size_t n = v.size();
            return n == 0 ? 0.0 : (n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]));
          };
          const double max_s = secs.empty() ? 0 : *std::max_element(secs.begin(), secs.end());
          rows.push_back({{"steps", steps}, {"algorithm", alg}, {"knots", kn}, {"variables", vars},
                          {"median_s", median(secs)}, {"max_s", max_s}, {"median_evaluations", median(evals)},
                          {"reached", ok}, {"targets", targets.size()}, {"median_predicted_error_mm", median(errs)}});
          if (!json_out)
            fmt::print(out, "| {} | {} | {} | {} | {:.3f} | {:.3f} | {:.0f} | {}/{} | {:.2f} |\n", steps, alg,
                       kn == 0 ? std::string("per step") : std::to_string(kn), vars, median(secs), max_s,
                       median(evals), ok, targets.size(), median(errs));
          out.flush();
        }
    // Throw plan time: the five default floor targets (experiment throw's), 100 steps, each algorithm.
    const Vec3 sp = base.limits.setup_palm;
    const double dx[5] = {-0.1, -0.05, 0, 0.05, 0.1};
    json throw_rows = json::array();
    if (!json_out)
      fmt::print(out, "\n| throw | algorithm | knots | variables | median s | max s | median evals | median predicted miss mm |\n"
                      "|---|---|---|---|---|---|---|---|\n");
    for (int kn : knots)
      for (const auto& alg : algorithms) {
        std::vector<double> secs, evals, miss;
        int vars = 0;
        for (int i = 0; i < 5; ++i) {
          ThrowOptions o;
          o.limits = base.limits;
          o.knots = kn;
          o.algorithm = parse_algorithm(alg);
          o.beta = a.beta;
          o.force = true;
          o.max_command_deg_s = a.max_command_deg_s;
          o.model_range_sigma = a.model_range_sigma;
          o.max_palm_speed_m_s = a.max_palm_speed_m_s;
          if (a.max_seconds > 0) o.max_seconds = a.max_seconds;
          if (a.max_evaluations > 0) o.max_evaluations = a.max_evaluations;
          o.target = {sp[0] + dx[i], 0.0, sp[2] + 0.3 + 0.1 * i};
          const auto r = plan_throw(*fm, o);
          secs.push_back(r.solve.seconds);
          evals.push_back(r.solve.evaluations);
          miss.push_back(r.predicted_miss_m * 1e3);
          vars = r.solve.variables;
        }
        auto median = [](std::vector<double> v) {
          std::sort(v.begin(), v.end());
          return v.empty() ? 0.0 : (v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]));
        };
        const double max_s = *std::max_element(secs.begin(), secs.end());
        throw_rows.push_back({{"task", "throw"}, {"steps", 100}, {"algorithm", alg}, {"knots", kn}, {"variables", vars},
                              {"median_s", median(secs)}, {"max_s", max_s}, {"median_evaluations", median(evals)},
                              {"median_predicted_miss_mm", median(miss)}});
        if (!json_out)
          fmt::print(out, "| 100 steps | {} | {} | {} | {:.3f} | {:.3f} | {:.0f} | {:.1f} |\n", alg,
                     kn == 0 ? std::string("per step") : std::to_string(kn), vars, median(secs), max_s, median(evals),
                     median(miss));
        out.flush();
      }
    if (json_out) out << json{{"reach", rows}, {"throw", throw_rows}}.dump(2) << "\n";
    return kExitOk;
  });
}

}  // namespace lancio::planner
