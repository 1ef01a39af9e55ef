// plan_throw_primitive: a throw primitive (lancio::throwing) optimised through the learned model for the
// expected landing miss over the hand's release-delay distribution (planner.hpp "Throws by primitive").
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <nlopt.hpp>
#include <ostream>

#include <fmt/format.h>

#include "costs.hpp"

namespace lancio::planner {
namespace {

using throwing::Primitive;
constexpr double kObjectiveScale = 1e4;  // NLopt sees cm^2

// The task part for a fixed hand-open step: sum_i w_i |landing_i - target|^2 in X and Z (with the
// calibration's correction), landing_i from the palm at h dt + delay_i. Adds its gradient into dY.
struct LandingCost {
  const PrimitiveThrowOptions* o;
  std::vector<std::pair<double, double>> nodes;
  Vec3 y0{};

  struct Detail {
    double cost = 0;
    Vec3 nominal_p{}, nominal_v{}, nominal_landing{};  // at the mean delay
    double flight_s = 0;
    double spread_m = 0;  // sd of the landing over the delay distribution
  };

  double evaluate(const RowMatrix& Y, int hand_open_step, RowMatrix* dY, Detail* detail) const {
    double cost = 0;
    double mx = 0, mz = 0, m2 = 0;
    const double dt = kDt;
    for (const auto& [delay, weight] : nodes) {
      const double t = hand_open_step * dt + delay;
      const throwing::PalmAt s = throwing::palm_at(Y, y0, t, dt);
      const throwing::Landing l = throwing::land(s.p, s.v, o->target[1]);
      Eigen::Matrix<double, 2, 6> jc = Eigen::Matrix<double, 2, 6>::Zero();
      throwing::Vec2 corr{0, 0};
      if (o->calibration != nullptr && !o->calibration->empty())
        corr = o->calibration->correction(s.p, s.v, &jc);
      const double ex = l.point[0] + corr[0] - o->target[0];
      const double ez = l.point[2] + corr[1] - o->target[2];
      cost += weight * (ex * ex + ez * ez);
      mx += weight * (l.point[0] + corr[0]);
      mz += weight * (l.point[2] + corr[1]);
      m2 += weight * ((l.point[0] + corr[0]) * (l.point[0] + corr[0]) +
                      (l.point[2] + corr[1]) * (l.point[2] + corr[1]));
      if (dY) {
        // d cost / d (p, v) = 2 w (ex, ez) . (d landing_xz / d (p, v) + d corr / d (p, v))
        Eigen::Matrix<double, 1, 6> g =
            2 * weight * (ex * (l.jacobian.row(0) + jc.row(0)) + ez * (l.jacobian.row(2) + jc.row(1)));
        for (int i = 0; i < 3; ++i) {
          if (s.index[static_cast<std::size_t>(i)] < 0) continue;  // y0 is fixed
          for (int a = 0; a < 3; ++a)
            (*dY)(s.index[static_cast<std::size_t>(i)], a) +=
                g[a] * s.wp[static_cast<std::size_t>(i)] + g[3 + a] * s.wv[static_cast<std::size_t>(i)];
        }
      }
    }
    if (detail) {
      detail->cost = cost;
      const throwing::PalmAt s = throwing::palm_at(Y, y0, hand_open_step * dt + o->delay.mean_s, dt);
      const throwing::Landing l = throwing::land(s.p, s.v, o->target[1]);
      throwing::Vec2 corr{0, 0};
      if (o->calibration != nullptr && !o->calibration->empty()) corr = o->calibration->correction(s.p, s.v);
      detail->nominal_p = s.p;
      detail->nominal_v = s.v;
      detail->nominal_landing = {l.point[0] + corr[0], l.point[1], l.point[2] + corr[1]};
      detail->flight_s = l.flight_s;
      detail->spread_m = std::sqrt(std::max(0.0, m2 - mx * mx - mz * mz));
    }
    return cost;
  }
};

class PrimitiveObjective {
 public:
  PrimitiveObjective(ForwardModel& model, const PrimitiveThrowOptions& o)
      : model_(model), o_(o), base_(o.initial), runup_(o.initial.runup_basis()) {
    for (int i = 0; i < o.initial.shapes(); ++i) bursts_.push_back(o.initial.burst_basis(i));
    for (int j = 0; j < 7; ++j)
      if (o.joints[static_cast<std::size_t>(j)]) joints_.push_back(j);
    x0_ = x_of(o.initial);
    cost_.o = &o_;
    cost_.nodes = o.delay.nodes(o.delay_nodes);
    cost_.y0 = o.limits.setup_palm;
  }
  int variables() const { return static_cast<int>(joints_.size() * (1 + bursts_.size())); }
  // x = (run-up of the planned joints, then each burst shape's peaks of the planned joints); the other joints
  // keep the initial primitive's.
  Primitive primitive_of(const std::vector<double>& x, int hand_open_step) const {
    Primitive p = base_;
    const std::size_t n = joints_.size();
    for (std::size_t i = 0; i < n; ++i) {
      const auto j = static_cast<std::size_t>(joints_[i]);
      p.runup_deg[j] = x[i];
      for (std::size_t s = 0; s < bursts_.size(); ++s) p.burst[s][j] = x[(1 + s) * n + i];
    }
    p.hand_open_step = hand_open_step;
    return p;
  }
  std::vector<double> x_of(const Primitive& p) const {
    std::vector<double> x(static_cast<std::size_t>(variables()));
    const std::size_t n = joints_.size();
    for (std::size_t i = 0; i < n; ++i) {
      const auto j = static_cast<std::size_t>(joints_[i]);
      x[i] = p.runup_deg[j];
      for (std::size_t s = 0; s < bursts_.size(); ++s) x[(1 + s) * n + i] = p.burst[s][j];
    }
    return x;
  }
  void bounds(std::vector<double>& lo, std::vector<double>& hi) const {
    const std::size_t n = joints_.size();
    lo.resize(static_cast<std::size_t>(variables()));
    hi.resize(static_cast<std::size_t>(variables()));
    for (std::size_t i = 0; i < n; ++i) {
      const auto j = static_cast<std::size_t>(joints_[i]);
      // Run-up: within max_runup_deg and inside the soft limits minus the margin (from the setup posture).
      lo[i] = std::max(-o_.max_runup_deg,
                       o_.limits.soft_min_deg[j] + o_.limits.joint_margin_deg - o_.limits.setup_deg[j]);
      hi[i] = std::min(o_.max_runup_deg,
                       o_.limits.soft_max_deg[j] - o_.limits.joint_margin_deg - o_.limits.setup_deg[j]);
      if (lo[i] > hi[i]) lo[i] = hi[i] = 0;
      if (!o_.plan_runup) lo[i] = hi[i] = std::clamp(o_.initial.runup_deg[j], lo[i], hi[i]);
      // Each shape within the bound; where shapes overlap their sum may exceed it: the speed penalty of
      // evaluate() keeps the sum inside, and fit_speeds() makes sure of it after the optimisation (lancio-rt
      // refuses a plan above the limit).
      const double b = std::min(o_.max_burst_deg_s[j], o_.limits.max_command[j]);
      for (std::size_t s = 0; s < bursts_.size(); ++s) {
        lo[(1 + s) * n + i] = -b;
        hi[(1 + s) * n + i] = b;
      }
    }
  }

