// The planner's costs (planner.hpp "Costs"): the knot parametrisation, the smoothness term, the safety
// penalties, the ball's parabola, and the reach / throw objectives with their analytic gradients.
#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <numbers>

#include "costs.hpp"

namespace lancio::planner {
namespace {
constexpr double kDegToRad = std::numbers::pi / 180.0;
constexpr double kPenaltyWeight = 1e3;  // per m^2 of zone violation and per rad^2 of joint violation

// Real roots of c3 t^3 + c2 t^2 + c1 t + c0 (c3 != 0), each polished by Newton steps (Cardano's formula loses
// digits when roots are close).
std::vector<double> cubic_roots(double c3, double c2, double c1, double c0) {
  const double a = c2 / c3, b = c1 / c3, c = c0 / c3;
  const double q = (a * a - 3 * b) / 9, r = (2 * a * a * a - 9 * a * b + 27 * c) / 54;
  std::vector<double> roots;
  if (r * r < q * q * q) {
    const double th = std::acos(std::clamp(r / std::sqrt(q * q * q), -1.0, 1.0));
    const double s = -2 * std::sqrt(q);
    roots = {s * std::cos(th / 3) - a / 3, s * std::cos((th + 2 * std::numbers::pi) / 3) - a / 3,
             s * std::cos((th - 2 * std::numbers::pi) / 3) - a / 3};
  } else {
    const double A = -std::copysign(std::cbrt(std::abs(r) + std::sqrt(r * r - q * q * q)), r);
    const double B = A != 0 ? q / A : 0;
    roots = {A + B - a / 3};
  }
  for (double& t : roots)
    for (int i = 0; i < 3; ++i) {
      const double f = ((t + a) * t + b) * t + c, df = (3 * t + 2 * a) * t + b;
      if (df == 0) break;
      t -= f / df;
    }
  return roots;
}
}  // namespace

double parabola_distance2(const Vec3& b, const Vec3& v, const Vec3& x, double g, double* t_star, Vec3* d_b,
                          Vec3* d_v) {
  // P(T) - x = d + v T + a T^2 with d = b - x, a = (0, -g/2, 0): f(T) = |.|^2 is a quartic; its minimum over
  // T >= 0 is at T = 0 or at a real root of the cubic f'(T) / 2.
  const Eigen::Vector3d d(b[0] - x[0], b[1] - x[1], b[2] - x[2]), vv(v[0], v[1], v[2]), a(0, -g / 2, 0);
  auto f = [&](double t) { return (d + vv * t + a * t * t).squaredNorm(); };
  double best_t = 0, best = f(0);
  if (g > 0) {
    const double c3 = 2 * a.squaredNorm(), c2 = 3 * vv.dot(a), c1 = vv.squaredNorm() + 2 * d.dot(a),
                 c0 = d.dot(vv);
    for (double t : cubic_roots(c3, c2, c1, c0))
      if (t > 0 && f(t) < best) best = f(t), best_t = t;
  } else if (vv.squaredNorm() > 0) {  // a straight line: the closest point
    const double t = -d.dot(vv) / vv.squaredNorm();
    if (t > 0) best_t = t, best = f(t);
  }
  const Eigen::Vector3d e = d + vv * best_t + a * best_t * best_t;
  if (t_star) *t_star = best_t;
  // Envelope theorem: at the minimiser dD/dT = 0 (or T* = 0, where D does not depend on v).
  if (d_b) *d_b = {2 * e[0], 2 * e[1], 2 * e[2]};
  if (d_v) *d_v = {2 * e[0] * best_t, 2 * e[1] * best_t, 2 * e[2] * best_t};
  return best;
}

double smoothness(const RowMatrix& U, RowMatrix* dU, double eps, bool rest_ends) {
  const Eigen::Index K = U.rows();
  double s2 = eps * eps;
  for (Eigen::Index k = 0; k + 1 < K; ++k) s2 += ((U.row(k + 1) - U.row(k)) * kDegToRad).squaredNorm();
  if (rest_ends && K > 0)
    s2 += (U.row(0) * kDegToRad).squaredNorm() + (U.row(K - 1) * kDegToRad).squaredNorm();
  const double s = std::sqrt(s2);
  if (dU) {
    dU->setZero(K, U.cols());
    if (rest_ends && K > 0) {
      dU->row(0) += U.row(0) * (kDegToRad * kDegToRad / s);
      dU->row(K - 1) += U.row(K - 1) * (kDegToRad * kDegToRad / s);
    }
    // s = sqrt(sum D^2 + eps^2), D(k) = c (U(k+1) - U(k)): ds/dU(k) = c (D(k-1) - D(k)) / s.
    for (Eigen::Index k = 0; k + 1 < K; ++k) {
      const Eigen::RowVectorXd g = (U.row(k + 1) - U.row(k)) * (kDegToRad * kDegToRad / s);
      dU->row(k + 1) += g;
      dU->row(k) -= g;
    }
  }
  return s;
}

Eigen::MatrixXd knot_basis(int steps, int knots) {
  if (knots <= 0 || knots >= steps) return Eigen::MatrixXd::Identity(steps, steps);
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(steps, knots);
  if (knots == 1) {
    B.setOnes();
    return B;
  }
  // Knot i sits at the whole step s_i = round(i (K-1) / (n-1)); steps between two knots interpolate linearly.
  std::vector<int> at(static_cast<std::size_t>(knots));
  for (int i = 0; i < knots; ++i)
    at[static_cast<std::size_t>(i)] =
        static_cast<int>(std::lround(static_cast<double>(i) * (steps - 1) / (knots - 1)));
  for (int i = 0; i + 1 < knots; ++i) {
    const int a = at[static_cast<std::size_t>(i)], b = at[static_cast<std::size_t>(i + 1)];
    for (int k = a; k <= b; ++k) {
      const double w = b > a ? static_cast<double>(k - a) / (b - a) : 0.0;
      B(k, i) = 1 - w;
      B(k, i + 1) = w;
    }
  }
  return B;
}

// ---- Parametrisation -------------------------------------------------------------------------------------
Parametrisation::Parametrisation(int steps, int knots, const robot::PerArmJoint<bool>& joints,
                                 const Vec7& bound)
    : steps_(steps), B_(knot_basis(steps, knots)) {
  for (int j = 0; j < robot::kArmJoints; ++j)
    if (joints[static_cast<std::size_t>(j)]) joints_.push_back(j);
  n_ = static_cast<int>(B_.cols());
  for (int j : joints_) bound_.push_back(bound[static_cast<std::size_t>(j)]);
}

RowMatrix Parametrisation::commands(const std::vector<double>& x) const {
  RowMatrix U = RowMatrix::Zero(steps_, robot::kArmJoints);
  for (std::size_t jj = 0; jj < joints_.size(); ++jj) {
    const Eigen::Map<const Eigen::VectorXd> c(x.data() + jj * static_cast<std::size_t>(n_), n_);
    U.col(joints_[jj]) = B_ * c;
  }
  return U;
}

void Parametrisation::pull_back(const RowMatrix& dU, std::vector<double>& grad) const {
  grad.assign(static_cast<std::size_t>(variables()), 0.0);
  for (std::size_t jj = 0; jj < joints_.size(); ++jj) {
    Eigen::Map<Eigen::VectorXd> g(grad.data() + jj * static_cast<std::size_t>(n_), n_);
    g = B_.transpose() * dU.col(joints_[jj]);
  }
}

// ---- penalties -------------------------------------------------------------------------------------------
double joint_penalty(const RowMatrix& U, const Limits& lim, RowMatrix* dU) {
  const Eigen::Index K = U.rows();
  double p = 0;
  if (dU) dU->setZero(K, robot::kArmJoints);
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const auto js = static_cast<std::size_t>(j);
    const double lo = lim.soft_min_deg[js] + lim.joint_margin_deg,
                 hi = lim.soft_max_deg[js] - lim.joint_margin_deg;
    double q = lim.setup_deg[js];
    std::vector<double> dq(static_cast<std::size_t>(K), 0.0);  // dP/dq(k), per deg
    for (Eigen::Index k = 0; k < K; ++k) {
      q += kDt * U(k, j);  // the joint at the end of step k, integrating the velocity command
      const double over = q > hi ? q - hi : (q < lo ? q - lo : 0.0);
      if (over != 0) {
        p += kPenaltyWeight * over * over * kDegToRad * kDegToRad;
        dq[static_cast<std::size_t>(k)] = 2 * kPenaltyWeight * over * kDegToRad * kDegToRad;
      }
    }
    if (dU) {  // q(k) = q0 + dt sum_{m<=k} U(m): dP/dU(m) = dt sum_{k>=m} dP/dq(k)
      double acc = 0;
      for (Eigen::Index k = K - 1; k >= 0; --k) {
        acc += dq[static_cast<std::size_t>(k)];
        (*dU)(k, j) = kDt * acc;
      }
    }
  }
  return p;
}

