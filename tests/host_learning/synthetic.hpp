#pragma once
// Synthetic data for the learning tests: smooth babbling-like commands (sums of sinusoids per joint) and palm
// trajectories produced by a known "teacher" NARX run through the firmware kernel (common/inference.hpp), so
// a perfect model exists and the data follow the dataset.hpp time conventions exactly.
#include <cmath>
#include <cstdint>
#include <memory>
#include <random>
#include <vector>

#include "lancio/common/inference.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/host/dataset.hpp"
#include "lancio/host/narx.hpp"

namespace lancio::testing {

inline double unif(std::mt19937_64& rng, double lo, double hi) {
  return lo + (hi - lo) * static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

// Commands of one trial: per joint a sum of `sinusoids` sines (deg/s), starting from rest-ish values.
inline std::vector<dataset::Vec7> babble_commands(std::size_t steps, int sinusoids, std::uint64_t seed,
                                                  double amplitude = 20.0) {
  std::mt19937_64 rng(seed);
  std::vector<std::array<double, 3>> params[7];  // freq, phase, amp
  for (auto& p : params)
    for (int s = 0; s < sinusoids; ++s)
      p.push_back({unif(rng, 0.1, 1.5), unif(rng, 0, 6.283), unif(rng, 0.2, 1.0) * amplitude / sinusoids});
  std::vector<dataset::Vec7> u(steps);
  for (std::size_t k = 0; k < steps; ++k)
    for (int j = 0; j < robot::kArmJoints; ++j) {
      double v = 0;
      for (const auto& p : params[j])
        v += p[2] * std::sin(6.283185307 * p[0] * 0.01 * static_cast<double>(k) + p[1]);
      u[k][j] = v;
    }
  return u;
}

// A small random teacher NARX in physical units around the setup posture.
// With command_integral, its integral regressors see the commanded joint displacement (deg) on a 10 deg
// scale.
inline narx::NarxNet make_teacher(int hidden, int ny, int nu, std::uint64_t seed, bool output_feedback = true,
                                  bool command_integral = false) {
  narx::NarxNet t(hidden, ny, nu, command_integral);
  t.initialise(seed);
  for (int j = 0; j < robot::kArmJoints; ++j) t.input_norm.scale[j] = 15.0;
  for (int j = 0; j < robot::kArmJoints; ++j) t.integral_norm.scale[j] = 10.0;
  const std::array<double, 3> setup = robot::kSetupPalm;
  for (int a = 0; a < 3; ++a) {
    t.output_norm.offset[a] = setup[a];
    t.output_norm.scale[a] = 0.05;
  }
  const model::NarxLayout l = t.layout();
  auto& th = t.parameters();
  // Make the output feedback mostly "integrating": y(t+1) ~ y(t) + g(u) keeps trajectories babbling-like.
  for (int h = 0; h < hidden; ++h)
    for (int i = 0; i < 3 * ny; ++i)
      th[static_cast<Eigen::Index>(l.w1) + h * l.regressors + i] *= output_feedback ? 0.5 : 0.0;
  return t;
}

// Trials whose palm is the teacher's closed-loop prediction (firmware kernel), from the setup posture.
inline std::vector<dataset::Trial> teacher_trials(const narx::NarxNet& teacher, int n, std::size_t steps,
                                                  std::uint64_t seed) {
  const auto m = teacher.to_model_ptr();
  auto kernel = std::make_unique<model::NarxKernel<>>();
  if (!kernel->configure(*m)) throw std::runtime_error("teacher refused by the kernel");
  std::vector<dataset::Trial> out;
  for (int i = 0; i < n; ++i) {
    dataset::Trial t;
    t.meta.index = static_cast<std::uint32_t>(i);
    t.meta.seed = seed * 1000 + static_cast<std::uint64_t>(i);
    t.meta.sinusoids = static_cast<std::uint8_t>(1 + i % 5);
    const auto u = babble_commands(steps, t.meta.sinusoids, t.meta.seed);
    const dataset::Vec3 y0 = robot::kSetupPalm;
    kernel->reset(y0, model::Command{});
    dataset::Vec3 y = y0;
    for (std::size_t k = 0; k < steps; ++k) {
      dataset::Step s;
      s.command = u[k];
      s.palm = y;
      for (int j = 0; j < robot::kArmJoints; ++j) s.joints[j] = 0.01 * static_cast<double>(k) * j;
      t.steps.push_back(s);
      y = kernel->step(u[k]);
    }
    out.push_back(std::move(t));
  }
  return out;
}

}  // namespace lancio::testing
