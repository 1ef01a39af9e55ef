// Tests of the ODE arm model (hil/arm): placement, FK vs bodies, gravity, actuation, stops, ball,
// determinism.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <random>

#include <Eigen/Dense>

#include "lancio/sim/arm_world.hpp"

namespace lancio::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
const Eigen::Vector3d kSetup(0.1141, 0.5582, 0.2639);

using Q = robot::PerArmJoint<double>;

// Direct implementation of icub-facts.md: H0, then per link rotZ(q + offset) * transZ(D) * transX(A) *
// rotX(alpha).
Eigen::Matrix4d rot_z(double t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m(0, 0) = std::cos(t);
  m(0, 1) = -std::sin(t);
  m(1, 0) = std::sin(t);
  m(1, 1) = std::cos(t);
  return m;
}
Eigen::Matrix4d rot_x(double t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m(1, 1) = std::cos(t);
  m(1, 2) = -std::sin(t);
  m(2, 1) = std::sin(t);
  m(2, 2) = std::cos(t);
  return m;
}
Eigen::Matrix4d trans(double x, double y, double z) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m(0, 3) = x;
  m(1, 3) = y;
  m(2, 3) = z;
  return m;
}
Eigen::Vector3d reference_palm_root(const Q& q) {
  // A, D, alpha, offset (icub-facts.md table, left_v2).
  const double t[10][4] = {{0.032, 0, kPi / 2, 0},
                           {0, -0.0055, kPi / 2, -kPi / 2},
                           {0.0233647, -0.1433, -kPi / 2, 105 * kDeg},
                           {0, 0.10774, -kPi / 2, kPi / 2},
                           {0, 0, kPi / 2, -kPi / 2},
                           {0.015, 0.15228, -kPi / 2, 75 * kDeg},
                           {-0.015, 0, kPi / 2, 0},
                           {0, 0.1413, kPi / 2, -kPi / 2},
                           {0, 0, kPi / 2, kPi / 2},
                           {0.0625, -0.02598, 0, 0}};
  Eigen::Matrix4d h;
  h << 0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0, 0, 0, 0, 1;
  for (int j = 0; j < 10; ++j) {
    const double qj = j < 3 ? 0.0 : q[j - 3];
    h = h * rot_z(qj + t[j][3]) * trans(0, 0, t[j][1]) * trans(t[j][0], 0, 0) * rot_x(t[j][2]);
  }
  return h.block<3, 1>(0, 3);
}

Q random_posture(std::mt19937& rng, double margin = 5 * kDeg) {
  Q q{};
  for (int k = 0; k < robot::kArmJoints; ++k) {
    std::uniform_real_distribution<double> d(ArmWorld::lower_limit(k) + margin,
                                             ArmWorld::upper_limit(k) - margin);
    q[k] = d(rng);
  }
  return q;
}

Q arm_positions(const ArmWorld& w) {
  Q q{};
  for (int k = 0; k < robot::kArmJoints; ++k) q[k] = w.position(k);
  return q;
}

// A test-only joint PD, saturated at the boards' TorqueMax (8 Nm joints 0-3, 2 Nm joints 4-6).
constexpr Q kKp{60, 60, 30, 30, 5, 5, 5};
constexpr Q kKd{3, 3, 1.5, 1.5, 0.1, 0.1, 0.1};
constexpr Q kTorqueMax{8, 8, 8, 8, 2, 2, 2};
void pd_hold(ArmWorld& w, const Q& target, const Q& extra = {}) {
  for (int k = 0; k < robot::kArmJoints; ++k) {
    const double u = kKp[k] * (target[k] - w.position(k)) - kKd[k] * w.velocity(k);
    w.set_torque(k, std::clamp(u, -kTorqueMax[k], kTorqueMax[k]) + extra[k]);
  }
}