double zone_penalty(const RowMatrix& Y, const Limits& lim, RowMatrix& dY) {
  const double lo = lim.zone_y_min + lim.zone_margin_m, hi = lim.zone_y_max - lim.zone_margin_m;
  double p = 0;
  for (Eigen::Index k = 0; k < Y.rows(); ++k) {
    const double y = Y(k, 1);
    const double over = y > hi ? y - hi : (y < lo ? y - lo : 0.0);
    if (over != 0) {
      p += kPenaltyWeight * over * over;
      dY(k, 1) += 2 * kPenaltyWeight * over;
    }
  }
  return p;
}

double speed_penalty(const RowMatrix& Y, const Vec3& start, double max_speed, RowMatrix& dY) {
  if (max_speed <= 0) return 0;
  double p = 0;
  for (Eigen::Index k = 0; k < Y.rows(); ++k) {
    Eigen::Vector3d v;
    for (int a = 0; a < 3; ++a)
      v[a] = (Y(k, a) - (k > 0 ? Y(k - 1, a) : start[static_cast<std::size_t>(a)])) / kDt;
    const double speed = v.norm();
    if (speed <= max_speed) continue;
    const double over = speed - max_speed;
    p += kPenaltyWeight * over * over;
    const Eigen::Vector3d g = (2 * kPenaltyWeight * over / (speed * kDt)) * v;  // dP/dY(k); -g for Y(k-1)
    for (int a = 0; a < 3; ++a) {
      dY(k, a) += g[a];
      if (k > 0) dY(k - 1, a) -= g[a];
    }
  }
  return p;
}

