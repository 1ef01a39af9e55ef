#pragma once
// Synthetic babbling for the LSTM tests and timing: velocity commands (sums of sinusoids, deg/s) drive 7
// joints through a first-order velocity lag; the palm is a smooth nonlinear function of the joints around
// the setup palm. Like the arm, the palm is an integral of the commands, so the model must be run from the
// trial start (zero state) to know where it is.
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "lancio/common/robot.hpp"
#include "lancio/host/dataset.hpp"

namespace lancio::lstm::test {

inline double u01(std::mt19937_64& rng) {
  return static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

inline std::vector<dataset::Trial> make_trials(int n, int steps, std::uint64_t seed, double noise_m = 0.0) {
  std::mt19937_64 rng(seed);
  constexpr double dt = 0.01, tau = 0.05, kPi = 3.14159265358979323846;
  constexpr double setup[3] = {0.1141, 0.5582, 0.2639};
  // Fixed "kinematics" (independent of the seed): palm offsets per joint, m per rad.
  std::mt19937_64 krng(12345);
  double A[3][7], B[3][7];
  for (auto& row : A)
    for (double& a : row) a = 0.15 * (2 * u01(krng) - 1);
  for (auto& row : B)
    for (double& b : row) b = 0.05 * (2 * u01(krng) - 1);
  std::vector<dataset::Trial> out;
  for (int t = 0; t < n; ++t) {
    dataset::Trial trial;
    trial.meta.index = static_cast<std::uint32_t>(t);
    trial.meta.seed = seed + static_cast<std::uint64_t>(t);
    const int ns = 1 + t % 3;
    trial.meta.sinusoids = static_cast<std::uint8_t>(ns);
    double amp[7][3], freq[7][3];
    for (int j = 0; j < robot::kArmJoints; ++j)
      for (int s = 0; s < ns; ++s) {
        amp[j][s] = 15.0 * (2 * u01(rng) - 1) / ns;  // deg/s
        freq[j][s] = 0.2 + 1.3 * u01(rng);           // Hz
      }
    double q[7] = {}, v[7] = {};
    for (int k = 0; k < steps; ++k) {
      dataset::Step st;
      for (int j = 0; j < robot::kArmJoints; ++j) {
        double u = 0;
        // Starts at 0 (the arm at rest in the setup posture); bounded joint excursions.
        for (int s = 0; s < ns; ++s) u += amp[j][s] * std::sin(2 * kPi * freq[j][s] * k * dt);
        st.command[static_cast<std::size_t>(j)] = u;
        st.joints[static_cast<std::size_t>(j)] = q[j];
      }
      for (int a = 0; a < 3; ++a) {
        double p = setup[a];
        for (int j = 0; j < robot::kArmJoints; ++j) {
          const double r = q[j] * kPi / 180.0;
          p += A[a][j] * r + B[a][j] * (1.0 - std::cos(2.0 * r));
        }
        st.palm[static_cast<std::size_t>(a)] = p + noise_m * (2 * u01(rng) - 1);
      }
      // Advance the joints over tick k with the command u(k).
      for (int j = 0; j < robot::kArmJoints; ++j) {
        v[j] += dt / tau * (st.command[static_cast<std::size_t>(j)] - v[j]);
        q[j] += v[j] * dt;
      }
      trial.steps.push_back(st);
    }
    out.push_back(std::move(trial));
  }
  return out;
}

}  // namespace lancio::lstm::test