  double evaluate(const std::vector<double>& x, int hand_open_step, std::vector<double>* grad,
                  LandingCost::Detail* detail = nullptr, RowMatrix* Y_out = nullptr) {
    const Primitive p = primitive_of(x, hand_open_step);
    const RowMatrix U = p.commands();
    double task = 0, zone = 0;
    // The residual is constant in the parameters: the gradient w.r.t. the corrected path is the model's.
    RowMatrix corrected;
    const TrajectoryLoss loss = [&](const RowMatrix& Y, RowMatrix& dY) {
      const RowMatrix* seen = &Y;
      if (o_.path_residual != nullptr) {
        corrected = Y;
        o_.path_residual->add_to(corrected);
        seen = &corrected;
      }
      task = cost_.evaluate(*seen, hand_open_step, grad ? &dY : nullptr, detail);
      zone = zone_penalty(*seen, o_.limits, dY);
      return task + zone;
    };
    RowMatrix dU_model, dU_joint, Y;
    const double model_part = model_.loss_and_gradient(U, loss, grad ? &dU_model : nullptr, &Y);
    double joint = joint_penalty(U, o_.limits, grad ? &dU_joint : nullptr);
    // The summed commands above a joint's speed limit: (excess / 100 deg/s)^2, in m^2 like the miss (10 deg/s
    // over costs as much as a 10 cm miss).
    for (Eigen::Index k = 0; k < U.rows(); ++k)
      for (int j = 0; j < 7; ++j) {
        const double lim = o_.limits.max_command[static_cast<std::size_t>(j)];
        const double e = std::abs(U(k, j)) - lim;
        if (e <= 0) continue;
        joint += (e / 100.0) * (e / 100.0);
        if (grad) dU_joint(k, j) += 2 * e / 1e4 * (U(k, j) > 0 ? 1.0 : -1.0);
      }
    last_zone_ = zone;
    last_joint_ = joint;
    last_task_ = task;
    if (grad) {
      const RowMatrix dU = dU_model + dU_joint;
      const std::size_t n = joints_.size();
      grad->assign(x.size(), 0.0);
      for (std::size_t i = 0; i < n; ++i) {
        (*grad)[i] = dU.col(joints_[i]).dot(runup_);
        for (std::size_t s = 0; s < bursts_.size(); ++s)
          (*grad)[(1 + s) * n + i] = dU.col(joints_[i]).dot(bursts_[s]);
      }
    }
    // Regularisation toward the guess (planner.hpp).
    double reg = 0;
    const std::size_t n = joints_.size();
    for (std::size_t i = 0; i < x.size(); ++i) {
      const double scale = i < n ? 10.0 : 50.0;
      const double d = (x[i] - x0_[i]) / scale;
      reg += o_.regularisation * d * d;
      if (grad) (*grad)[i] += 2 * o_.regularisation * d / scale;
    }
    last_reg_ = reg;
    if (Y_out) {
      *Y_out = Y;
      if (o_.path_residual != nullptr) o_.path_residual->add_to(*Y_out);
    }
    ++evaluations_;
    return model_part + joint + reg;
  }
  double last_zone() const { return last_zone_; }
  double last_joint() const { return last_joint_; }
  double last_task() const { return last_task_; }
  double last_regularisation() const { return last_reg_; }
  int evaluations() const { return evaluations_; }
  const PrimitiveThrowOptions& options() const { return o_; }
  const std::vector<int>& joints() const { return joints_; }

