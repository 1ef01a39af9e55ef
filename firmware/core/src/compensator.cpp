#include "lancio/rt/compensator.hpp"

#include <Eigen/Core>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <span>

namespace lancio::rt {

robot::PerArmJoint<double> Compensator::resolved_rate(const model::PalmJacobian& jacobian,
                                                      const std::array<double, 3>& palm_velocity) const {
  Eigen::Matrix<double, 3, robot::kArmJoints> j;
  for (int a = 0; a < 3; ++a)
    for (int k = 0; k < robot::kArmJoints; ++k) j(a, k) = jacobian[a][k];
  const double lambda = config_.compensation.damping_m_per_deg;
  const Eigen::Matrix3d a = j * j.transpose() + lambda * lambda * Eigen::Matrix3d::Identity();
  const Eigen::Vector3d v(palm_velocity[0], palm_velocity[1], palm_velocity[2]);
  // 3 x 3, symmetric positive definite (the damping): the closed-form inverse is exact enough and fixed-size.
  const Eigen::Matrix<double, robot::kArmJoints, 1> dq = j.transpose() * (a.inverse() * v);
  robot::PerArmJoint<double> out{};
  for (int k = 0; k < robot::kArmJoints; ++k) out[k] = dq[k];
  return out;
}

std::array<double, 3> Compensator::shift(const plan::Plan& plan, int k) const {
  std::array<double, 3> d{};
  const int n = plan.steps;
  const double cap = config_.compensation.target_shift_max_m;
  if (plan.has_release() || n == 0 || !(cap > 0)) return d;
  double norm2 = 0;
  for (int a = 0; a < 3; ++a) {
    d[a] = plan.target[a] - plan.predicted_palm[n - 1][a];
    norm2 += d[a] * d[a];
  }
  const double norm = std::sqrt(norm2);
  const double cut = norm > cap ? cap / norm : 1.0;
  const double t = static_cast<double>(std::clamp(k, 0, n)) / n;
  const double s = t * t * t * (10 - 15 * t + 6 * t * t);
  for (double& v : d) v *= s * cut;
  return d;
}

std::array<double, 3> Compensator::reference(const plan::Plan& plan, int k) const {
  k = std::clamp(k, 0, static_cast<int>(plan.steps));
  std::array<double, 3> r = k == 0 ? config_.setup_palm : plan.predicted_palm[k - 1];
  const std::array<double, 3> d = shift(plan, k);
  for (int a = 0; a < 3; ++a) r[a] += d[a];
  return r;
}

CorrectionStep Compensator::correct(const plan::Plan& plan, int step, const model::Predictor& predictor,
                                    const std::array<double, 3>& measured,
                                    const robot::PerArmJoint<double>& joints_deg,
                                    robot::PerArmJoint<double>& commands) const {
  const CompensationConfig& k = config_.compensation;
  const double dt_s = static_cast<double>(plan.dt_us) * 1e-6;
  CorrectionStep out;
  out.active = true;
  out.reference = reference(plan, step);
  double norm2 = 0;
  for (int a = 0; a < 3; ++a) {
    out.error_m[a] = out.reference[a] - measured[a];
    norm2 += out.error_m[a] * out.error_m[a];
  }
  if (!std::isfinite(norm2)) return out;
  // The palm velocity to add: the error beyond the deadband at the gain, and the shift's motion over this
  // step.
  const double norm = std::sqrt(norm2);
  const double keep = norm > k.deadband_m ? 1.0 - k.deadband_m / norm : 0.0;
  const std::array<double, 3> from = shift(plan, step), to = shift(plan, step + 1);
  std::array<double, 3> v;
  bool moving = false;
  for (int a = 0; a < 3; ++a) {
    v[a] = k.gain_per_s * keep * out.error_m[a] + (to[a] - from[a]) / dt_s;
    moving = moving || v[a] != 0;
  }
  if (!moving) return out;

  // The Jacobian along the plan's next jacobian_steps commands (the last ones repeat near the end: the plan
  // ends there, the arm holds).
  std::array<model::Command, kMaxJacobianSteps> upcoming;
  const int n = std::clamp(k.jacobian_steps, 1, kMaxJacobianSteps);
  for (int i = 0; i < n; ++i) upcoming[i] = plan.commands[std::min(step + i, plan.steps - 1)];
  std::array<bool, model::kInputs> probe{};
  for (int j = 0; j < robot::kArmJoints; ++j) probe[j] = plan.modes[j] == plan::JointMode::velocity;
  model::PalmJacobian jacobian;
  if (!predictor.jacobian(std::span<const model::Command>(upcoming.data(), static_cast<std::size_t>(n)),
                          probe, kProbeDegS, dt_s, jacobian))
    return out;

  robot::PerArmJoint<double> dq = resolved_rate(jacobian, v);
  // A joint near a soft limit that the correction would push further toward it is left out; the others take
  // it.
  bool dropped = false;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const double q = joints_deg[j];
    const bool near_min = q - config_.soft_min_deg[j] < k.joint_margin_deg && dq[j] < 0;
    const bool near_max = config_.soft_max_deg[j] - q < k.joint_margin_deg && dq[j] > 0;
    if (probe[j] && (near_min || near_max)) {
      probe[j] = false;
      for (auto& row : jacobian) row[j] = 0;
      dropped = true;
    }
  }
  if (dropped) {
    dq = resolved_rate(jacobian, v);
    out.limited = true;
  }
  // As a whole within max_correction_deg_s (the direction in joint space is kept) ...
  double scale = 1.0;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    if (!probe[j]) dq[j] = 0;
    if (!std::isfinite(dq[j])) return out;
    const double m = std::fabs(dq[j]);
    if (m > k.max_correction_deg_s[j]) scale = std::min(scale, k.max_correction_deg_s[j] / m);
  }
  if (scale < 1.0) out.limited = true;
  // ... then per joint within the command limit.
  for (int j = 0; j < robot::kArmJoints; ++j) {
    if (!probe[j]) continue;
    double d = dq[j] * scale;
    const double limit = config_.max_velocity_deg_s[j];
    const double lo = -limit - commands[j], hi = limit - commands[j];
    if (d < lo || d > hi) {
      d = std::clamp(d, std::min(lo, 0.0), std::max(hi, 0.0));
      out.limited = true;
    }
    out.delta_deg_s[j] = d;
    commands[j] += d;
  }
  out.applied = true;
  return out;
}

}  // namespace lancio::rt
