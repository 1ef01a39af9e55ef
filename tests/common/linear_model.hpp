#pragma once
// A NARX model of a linear arm, for the tests of the model's input Jacobian (common) and of the online error
// compensation (firmware): its Jacobian is known exactly.
#include <array>

#include "lancio/common/model.hpp"
#include "lancio/common/robot.hpp"

namespace lancio::test {

// A NARX that predicts a linear arm: palm = SETUP + palm_per_deg (commanded joint motion since the plan
// start), i.e. its input Jacobian is palm_per_deg (to a few 1e-5 relative: tanh of the command integral over
// 1000 deg is that linear for motions of a few degrees). No output delay, the command integral through one
// hidden unit per joint.
inline void make_linear_model(model::Model& m,
                              const std::array<std::array<double, robot::kArmJoints>, 3>& palm_per_deg) {
  m = model::Model{};
  m.kind = model::Kind::narx;
  m.hidden = robot::kArmJoints;
  m.output_delays = 0;
  m.input_delays = 1;
  m.command_integral = true;
  m.dt_us = 10000;
  m.output_norm.offset = robot::kSetupPalm;
  constexpr double kIntegralScale = 1000;  // deg
  m.integral_norm.scale.fill(kIntegralScale);
  model::NarxWeightsMut w = model::narx_weights(m);
  w.w1.setZero();
  w.b1.setZero();
  w.b2.setZero();
  for (int h = 0; h < robot::kArmJoints; ++h)
    w.w1(h, robot::kArmJoints + h) = 1.0;  // regressors: u(t) 7, s(t) 7
  for (int a = 0; a < 3; ++a)
    for (int h = 0; h < robot::kArmJoints; ++h) w.w2(a, h) = palm_per_deg[a][h] * kIntegralScale;
}

// The palm Jacobian of a plausible arm at the setup posture, m per deg (the shoulder and elbow move the palm
// by a few mm per degree, the wrist by about one).
inline std::array<std::array<double, robot::kArmJoints>, 3> arm_palm_per_deg() {
  return {{{0.0010, -0.0040, 0.0020, 0.0015, 0.0002, 0.0008, -0.0006},
           {-0.0030, 0.0010, 0.0005, -0.0035, 0.0001, 0.0009, 0.0003},
           {0.0045, 0.0005, -0.0025, 0.0030, -0.0001, 0.0004, 0.0010}}};
}

}  // namespace lancio::test