TEST(ArmWorld, ResetPutsThePalmAtSetup) {
  ArmWorld w;
  const Q setup = ArmWorld::setup_posture();
  EXPECT_LT((w.palm() - kSetup).norm(), 1e-3);
  EXPECT_LT((palm_forward_kinematics(setup) - kSetup).norm(), 1e-12);
  EXPECT_LT((w.palm() - palm_forward_kinematics(setup)).norm(), 1e-4);
  for (int k = 0; k < robot::kArmJoints; ++k) {
    EXPECT_NEAR(w.position(k), setup[k], 1e-9) << k;
    EXPECT_EQ(w.velocity(k), 0.0);
    EXPECT_EQ(w.torque(k), 0.0);
  }
  EXPECT_EQ(w.time(), 0.0);
  EXPECT_EQ(w.ball_state(), BallState::held);
  EXPECT_FALSE(w.landing_point().has_value());
  const double closed[9] = {0, 90, 50, 50, 50, 60, 50, 70, 150};
  for (int h = 0; h < 9; ++h) EXPECT_NEAR(w.position(7 + h), closed[h] * kDeg, 1e-12);
}

TEST(ArmWorld, PlacementIsAProperRotationWithTheLeftArmAtPositiveX) {
  const Eigen::Matrix3d r = root_rotation();
  EXPECT_LT((r * r.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-15);
  EXPECT_NEAR(r.determinant(), 1.0, 1e-15);
  // Root z (up) is world Y; root -x (forward) is world Z.
  EXPECT_LT((r * Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitY()).norm(), 1e-15);
  EXPECT_LT((r * -Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitZ()).norm(), 1e-15);
  const Eigen::Vector3d palm = palm_forward_kinematics(ArmWorld::setup_posture());
  const Eigen::Vector3d root = root_translation();
  EXPECT_GT(palm.x() - root.x(), 0.1);   // left arm: at +X
  EXPECT_GT(palm.z() - root.z(), 0.25);  // in front of the robot
}

TEST(ArmWorld, ForwardKinematicsMatchesTheDhFormula) {
  std::mt19937 rng(1);
  for (int i = 0; i < 200; ++i) {
    const Q q = random_posture(rng, 0.0);
    const Eigen::Vector3d expected = root_rotation() * reference_palm_root(q) + root_translation();
    EXPECT_LT((palm_forward_kinematics(q) - expected).norm(), 1e-12);
  }
}

TEST(ArmWorld, BodiesAgreeWithForwardKinematicsAtRandomPostures) {
  ArmWorld w;
  std::mt19937 rng(2);
  for (int i = 0; i < 50; ++i) {
    const Q q = random_posture(rng);
    w.set_arm_state(q);
    for (int k = 0; k < robot::kArmJoints; ++k) EXPECT_NEAR(w.position(k), q[k], 1e-9) << k;
    EXPECT_LT((w.palm() - palm_forward_kinematics(q)).norm(), 1e-9);
  }
}

TEST(ArmWorld, BodiesAgreeWithForwardKinematicsWhileMoving) {
  ArmWorld w;
  std::mt19937 rng(3);
  double worst = 0.0;
  for (int i = 0; i < 5; ++i) {
    const Q target = random_posture(rng, 10 * kDeg);
    for (int n = 0; n < 1000; ++n) {  // moved there and held by a PD
      pd_hold(w, target);
      w.step();
      worst = std::max(worst, (w.palm() - palm_forward_kinematics(arm_positions(w))).norm());
    }
    for (int k = 0; k < robot::kArmJoints; ++k) EXPECT_NEAR(w.position(k), target[k], 0.15) << k;
  }
  std::printf("worst palm - FK while moving %.3g m\n", worst);
  EXPECT_LT(worst, 1e-4);
}

TEST(ArmWorld, ZeroTorqueFallsUnderGravity) {
  // Fact: at the setup posture gravity drives shoulder pitch POSITIVE (a more negative pitch raises the arm
  // forward), so with zero torque q0 grows and the palm drops.
  const Q setup = ArmWorld::setup_posture();
  Q up = setup;
  up[0] -= 1 * kDeg;
  EXPECT_GT(palm_forward_kinematics(up).y(), palm_forward_kinematics(setup).y());
  ArmWorld w(ArmParams{});
  for (int n = 0; n < 100; ++n) w.step();
  EXPECT_GT(w.velocity(0), 0.1);
  EXPECT_GT(w.position(0), setup[0] + 0.5 * kDeg);
  EXPECT_LT(w.palm().y(), kSetup.y() - 0.005);
}

TEST(ArmWorld, PositiveTorqueAcceleratesPositively) {
  const Q setup = ArmWorld::setup_posture();
  for (int j = 0; j < robot::kArmJoints; ++j) {
    ArmWorld held, pushed;
    Q extra{};
    extra[j] = j < 4 ? 1.0 : 0.2;    // Nm, on top of the same gravity-compensating PD hold
    for (int n = 0; n < 500; ++n) {  // settle both
      pd_hold(held, setup);
      pd_hold(pushed, setup);
      held.step();
      pushed.step();
    }
    for (int n = 0; n < 20; ++n) {
      pd_hold(held, setup);
      pd_hold(pushed, setup, extra);
      held.step();
      pushed.step();
    }
    EXPECT_GT(pushed.velocity(j) - held.velocity(j), 0.01) << "joint " << j;
    EXPECT_GT(pushed.position(j) - held.position(j), 0.0) << "joint " << j;
  }
}

TEST(ArmWorld, StopsHoldUnderLargeTorques) {
  ArmWorld w;
  // Twice the boards' TorqueMax (8 Nm joints 0-3, 2 Nm joints 4-6), both ways, every joint at once.
  const Q big{16, 16, 16, 16, 4, 4, 4};
  double worst = 0.0;
  Q settled{};
  for (double sign : {1.0, -1.0, 1.0}) {
    for (int k = 0; k < robot::kArmJoints; ++k) w.set_torque(k, sign * big[k]);
    for (int n = 0; n < 1500; ++n) {
      w.step();
      for (int k = 0; k < robot::kArmJoints; ++k) {
        const double q = w.position(k);
        worst = std::max({worst, ArmWorld::lower_limit(k) - q, q - ArmWorld::upper_limit(k)});
      }
    }
    for (int k = 0; k < robot::kArmJoints; ++k)
      settled[k] =
          sign > 0 ? w.position(k) - ArmWorld::upper_limit(k) : ArmWorld::lower_limit(k) - w.position(k);
  }
  std::printf("worst stop penetration %.4f deg\n", worst / kDeg);
  EXPECT_LT(worst, 2.0 * kDeg);  // transient penetration while hitting the stop (about v * dt)
  for (int k = 0; k < robot::kArmJoints; ++k) EXPECT_LT(settled[k], 0.05 * kDeg) << k;  // resting on a stop
  EXPECT_LT((w.palm() - palm_forward_kinematics(arm_positions(w))).norm(), 1e-4);
}

TEST(ArmWorld, BallStaysInThePalmThenFliesOnTheParabola) {
  ArmWorld w;
  const Q setup = ArmWorld::setup_posture();
  Q target = setup;
  target[0] -= 40 * kDeg;  // swing forward-up
  target[3] -= 30 * kDeg;
  for (int n = 0; n < 150; ++n) {
    pd_hold(w, target);
    w.step();
    ASSERT_EQ(w.ball_state(), BallState::held);
    ASSERT_LT((w.ball_position() - w.palm()).norm(), 1e-3);
  }
  const Eigen::Vector3d p0 = w.palm();
  const Eigen::Vector3d v0 = w.palm_velocity();
  ASSERT_GT(v0.norm(), 0.3);  // really thrown
  EXPECT_LT((w.ball_velocity() - v0).norm(), 1e-3);
  const double t0 = w.time();
  w.release_ball();
  EXPECT_EQ(w.ball_state(), BallState::flying);
  const Eigen::Vector3d g(0, -9.81, 0);
  while (w.ball_state() == BallState::flying && w.time() < 5.0) {
    pd_hold(w, target);
    w.step();
    if (w.ball_state() != BallState::flying) break;
    const double t = w.time() - t0;
    EXPECT_LT((w.ball_position() - (p0 + v0 * t + 0.5 * g * t * t)).norm(), 1e-9);
  }
  ASSERT_EQ(w.ball_state(), BallState::landed);
  ASSERT_TRUE(w.landing_point().has_value());
  const Eigen::Vector3d l = *w.landing_point();
  EXPECT_EQ(l.y(), 0.0);
  const double tl = (v0.y() + std::sqrt(v0.y() * v0.y() + 2 * 9.81 * p0.y())) / 9.81;
  EXPECT_LT((l - (p0 + v0 * tl + 0.5 * g * tl * tl)).norm(), 1e-9);
  EXPECT_NEAR(l.y(), 0.0, 1e-12);
  // It stays where it landed.
  for (int n = 0; n < 100; ++n) w.step();
  EXPECT_EQ(w.ball_position(), l);
  EXPECT_EQ(w.ball_velocity(), Eigen::Vector3d::Zero());
  // reset puts it back in the hand.
  w.reset();
  EXPECT_EQ(w.ball_state(), BallState::held);
  EXPECT_FALSE(w.landing_point().has_value());
  EXPECT_LT((w.ball_position() - kSetup).norm(), 1e-3);
}

TEST(ArmWorld, HandIsKinematicWithinItsLimits) {
  ArmWorld w;
  const double open[9] = {20, 10, 10, 10, 10, 10, 10, 10, 10};
  for (int h = 0; h < 9; ++h) w.set_hand_position(7 + h, open[h] * kDeg);
  w.step();
  for (int h = 0; h < 9; ++h) EXPECT_NEAR(w.position(7 + h), open[h] * kDeg, 1e-12);
  EXPECT_NEAR(w.velocity(7), 20 * kDeg / ArmWorld::kStep, 1e-6);  // 0 -> 20 deg in one step
  w.step();
  EXPECT_EQ(w.velocity(7), 0.0);
  w.set_hand_position(15, 10.0);
  EXPECT_NEAR(w.position(15), ArmWorld::upper_limit(15), 1e-12);
  EXPECT_NEAR(ArmWorld::upper_limit(15), 270 * kDeg, 1e-12);
  EXPECT_NEAR(ArmWorld::lower_limit(8), 10 * kDeg, 1e-12);
  EXPECT_THROW(w.set_hand_position(3, 0.0), std::out_of_range);
  EXPECT_THROW(w.set_torque(7, 0.0), std::out_of_range);
}

TEST(ArmWorld, RealArmLimits) {
  const double lo[7] = {-95.5, 9, -32, 15, -60, -80, -20};
  const double hi[7] = {8, 160, 80, 106, 60, 25, 25};
  for (int k = 0; k < robot::kArmJoints; ++k) {
    EXPECT_NEAR(ArmWorld::lower_limit(k), lo[k] * kDeg, 1e-12);
    EXPECT_NEAR(ArmWorld::upper_limit(k), hi[k] * kDeg, 1e-12);
  }
}

TEST(ArmWorld, ParamsChangeTheArm) {
  ArmParams p;
  p.initial_offset_rad[3] = 5 * kDeg;
  ArmWorld shifted(p);
  EXPECT_NEAR(shifted.position(3), ArmWorld::setup_posture()[3] + 5 * kDeg, 1e-9);
  ArmParams heavy;
  heavy.mass_scale = 1.5;
  ArmWorld a, b(heavy);
  for (int n = 0; n < 100; ++n) {
    for (ArmWorld* w : {&a, &b}) {
      w->set_torque(0, -4.0);  // the same motor torque, against gravity
      w->step();
    }
  }
  EXPECT_GT(b.position(0), a.position(0));  // the heavier arm is held up less
  EXPECT_THROW(ArmWorld(ArmParams{.mass_scale = 0.0}), std::invalid_argument);
}

TEST(ArmWorld, Deterministic) {
  auto run = [] {
    ArmWorld w;
    std::array<double, 3 * 7 + 3> out{};
    for (int n = 0; n < 2000; ++n) {
      for (int k = 0; k < robot::kArmJoints; ++k) w.set_torque(k, 2.0 * std::sin(0.003 * n * (k + 1)) - 1.0);
      if (n == 1200) w.release_ball();
      w.step();
    }
    for (int k = 0; k < robot::kArmJoints; ++k) {
      out[k] = w.position(k);
      out[7 + k] = w.velocity(k);
    }
    const Eigen::Vector3d p = w.palm(), b = w.ball_position();
    for (int i = 0; i < 3; ++i) out[14 + i] = p[i], out[17 + i] = b[i];
    return out;
  };
  const auto a = run(), b = run();
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i], b[i]) << i;  // bit-identical
  // And reset() gives the same as a fresh world.
  ArmWorld w;
  for (int n = 0; n < 300; ++n) {
    w.set_torque(0, 3.0);
    w.step();
  }
  w.reset();
  ArmWorld fresh;
  for (int n = 0; n < 300; ++n) {
    w.step();
    fresh.step();
  }
  for (int k = 0; k < robot::kArmJoints; ++k) EXPECT_EQ(w.position(k), fresh.position(k)) << k;
}

}  // namespace
}  // namespace lancio::sim
