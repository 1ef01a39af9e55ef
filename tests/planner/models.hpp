#pragma once
// Small forward models and command sequences for the planner tests, built in memory (no files): a NARX and an
// LSTM with seeded random weights and plausible normalisation (palm offset near the setup palm, scale 5 cm;
// commands scaled by 20 deg/s). Both are stable: at rest they settle a few mm from the setup palm and large
// commands move the palm by a few cm.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <numbers>
#include <random>
#include <vector>

#include "lancio/common/inference.hpp"
#include "lancio/common/model.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/host/lstm.hpp"
#include "lancio/host/narx.hpp"
#include "lancio/host/planner.hpp"

namespace lancio::planner::test {

inline constexpr Vec3 kSetupPalm = robot::kSetupPalm;

inline double unif(std::mt19937_64& rng, double lo, double hi) {
  return lo + (hi - lo) * std::uniform_real_distribution<double>(0.0, 1.0)(rng);
}

inline std::unique_ptr<model::Model> narx_model(int hidden = 10, int ny = 2, int nu = 2,
                                                std::uint64_t seed = 1) {
  narx::NarxNet net(hidden, ny, nu);
  net.initialise(seed);
  for (int j = 0; j < robot::kArmJoints; ++j) {
    net.input_norm.offset[static_cast<std::size_t>(j)] = 0.5 * j - 1.0;  // a few deg/s, not zero
    net.input_norm.scale[static_cast<std::size_t>(j)] = 20.0 + j;
  }
  const Vec3 offset{0.1141 + 0.002, 0.5582 - 0.003, 0.2639 + 0.001};
  for (std::size_t a = 0; a < 3; ++a) {
    net.output_norm.offset[a] = offset[a];
    net.output_norm.scale[a] = 0.05 + 0.005 * static_cast<double>(a);
  }
  return net.to_model_ptr();
}

inline std::unique_ptr<model::Model> lstm_model(int hidden = 10, std::uint64_t seed = 1) {
  const lstm::Vector theta = lstm::init_parameters(hidden, seed);
  lstm::Normalisation norm;
  for (std::size_t j = 0; j < robot::kArmJoints; ++j) {
    norm.input.offset[j] = 0.3 * static_cast<double>(j) - 1.0;
    norm.input.scale[j] = 20.0;
  }
  for (std::size_t a = 0; a < 3; ++a) {
    norm.output.offset[a] = kSetupPalm[a] + 0.001 * static_cast<double>(a);
    norm.output.scale[a] = 0.05;
  }
  return lstm::to_model(theta, hidden, norm);
}

// K x 7, every entry uniform in [-amp, amp] deg/s.
inline RowMatrix random_commands(int steps, std::uint64_t seed, double amp) {
  std::mt19937_64 rng(seed);
  RowMatrix U(steps, 7);
  for (Eigen::Index i = 0; i < U.size(); ++i) U.data()[i] = unif(rng, -amp, amp);
  return U;
}

// K x 7, per joint a sum of two sinusoids (random frequency 0.3..1.5 Hz and phase), |u| <= amp deg/s.
inline RowMatrix smooth_commands(int steps, std::uint64_t seed, double amp) {
  std::mt19937_64 rng(seed);
  RowMatrix U(steps, 7);
  for (int j = 0; j < robot::kArmJoints; ++j) {
    double f[2], p[2], a[2];
    for (int s = 0; s < 2; ++s) {
      f[s] = unif(rng, 0.3, 1.5);
      p[s] = unif(rng, 0, 2 * std::numbers::pi);
      a[s] = unif(rng, 0.2, 0.5) * amp;
    }
    for (int k = 0; k < steps; ++k) {
      const double t = kDt * k;
      U(k, j) = a[0] * std::sin(2 * std::numbers::pi * f[0] * t + p[0]) +
                a[1] * std::sin(2 * std::numbers::pi * f[1] * t + p[1]);
    }
  }
  return U;
}

// The firmware's kernel from the setup posture at rest (as lancio-rt and host/eval use it).
inline RowMatrix kernel_rollout(const model::Model& m, const RowMatrix& U,
                                const Vec3& setup_palm = kSetupPalm) {
  auto p = std::make_unique<model::Predictor>();
  model::ModelError why;
  if (!p->configure(m, &why)) return {};
  p->reset(setup_palm, model::Command{});
  RowMatrix Y(U.rows(), 3);
  for (Eigen::Index k = 0; k < U.rows(); ++k) {
    model::Command u;
    for (int j = 0; j < robot::kArmJoints; ++j) u[static_cast<std::size_t>(j)] = U(k, j);
    const model::Palm y = p->step(u);
    for (int a = 0; a < 3; ++a) Y(k, a) = y[static_cast<std::size_t>(a)];
  }
  return Y;
}

inline Vec3 row3(const RowMatrix& Y, Eigen::Index k) {
  return {Y(k, 0), Y(k, 1), Y(k, 2)};
}

inline double dist(const Vec3& a, const Vec3& b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                   (a[2] - b[2]) * (a[2] - b[2]));
}

// Worst per-component relative error of a gradient against finite differences; components much smaller than
// the largest one are compared relative to `floor` times the largest (where finite differences lose digits to
// rounding), as in tests/host_lstm.
inline double relative_error(const Eigen::VectorXd& g, const Eigen::VectorXd& fd, double floor = 1e-3) {
  const double scale = std::max(g.cwiseAbs().maxCoeff(), fd.cwiseAbs().maxCoeff());
  double worst = 0;
  for (Eigen::Index i = 0; i < g.size(); ++i) {
    const double den = std::max({std::abs(g[i]), std::abs(fd[i]), floor * scale, 1e-300});
    worst = std::max(worst, std::abs(g[i] - fd[i]) / den);
  }
  return worst;
}

inline Eigen::VectorXd flat(const RowMatrix& M) {
  return Eigen::Map<const Eigen::VectorXd>(M.data(), M.size());
}

}  // namespace lancio::planner::test
