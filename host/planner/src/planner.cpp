// plan_reach / plan_throw: NLopt over the knot (or per-step) commands, the refusals, the plan files.
#include <fmt/format.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <nlopt.hpp>
#include <ostream>

#include "costs.hpp"
#include "lancio/common/quote.hpp"
#include "lancio/config/rt_config_file.hpp"

namespace lancio::planner {
namespace {

using json = nlohmann::json;

constexpr double kObjectiveScale = 1e4;

double default_beta(model::Kind kind) {
  return kind == model::Kind::lstm ? 0.001 : 0.005;
}

void check_common(const CommonOptions& o, const Vec3& target) {
  if (o.steps < 2 || o.steps > plan::kMaxSteps)
    throw PlanRefused(
        fmt::format("steps: {} is outside 2..{} (the plan format's bound)", o.steps, plan::kMaxSteps));
  if (o.knots < 0 || o.knots == 1)
    throw PlanRefused(fmt::format("knots: {} (0 = one variable per step, or at least 2)", o.knots));
  if (std::none_of(o.joints.begin(), o.joints.end(), [](bool b) { return b; }))
    throw PlanRefused("joints: no joint to plan");
  for (double v : target)
    if (!std::isfinite(v)) throw PlanRefused("target: not a finite point");
  for (int j = 0; j < robot::kArmJoints; ++j)
    if (!(o.limits.max_command[static_cast<std::size_t>(j)] > 0))
      throw PlanRefused(fmt::format("max_command[{}]: must be > 0", j));
  if (o.max_evaluations < 1) throw PlanRefused("max_evaluations: must be >= 1");
}

nlopt::algorithm nlopt_of(Algorithm a) {
  switch (a) {
    case Algorithm::slsqp:
      return nlopt::LD_SLSQP;
    case Algorithm::ccsaq:
      return nlopt::LD_CCSAQ;
    case Algorithm::mma:
      return nlopt::LD_MMA;
    case Algorithm::lbfgs:
      return nlopt::LD_LBFGS;
  }
  return nlopt::LD_SLSQP;
}

}  // namespace

std::string nlopt_result_name(int code) {
  const auto r = static_cast<nlopt::result>(code);
  switch (r) {
    case nlopt::SUCCESS:
      return "SUCCESS";
    case nlopt::STOPVAL_REACHED:
      return "STOPVAL_REACHED";
    case nlopt::FTOL_REACHED:
      return "FTOL_REACHED";
    case nlopt::XTOL_REACHED:
      return "XTOL_REACHED";
    case nlopt::MAXEVAL_REACHED:
      return "MAXEVAL_REACHED";
    case nlopt::MAXTIME_REACHED:
      return "MAXTIME_REACHED";
    case nlopt::ROUNDOFF_LIMITED:
      return "ROUNDOFF_LIMITED";
    case nlopt::FORCED_STOP:
      return "FORCED_STOP";
    default:
      return fmt::format("NLOPT_{}", static_cast<int>(r));
  }
}

namespace {

struct Run {
  std::vector<double> x;
  Solve solve;
};

// Minimises the objective from x = 0 (the arm at rest) within the command bounds. The best point seen is kept
// (NLopt returns it; on a roundoff stop or an exception from the library we keep our own copy).
Run optimise(PlanObjective& obj, const CommonOptions& o, const std::string& what) {
  const int n = obj.variables();
  Run run;
  run.x.assign(static_cast<std::size_t>(n), 0.0);
  std::vector<double> lo(static_cast<std::size_t>(n)), hi(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    hi[static_cast<std::size_t>(i)] = obj.parametrisation().bound_of_variable(i);
    lo[static_cast<std::size_t>(i)] = -hi[static_cast<std::size_t>(i)];
  }
  nlopt::opt opt(nlopt_of(o.algorithm), static_cast<unsigned>(n));
  opt.set_lower_bounds(lo);
  opt.set_upper_bounds(hi);
  opt.set_maxeval(o.max_evaluations);
  opt.set_ftol_rel(o.ftol_rel);
  opt.set_xtol_rel(o.xtol_rel);
  opt.set_maxtime(o.max_seconds);
  struct Ctx {
    PlanObjective* obj;
    std::ostream* progress;
    std::string what;
    double best = std::numeric_limits<double>::infinity();
    std::vector<double> best_x;
  } ctx{&obj, o.progress, what, std::numeric_limits<double>::infinity(), run.x};
  opt.set_min_objective(
      [](unsigned, const double* x, double* grad, void* data) -> double {
        auto& c = *static_cast<Ctx*>(data);
        std::vector<double> xv(x, x + c.obj->variables()), g;
        const double f = c.obj->evaluate(xv, grad ? &g : nullptr);
        // NLopt sees the cost in cm^2 (x 1e4): the same optimum, but SLSQP's line search and the relative
        // tolerances behave better than on m^2 values of 1e-4..1e-6.
        if (grad) std::transform(g.begin(), g.end(), grad, [](double v) { return v * kObjectiveScale; });
        if (f < c.best) c.best = f, c.best_x = xv;
        if (c.progress && c.obj->evaluations() % 50 == 0)
          *c.progress << fmt::format("{}: evaluation {}, cost {:.6g}, task {:.3g}\n", c.what,
                                     c.obj->evaluations(), f, c.obj->last_parts().task);
        return f * kObjectiveScale;
      },
      &ctx);
  const auto t0 = std::chrono::steady_clock::now();
  double f = 0;
  try {
    const nlopt::result r = opt.optimize(run.x, f);
    run.solve.nlopt_result = nlopt_result_name(static_cast<int>(r));
  } catch (const nlopt::roundoff_limited&) {
    run.solve.nlopt_result = "ROUNDOFF_LIMITED";
  } catch (
      const std::runtime_error& e) {  // nlopt's generic failure (e.g. SLSQP's "more than iter iterations")
    run.solve.nlopt_result = std::string("FAILURE: ") + e.what();
  }
  if (ctx.best < std::numeric_limits<double>::infinity()) run.x = ctx.best_x;
  run.solve.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  run.solve.evaluations = obj.evaluations();
  run.solve.variables = n;
  run.solve.algorithm = to_string(o.algorithm);
  run.solve.cost = obj.evaluate(run.x, nullptr);  // also refreshes last_parts() at the returned point
  run.solve.smoothness = obj.last_parts().smoothness;
  if (obj.last_parts().zone > 1e-9)
    run.solve.warnings.push_back(
        fmt::format("the predicted palm leaves the safety zone minus {:.3f} m (penalty {:.3g})",
                    o.limits.zone_margin_m, obj.last_parts().zone));
  if (obj.last_parts().speed > 1e-9)
    run.solve.warnings.push_back(fmt::format("the predicted palm is faster than {:.2f} m/s (penalty {:.3g})",
                                             o.max_palm_speed_m_s, obj.last_parts().speed));
  if (obj.last_parts().joint > 1e-9)
    run.solve.warnings.push_back(fmt::format(
        "a joint's integrated command nears its soft limit (penalty {:.3g})", obj.last_parts().joint));
  return run;
}

Vec3 row3(const RowMatrix& Y, Eigen::Index k) {
  return {Y(k, 0), Y(k, 1), Y(k, 2)};
}
double dist(const Vec3& a, const Vec3& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}
std::string vec_text(const Vec3& v) {
  return fmt::format("({:.4f}, {:.4f}, {:.4f})", v[0], v[1], v[2]);
}

std::array<double, 3> arr(const Vec3& v) {
  return v;
}

}  // namespace

void refuse_or_warn(bool force, const std::string& message, Solve& solve) {
  if (!force) throw PlanRefused(message);
  solve.warnings.push_back(message + " (planned anyway: --force)");
}

json solve_json(const Solve& s) {
  return {{"algorithm", s.algorithm},       {"variables", s.variables}, {"evaluations", s.evaluations},
          {"seconds", s.seconds},           {"cost", s.cost},           {"smoothness_rad_s", s.smoothness},
          {"nlopt_result", s.nlopt_result}, {"warnings", s.warnings}};
}

Vec7 command_bounds(const ForwardModel& model, const CommonOptions& o) {
  Vec7 b = o.limits.max_command;
  for (std::size_t j = 0; j < robot::kArmJoints; ++j) {
    if (o.max_command_deg_s > 0) b[j] = std::min(b[j], o.max_command_deg_s);
    if (o.model_range_sigma > 0) {
      const auto& n = model.input_normalisation();
      b[j] = std::min(b[j], std::abs(n.offset[j]) + o.model_range_sigma * n.scale[j]);
    }
  }
  return b;
}

Algorithm parse_algorithm(const std::string& name) {
  if (name == "slsqp") return Algorithm::slsqp;
  if (name == "ccsaq") return Algorithm::ccsaq;
  if (name == "mma") return Algorithm::mma;
  if (name == "lbfgs") return Algorithm::lbfgs;
  throw PlanRefused("algorithm: " + quote_user_text(name) + " is not one of slsqp, ccsaq, mma, lbfgs");
}

std::string to_string(Algorithm a) {
  switch (a) {
    case Algorithm::slsqp:
      return "slsqp";
    case Algorithm::ccsaq:
      return "ccsaq";
    case Algorithm::mma:
      return "mma";
    case Algorithm::lbfgs:
      return "lbfgs";
  }
  return "?";
}

std::unique_ptr<Objective> reach_objective(ForwardModel& model, const ReachOptions& o) {
  check_common(o, o.target);
  return std::make_unique<ReachObjective>(model, o, o.beta >= 0 ? o.beta : default_beta(model.kind()),
                                          command_bounds(model, o));
}

std::unique_ptr<Objective> throw_objective(ForwardModel& model, const ThrowOptions& o) {
  check_common(o, o.target);
  auto obj = std::make_unique<ThrowObjective>(model, o, o.beta >= 0 ? o.beta : default_beta(model.kind()),
                                              command_bounds(model, o));
  if (obj->last_leave_step() < obj->first_leave_step())
    throw PlanRefused(fmt::format(
        "steps: {} leave no release window: the ball leaves {:.2f} s after the hand-open command, which goes "
        "{:.2f} s before the release step; use at least {} steps",
        o.steps, o.hand_open_delay_s, o.hand_open_lead_s, obj->first_leave_step() + obj->shift_steps() + 1));
  if (!(o.hand_open_lead_s >= o.hand_open_delay_s))
    throw PlanRefused(fmt::format("lead: {:.3f} s is shorter than the hand's opening delay {:.3f} s",
                                  o.hand_open_lead_s, o.hand_open_delay_s));
  return obj;
}

ReachResult plan_reach(ForwardModel& model, const ReachOptions& o) {
  ReachResult r;
  auto base = reach_objective(model, o);
  auto& obj = static_cast<ReachObjective&>(*base);
  r.target = o.target;
  r.beta = o.beta >= 0 ? o.beta : default_beta(model.kind());
  Solve pre;
  if (o.target[1] < o.limits.zone_y_min || o.target[1] > o.limits.zone_y_max)
    refuse_or_warn(o.force,
                   fmt::format("target {}: Y = {:.4f} m is outside the safety zone Y in [{:.2f}, {:.2f}] m",
                               vec_text(o.target), o.target[1], o.limits.zone_y_min, o.limits.zone_y_max),
                   pre);
  Run run = optimise(obj, o, "reach");
  r.solve = std::move(run.solve);
  r.solve.warnings.insert(r.solve.warnings.begin(), pre.warnings.begin(), pre.warnings.end());
  r.commands = obj.commands_of(run.x);
  r.predicted = model.predict(r.commands);
  r.predicted_error_m = dist(row3(r.predicted, r.predicted.rows() - 1), o.target);
  if (r.predicted_error_m > o.tolerance_m)
    refuse_or_warn(
        o.force,
        fmt::format("target {}: the model cannot reach it in {} steps: predicted final error {:.1f} mm "
                    "> tolerance {:.1f} mm",
                    vec_text(o.target), o.steps, r.predicted_error_m * 1e3, o.tolerance_m * 1e3),
        r.solve);
  return r;
}

ThrowResult plan_throw(ForwardModel& model, const ThrowOptions& o) {
  ThrowResult r;
  auto base = throw_objective(model, o);
  auto& obj = static_cast<ThrowObjective&>(*base);
  r.target = o.target;
  r.beta = o.beta >= 0 ? o.beta : default_beta(model.kind());
  r.hand_open_lead_s = o.hand_open_lead_s;
  Run run = optimise(obj, o, "throw");
  r.solve = std::move(run.solve);
  r.commands = obj.commands_of(run.x);
  r.predicted = model.predict(r.commands);
  const auto best = obj.best_step(r.predicted);
  r.leave_step = best.step;
  r.release_step = best.step + obj.shift_steps();
  r.release_point = best.b;
  r.release_velocity = best.v;
  r.flight_time_s = best.t;
  r.predicted_miss_m = std::sqrt(best.d2);
  // Where the parabola comes down through the target's height (the later root).
  const double a = -o.gravity / 2, bq = best.v[1], c = best.b[1] - o.target[1];
  const double disc = bq * bq - 4 * a * c;
  const double t_land = disc >= 0 ? (-bq - std::sqrt(disc)) / (2 * a) : best.t;
  for (int i = 0; i < 3; ++i) {
    const auto is = static_cast<std::size_t>(i);
    r.predicted_landing[is] = best.b[is] + best.v[is] * t_land + (i == 1 ? a * t_land * t_land : 0.0);
  }
  if (r.predicted_miss_m > o.tolerance_m)
    refuse_or_warn(
        o.force,
        fmt::format("target {}: no throw within the commands' bounds reaches it: the best parabola "
                    "passes {:.1f} mm from it (tolerance {:.1f} mm)",
                    vec_text(o.target), r.predicted_miss_m * 1e3, o.tolerance_m * 1e3),
        r.solve);
  return r;
}

std::unique_ptr<plan::Plan> plan_of(const RowMatrix& U, const RowMatrix& Y, const Vec3& target,
                                    std::uint64_t fingerprint) {
  auto p = std::make_unique<plan::Plan>();
  p->dt_us = 10000;
  p->steps = static_cast<std::uint16_t>(U.rows());
  p->modes.fill(plan::JointMode::velocity);
  for (Eigen::Index k = 0; k < U.rows(); ++k) {
    for (int j = 0; j < robot::kArmJoints; ++j)
      p->commands[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)] = U(k, j);
    for (int a = 0; a < 3; ++a)
      p->predicted_palm[static_cast<std::size_t>(k)][static_cast<std::size_t>(a)] = Y(k, a);
  }
  p->target = target;
  p->model_fingerprint = fingerprint;
  return p;
}