 private:
  ForwardModel& model_;
  PrimitiveThrowOptions o_;
  Primitive base_;
  Eigen::VectorXd runup_;
  std::vector<Eigen::VectorXd> bursts_;
  std::vector<int> joints_;
  std::vector<double> x0_;
  LandingCost cost_;
  double last_zone_ = 0, last_joint_ = 0, last_task_ = 0, last_reg_ = 0;
  int evaluations_ = 0;
};

// Scales a joint's burst (or run-up) down where the summed commands still exceed its speed limit after the
// optimisation, so lancio-rt never refuses the plan for it; says so in the warnings.
void fit_speeds(PrimitiveObjective& obj, std::vector<double>& x, int hand_open_step, Solve& solve) {
  const Primitive p = obj.primitive_of(x, hand_open_step);
  const RowMatrix U = p.commands();
  const auto& lim = obj.options().limits.max_command;
  const std::vector<int>& joints = obj.joints();
  const std::size_t n = joints.size();
  for (std::size_t i = 0; i < n; ++i) {
    const int j = joints[i];
    double runup = 0, burst = 0;
    for (Eigen::Index k = 0; k < U.rows(); ++k)
      (k < p.burst_start() ? runup : burst) =
          std::max(k < p.burst_start() ? runup : burst, std::abs(U(k, j)));
    const double l = lim[static_cast<std::size_t>(j)] * (1 - 1e-6);
    if (runup > l) x[i] *= l / runup;
    if (burst > l)
      for (std::size_t s = 1; (s + 1) * n <= x.size() && s * n + i < x.size(); ++s) x[s * n + i] *= l / burst;
    if (runup > l || burst > l)
      solve.warnings.push_back(
          fmt::format("joint {}: its commands reached {:.1f} deg/s; scaled to the limit {:.0f} deg/s", j,
                      std::max(runup, burst), lim[static_cast<std::size_t>(j)]));
  }
}

struct Attempt {
  std::vector<double> x;
  int hand_open_step = 0;
  double cost = std::numeric_limits<double>::infinity();
  std::string result;
};

Attempt optimise_at(PrimitiveObjective& obj, std::vector<double> x0, int h, int max_evaluations,
                    double max_seconds) {
  std::vector<double> lo, hi;
  obj.bounds(lo, hi);
  for (std::size_t i = 0; i < x0.size(); ++i) x0[i] = std::clamp(x0[i], lo[i], hi[i]);
  nlopt::opt opt(nlopt::LD_LBFGS, static_cast<unsigned>(x0.size()));
  opt.set_lower_bounds(lo);
  opt.set_upper_bounds(hi);
  opt.set_maxeval(max_evaluations);
  opt.set_ftol_rel(1e-9);
  opt.set_xtol_rel(1e-7);
  opt.set_maxtime(max_seconds);
  struct Ctx {
    PrimitiveObjective* obj;
    int h;
    double best;
    std::vector<double> best_x;
  } ctx{&obj, h, std::numeric_limits<double>::infinity(), x0};
  opt.set_min_objective(
      [](unsigned n, const double* x, double* grad, void* data) -> double {
        auto& c = *static_cast<Ctx*>(data);
        std::vector<double> xv(x, x + n), g;
        const double f = c.obj->evaluate(xv, c.h, grad ? &g : nullptr);
        if (grad) std::transform(g.begin(), g.end(), grad, [](double v) { return v * kObjectiveScale; });
        if (f < c.best) c.best = f, c.best_x = xv;
        return f * kObjectiveScale;
      },
      &ctx);
  Attempt a;
  a.hand_open_step = h;
  double f = 0;
  std::vector<double> x = x0;
  try {
    a.result = nlopt_result_name(opt.optimize(x, f));
  } catch (const nlopt::roundoff_limited&) {
    a.result = "ROUNDOFF_LIMITED";
  } catch (const std::runtime_error& e) {
    a.result = std::string("FAILURE: ") + e.what();
  }
  a.x = ctx.best_x;
  a.cost = ctx.best;
  return a;
}

class FixedStepObjective final : public Objective {
 public:
  FixedStepObjective(ForwardModel& model, const PrimitiveThrowOptions& o, int h) : obj_(model, o), h_(h) {}
  int variables() const override { return obj_.variables(); }
  double evaluate(const std::vector<double>& x, std::vector<double>* grad) override {
    return obj_.evaluate(x, h_, grad);
  }
  RowMatrix commands_of(const std::vector<double>& x) const override {
    return obj_.primitive_of(x, h_).commands();
  }

