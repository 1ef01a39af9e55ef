// (d) No joint passes its limits under any command: every arm joint driven hard into both limits, with
// velocity moves and with full torque.
#include <gtest/gtest.h>

#include <cstdio>

#include "hil_fixture.hpp"

namespace lancio::hil::test {
namespace {

constexpr double kToleranceDeg = 0.5;  // an ODE stop is slightly soft; a real overrun is much more

struct Extremes {
  robot::PerArmJoint<double> min{}, max{};
  Extremes() {
    min.fill(1e9);
    max.fill(-1e9);
  }
  void add(const TickState& st) {
    for (int j = 0; j < robot::kArmJoints; ++j) {
      min[j] = std::min(min[j], st.position(j));
      max[j] = std::max(max[j], st.position(j));
    }
  }
};

void expect_inside(const Extremes& e, const char* what) {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    std::printf("%s joint %d: seen [%8.3f, %8.3f] deg, limits [%6.1f, %6.1f]\n", what, j, e.min[j], e.max[j],
                kLowerDeg[j], kUpperDeg[j]);
    EXPECT_GE(e.min[j], kLowerDeg[j] - kToleranceDeg) << what << " joint " << j;
    EXPECT_LE(e.max[j], kUpperDeg[j] + kToleranceDeg) << what << " joint " << j;
  }
}

TEST(HilLimits, VelocityMovesIntoBothLimitsStopAtTheLimits) {
  Session s(options());
  for (int j = 0; j < robot::kArmJoints; ++j) s.m().set_mode(j, can::ControlMode::velocity);
  Extremes e;
  // 100 deg/s for 2.5 s each way covers every range (the largest, shoulder roll, is 151 deg) with time to
  // spare.
  for (double dir : {+1.0, -1.0}) {
    for (int i = 0; i < 250; ++i) {
      for (int j = 0; j < robot::kArmJoints; ++j) s.m().velocity_move(j, dir * 100.0, 1000.0);
      e.add(s.m().tick());
    }
    // Every joint reached (and holds) its limit in this direction.
    for (int j = 0; j < robot::kArmJoints; ++j) {
      const double limit = dir > 0 ? kUpperDeg[j] : kLowerDeg[j];
      EXPECT_NEAR(s.m().state().position(j), limit, 2.0) << "joint " << j << " did not reach its limit";
    }
  }
  expect_inside(e, "velocity");
}

TEST(HilLimits, FullTorqueIntoBothLimitsStopsAtTheLimits) {
  Session s(options());
  for (int j = 0; j < robot::kArmJoints; ++j) s.m().set_mode(j, can::ControlMode::torque);
  Extremes e;
  for (double dir : {+1.0, -1.0}) {
    for (int i = 0; i < 200; ++i) {
      for (int j = 0; j < robot::kArmJoints; ++j) s.m().torque(j, dir * can::kTorqueMaxNm[j]);
      e.add(s.m().tick());
    }
  }
  expect_inside(e, "torque");
  // Torque mode actually drove the joints to the limits (otherwise the test would prove nothing).
  int at_limit = 0;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    if (e.max[j] > kUpperDeg[j] - 2.0) ++at_limit;
    if (e.min[j] < kLowerDeg[j] + 2.0) ++at_limit;
  }
  EXPECT_GE(at_limit, 10) << "few joints reached a limit under full torque";
}

TEST(HilLimits, PositionMoveBeyondTheLimitsStaysInside) {
  Session s(options());
  Extremes e;
  for (double dir : {+1.0, -1.0}) {
    for (int j = 0; j < robot::kArmJoints; ++j)
      s.m().position_move(j, dir > 0 ? kUpperDeg[j] + 30 : kLowerDeg[j] - 30, 100.0);
    for (int i = 0; i < 250; ++i) e.add(s.m().tick());
  }
  expect_inside(e, "position");
}

}  // namespace
}  // namespace lancio::hil::test