std::unique_ptr<plan::Plan> to_plan(const ReachResult& r, std::uint64_t fp) {
  return plan_of(r.commands, r.predicted, r.target, fp);
}

std::unique_ptr<plan::Plan> to_plan(const ThrowResult& r, std::uint64_t fp) {
  auto p = plan_of(r.commands, r.predicted, r.target, fp);
  p->release_step = r.release_step;
  p->hand_open_lead_us = static_cast<std::uint32_t>(std::lround(r.hand_open_lead_s * 1e6));
  return p;
}

std::string to_json(const ReachResult& r) {
  const Eigen::Index K = r.predicted.rows();
  json j = {{"task", "reach"},
            {"steps", K},
            {"horizon_s", static_cast<double>(K) * kDt},
            {"target", arr(r.target)},
            {"predicted_final", K > 0 ? json(arr(row3(r.predicted, K - 1))) : json(nullptr)},
            {"predicted_error_m", r.predicted_error_m},
            {"beta", r.beta},
            {"max_abs_command_deg_s", r.commands.size() ? r.commands.cwiseAbs().maxCoeff() : 0.0},
            {"solve", solve_json(r.solve)}};
  return j.dump(2);
}

std::string to_json(const ThrowResult& r) {
  json j = {
      {"task", "throw"},
      {"steps", r.predicted.rows()},
      {"target", arr(r.target)},
      {"leave_step", r.leave_step},
      {"release_step", r.release_step},
      {"hand_open_lead_s", r.hand_open_lead_s},
      {"hand_open_step", r.release_step - static_cast<int>(std::lround(r.hand_open_lead_s / kDt))},
      {"release_point", arr(r.release_point)},
      {"release_velocity", arr(r.release_velocity)},
      {"release_speed_m_s", std::hypot(r.release_velocity[0], r.release_velocity[1], r.release_velocity[2])},
      {"flight_time_s", r.flight_time_s},
      {"predicted_landing", arr(r.predicted_landing)},
      {"predicted_miss_m", r.predicted_miss_m},
      {"beta", r.beta},
      {"max_abs_command_deg_s", r.commands.size() ? r.commands.cwiseAbs().maxCoeff() : 0.0},
      {"solve", solve_json(r.solve)}};
  return j.dump(2);
}

Limits limits_from_config(const std::string& path) {
  config::RtConfigFile file;
  try {
    file = config::load(path);  // lancio-rt's own loader and validation: what it would refuse, we refuse
  } catch (const config::ConfigError& e) {
    throw PlanRefused(std::string("config ") + e.what());
  }
  const rt::RtConfig& c = file.controller;
  Limits lim;
  lim.max_command = c.max_velocity_deg_s;
  lim.setup_deg = c.setup_deg;
  lim.soft_min_deg = c.soft_min_deg;
  lim.soft_max_deg = c.soft_max_deg;
  lim.setup_palm = c.setup_palm;
  lim.zone_y_min = c.zone_y_min;
  lim.zone_y_max = c.zone_y_max;
  lim.release_delay = {c.release_delay_mean_s, c.release_delay_sd_s, c.release_delay_min_s,
                       c.release_delay_max_s};
  return lim;
}

}  // namespace lancio::planner