 private:
  PrimitiveObjective obj_;
  int h_;
};

}  // namespace

std::unique_ptr<Objective> primitive_throw_objective(ForwardModel& model, const PrimitiveThrowOptions& o,
                                                     int hand_open_step) {
  throwing::check(o.initial, plan::kMaxSteps);
  return std::make_unique<FixedStepObjective>(model, o, hand_open_step);
}

PrimitiveThrowResult plan_throw_primitive(ForwardModel& model, const PrimitiveThrowOptions& given) {
  // A calibration that keeps its practice throws is refitted around this target (throwing.hpp).
  PrimitiveThrowOptions o = given;
  throwing::Calibration local;
  if (o.calibration != nullptr && o.calibration->is_local()) {
    local = o.calibration->local(o.target);
    o.calibration = &local;
  }
  throwing::check(o.initial, plan::kMaxSteps);
  for (double v : o.target)
    if (!std::isfinite(v)) throw PlanRefused("target: not a finite point");
  const int lead_steps = static_cast<int>(std::lround(o.hand_open_lead_s / kDt));
  if (!(o.hand_open_lead_s >= o.delay.max_s))
    throw PlanRefused(fmt::format("lead: {:.3f} s is shorter than the hand's longest release delay {:.3f} s",
                                  o.hand_open_lead_s, o.delay.max_s));
  PrimitiveThrowResult r;
  r.target = o.target;
  r.hand_open_lead_s = o.hand_open_lead_s;
  if (o.envelope != nullptr && o.envelope->boundary.size() >= 3) {
    const double d = o.envelope->signed_distance({o.target[0], o.target[2]});
    r.envelope_distance_m = d;
    if (d < 0)
      refuse_or_warn(
          o.force,
          fmt::format(
              "target ({:.3f}, {:.3f}, {:.3f}): outside the throwing envelope, {:.0f} mm beyond its edge",
              o.target[0], o.target[1], o.target[2], -d * 1e3),
          r.solve);
  }
  PrimitiveObjective obj(model, o);
  const int K = o.initial.steps();
  // The hand-open steps that keep the whole release window and the lead inside the plan.
  const int h_first = 0;
  const int h_last = K - 1 - lead_steps;
  if (h_last < h_first)
    throw PlanRefused(fmt::format("primitive: {} steps leave no room for the {:.2f} s hand-open lead", K,
                                  o.hand_open_lead_s));
  const int h0 = o.initial.hand_open_step >= 0 ? o.initial.hand_open_step
                                               : o.initial.burst_start() + o.initial.burst_span() / 2 -
                                                     static_cast<int>(std::lround(o.delay.mean_s / kDt));
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<double> x0 = obj.x_of(o.initial);
  // 1. Screen the hand-open steps around the guess at the guess (one rollout each), 2. optimise the best few,
  // 3. polish the best at its neighbours.
  std::vector<std::pair<double, int>> screened;
  const int search = o.fixed_hand_open ? 0 : o.hand_open_search;
  const int h_lo = std::max(h_first, h0 - search), h_hi = std::min(h_last, h0 + search);
  for (int h = h_lo; h <= h_hi; ++h) screened.emplace_back(obj.evaluate(x0, h, nullptr), h);
  if (screened.empty()) throw PlanRefused("primitive: no hand-open step inside the plan");
  std::sort(screened.begin(), screened.end());
  Attempt best;
  const int tries = std::min<int>(3, static_cast<int>(screened.size()));
  for (int i = 0; i < tries; ++i) {
    Attempt a =
        optimise_at(obj, x0, screened[static_cast<std::size_t>(i)].second, o.max_evaluations, o.max_seconds);
    if (a.cost < best.cost) best = std::move(a);
  }
  // The polish stays inside the screened window: a family's throws move the release at most its search.
  for (int h : {best.hand_open_step - 1, best.hand_open_step + 1}) {
    if (h < h_lo || h > h_hi) continue;
    Attempt a = optimise_at(obj, best.x, h, o.max_evaluations / 2, o.max_seconds);
    if (a.cost < best.cost) best = std::move(a);
  }
  r.solve.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.solve.algorithm = "lbfgs";
  r.solve.variables = obj.variables();
  r.solve.evaluations = obj.evaluations();
  r.solve.nlopt_result = best.result;

  fit_speeds(obj, best.x, best.hand_open_step, r.solve);
  LandingCost::Detail detail;
  RowMatrix Y;
  r.solve.cost = obj.evaluate(best.x, best.hand_open_step, nullptr, &detail, &Y);
  r.primitive = obj.primitive_of(best.x, best.hand_open_step);
  r.commands = r.primitive.commands();
  r.predicted = Y;
  r.release_step = best.hand_open_step + lead_steps;
  r.release_point = detail.nominal_p;
  r.release_velocity = detail.nominal_v;
  r.predicted_landing = detail.nominal_landing;
  r.flight_time_s = detail.flight_s;
  r.landing_spread_m = detail.spread_m;
  r.expected_miss_m = std::sqrt(std::max(0.0, obj.last_task()));
  r.nominal_miss_m =
      std::hypot(detail.nominal_landing[0] - o.target[0], detail.nominal_landing[2] - o.target[2]);
  r.calibrated = o.calibration != nullptr && !o.calibration->empty();
  r.path_residual_throws = o.path_residual != nullptr ? o.path_residual->throws : 0;
  r.release_delay = o.delay;
  if (obj.last_zone() > 1e-9)
    r.solve.warnings.push_back(
        fmt::format("the predicted palm leaves the safety zone minus {:.3f} m (penalty {:.3g})",
                    o.limits.zone_margin_m, obj.last_zone()));
  if (obj.last_joint() > 1e-9)
    r.solve.warnings.push_back(
        fmt::format("a joint's integrated command nears its soft limit (penalty {:.3g})", obj.last_joint()));
  if (r.expected_miss_m > o.tolerance_m)
    refuse_or_warn(
        o.force,
        fmt::format("target ({:.3f}, {:.3f}, {:.3f}): the best throw found is expected to miss by {:.0f} mm "
                    "(tolerance {:.0f} mm)",
                    o.target[0], o.target[1], o.target[2], r.expected_miss_m * 1e3, o.tolerance_m * 1e3),
        r.solve);
  return r;
}

std::unique_ptr<plan::Plan> to_plan(const PrimitiveThrowResult& r, std::uint64_t model_fingerprint) {
  auto p = plan_of(r.commands, r.predicted, r.target, model_fingerprint);
  p->release_step = r.release_step;
  p->hand_open_lead_us = static_cast<std::uint32_t>(std::lround(r.hand_open_lead_s * 1e6));
  return p;
}

std::string to_json(const PrimitiveThrowResult& r) {
  nlohmann::json j = {
      {"task", "throw"},
      {"planner", "primitive"},
      {"steps", r.predicted.rows()},
      {"target", r.target},
      {"hand_open_step", r.primitive.hand_open_step},
      {"release_step", r.release_step},
      {"hand_open_lead_s", r.hand_open_lead_s},
      {"release_point", r.release_point},
      {"release_velocity", r.release_velocity},
      {"release_speed_m_s", std::hypot(r.release_velocity[0], r.release_velocity[1], r.release_velocity[2])},
      {"flight_time_s", r.flight_time_s},
      {"predicted_landing", r.predicted_landing},
      {"expected_miss_m", r.expected_miss_m},
      {"nominal_miss_m", r.nominal_miss_m},
      {"predicted_miss_m", r.expected_miss_m},
      {"landing_spread_m", r.landing_spread_m},
      {"calibrated", r.calibrated},
      {"path_residual_throws", r.path_residual_throws},
      {"release_delay",
       {{"mean_s", r.release_delay.mean_s},
        {"sd_s", r.release_delay.sd_s},
        {"min_s", r.release_delay.min_s},
        {"max_s", r.release_delay.max_s}}},
      {"family", r.family >= 0 ? nlohmann::json(r.family + 1) : nlohmann::json(nullptr)},
      {"envelope_distance_m",
       r.envelope_distance_m ? nlohmann::json(*r.envelope_distance_m) : nlohmann::json(nullptr)},
      {"primitive", nlohmann::json::parse(throwing::to_json(r.primitive))},
      {"max_abs_command_deg_s", r.commands.size() ? r.commands.cwiseAbs().maxCoeff() : 0.0},
      {"solve", solve_json(r.solve)}};
  return j.dump(2);
}

}  // namespace lancio::planner