// ---- objectives ------------------------------------------------------------------------------------------
PlanObjective::PlanObjective(ForwardModel& model, const CommonOptions& o, double beta, const Vec7& bound)
    : model_(model), options_(o), beta_(beta), param_(o.steps, o.knots, o.joints, bound) {}

double PlanObjective::evaluate(const std::vector<double>& x, std::vector<double>* grad) {
  const RowMatrix U = param_.commands(x);
  RowMatrix dU_model, dU_smooth, dU_joint;
  double task = 0, zone = 0, speed = 0;
  const TrajectoryLoss loss = [&](const RowMatrix& Y, RowMatrix& dY) {
    task = task_cost(Y, dY);
    zone = zone_penalty(Y, options_.limits, dY);
    speed = speed_penalty(Y, options_.limits.setup_palm, options_.max_palm_speed_m_s, dY);
    return task + zone + speed;
  };
  RowMatrix Y;
  const double model_part = model_.loss_and_gradient(U, loss, grad ? &dU_model : nullptr, &Y);
  const double s = smoothness(U, grad ? &dU_smooth : nullptr, 1e-6, options_.rest_ends);
  const double joint = joint_penalty(U, options_.limits, grad ? &dU_joint : nullptr);
  last_ = {task, zone, joint, s, speed};
  if (grad) param_.pull_back(dU_model + beta_ * dU_smooth + dU_joint, *grad);
  ++evaluations_;
  return model_part + beta_ * s + joint;
}

double ReachObjective::task_cost(const RowMatrix& Y, RowMatrix& dY) {
  const Eigen::Index last = Y.rows() - 1;
  double c = 0;
  for (int a = 0; a < 3; ++a) {
    const double e = Y(last, a) - target_[static_cast<std::size_t>(a)];
    c += e * e;
    dY(last, a) += 2 * e;
  }
  return c;
}

ThrowObjective::ThrowObjective(ForwardModel& model, const ThrowOptions& o, double beta, const Vec7& bound)
    : PlanObjective(model, o, beta, bound), throw_(o) {
  delay_steps_ = static_cast<int>(std::lround(o.hand_open_delay_s / kDt));
  shift_steps_ = static_cast<int>(std::lround((o.hand_open_lead_s - o.hand_open_delay_s) / kDt));
  first_ = std::max(delay_steps_, 1);
  last_step_ = o.steps - 1 - shift_steps_;
}

ThrowObjective::Best ThrowObjective::best_step(const RowMatrix& Y) const {
  Best best;
  best.d2 = std::numeric_limits<double>::infinity();
  for (int k = first_; k <= last_step_; ++k) {
    Vec3 b, v;
    for (int a = 0; a < 3; ++a) {
      const auto as = static_cast<std::size_t>(a);
      b[as] = Y(k, a) + throw_.ball_offset[as];
      v[as] = (Y(k, a) - Y(k - 1, a)) / kDt;
    }
    double t = 0;
    Vec3 db, dv;
    const double d2 = parabola_distance2(b, v, throw_.target, throw_.gravity, &t, &db, &dv);
    if (d2 < best.d2) best = {k, d2, t, b, v, db, dv};
  }
  return best;
}

double ThrowObjective::task_cost(const RowMatrix& Y, RowMatrix& dY) {
  // D_throw = min_k D_k: the gradient of the best step (the min is piecewise smooth; the optimisers cope).
  const Best best = best_step(Y);
  for (int a = 0; a < 3; ++a) {
    const auto as = static_cast<std::size_t>(a);
    dY(best.step, a) += best.d_b[as] + best.d_v[as] / kDt;
    dY(best.step - 1, a) -= best.d_v[as] / kDt;
  }
  return best.d2;
}

}  // namespace lancio::planner
