#include "lancio/rt/compensator.hpp"

#include <Eigen/Core>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <span>

namespace lancio::rt {

robot::PerArmJoint<double> Compensator::resolved_rate(const model::PalmJacobian& jacobian,
                                                      const std::array<double, 3>& error) const {
  Eigen::Matrix<double, 3, robot::kArmJoints> j;
  for (int a = 0; a < 3; ++a)
    for (int k = 0; k < robot::kArmJoints; ++k) j(a, k) = jacobian[a][k];
  const double lambda = config_.compensation.damping_m_per_deg;
  const Eigen::Matrix3d a = j * j.transpose() + lambda * lambda * Eigen::Matrix3d::Identity();
  const Eigen::Vector3d e(error[0], error[1], error[2]);
  // 3 x 3, symmetric positive definite (the damping): the closed-form inverse is exact enough and fixed-size.
  const Eigen::Matrix<double, robot::kArmJoints, 1> dq =
      config_.compensation.gain_per_s * (j.transpose() * (a.inverse() * e));
  robot::PerArmJoint<double> out{};
  for (int k = 0; k < robot::kArmJoints; ++k) out[k] = dq[k];
  return out;
}

CorrectionStep Compensator::correct(const plan::Plan& plan, int step, const model::Predictor& predictor,
                                    const std::array<double, 3>& reference,
                                    const std::array<double, 3>& measured,
                                    robot::PerArmJoint<double>& commands) const {
  const CompensationConfig& k = config_.compensation;
  CorrectionStep out;
  out.active = true;
  double norm2 = 0;
  for (int a = 0; a < 3; ++a) {
    out.error_m[a] = reference[a] - measured[a];
    norm2 += out.error_m[a] * out.error_m[a];
  }
  const double norm = std::sqrt(norm2);
  if (!(norm > k.deadband_m)) return out;  // inside the deadband (or not a number): no correction
  std::array<double, 3> error;
  const double keep = 1.0 - k.deadband_m / norm;
  for (int a = 0; a < 3; ++a) error[a] = out.error_m[a] * keep;

  // The Jacobian along the plan's next jacobian_steps commands (the last ones repeat near the end: the plan
  // ends there, the arm holds).
  std::array<model::Command, kMaxJacobianSteps> upcoming;
  const int n = std::clamp(k.jacobian_steps, 1, kMaxJacobianSteps);
  for (int i = 0; i < n; ++i) upcoming[i] = plan.commands[std::min(step + i, plan.steps - 1)];
  std::array<bool, model::kInputs> probe{};
  for (int j = 0; j < robot::kArmJoints; ++j) probe[j] = plan.modes[j] == plan::JointMode::velocity;
  model::PalmJacobian jacobian;
  const double dt_s = static_cast<double>(plan.dt_us) * 1e-6;
  if (!predictor.jacobian(std::span<const model::Command>(upcoming.data(), static_cast<std::size_t>(n)),
                          probe, kProbeDegS, dt_s, jacobian))
    return out;

  robot::PerArmJoint<double> dq = resolved_rate(jacobian, error);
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
