// (e) Torque mode on shoulder pitch (joint 0): the joint moves the way the torque pushes, and gravity pulls
// it (palm down) at zero torque.
#include <gtest/gtest.h>

#include <cstdio>

#include "hil_fixture.hpp"

namespace lancio::hil::test {
namespace {

struct Outcome {
  double dq = 0;  // deg, change of shoulder pitch
  double dy = 0;  // m, change of the palm height (TRUTH)
  double torque =
      0;  // Nm, what the TORQUE frame reported after the first tick (slow enough for the motor to give it)
};

// From the setup posture: joint 0 in torque mode at `nm` for `ticks`; the other joints keep holding.
Outcome push(double nm, int ticks) {
  Session s(options());
  const TickState start = s.m().tick();
  s.m().set_mode(0, can::ControlMode::torque);
  double early = 0;
  for (int i = 0; i < ticks; ++i) {
    s.m().torque(0, nm);
    s.m().tick();
    // Later the joint is fast and the motor's speed ceiling (hil/sim/README.md) gives it less than asked.
    if (i == 0) early = s.m().state().joints[0].torque_nm;
  }
  const auto& end = s.m().state();
  EXPECT_EQ(end.joints[0].mode, can::ControlMode::torque) << "STATUS should report torque mode";
  return {end.position(0) - start.position(0), end.truth.y - start.truth.y, early};
}

TEST(HilTorque, ShoulderPitchMovesTheWayTheTorquePushes) {
  const Outcome up = push(+6.0, 20);
  const Outcome down = push(-6.0, 20);
  std::printf("+6 Nm: dq %+.2f deg, palm dy %+.4f m, reported %.2f Nm\n", up.dq, up.dy, up.torque);
  std::printf("-6 Nm: dq %+.2f deg, palm dy %+.4f m, reported %.2f Nm\n", down.dq, down.dy, down.torque);
  EXPECT_GT(up.dq, 1.0);
  EXPECT_LT(down.dq, -1.0);
  EXPECT_NEAR(up.torque, 6.0, 0.01);
  EXPECT_NEAR(down.torque, -6.0, 0.01);
}

TEST(HilTorque, GravityPullsTheArmDownAtZeroTorque) {
  const Outcome zero = push(0.0, 10);  // 0.1 s: falling, not yet at the limit
  std::printf("0 Nm: dq %+.2f deg, palm dy %+.4f m\n", zero.dq, zero.dy);
  EXPECT_GT(std::abs(zero.dq), 1.0) << "gravity did not move the unpowered joint";
  EXPECT_LT(zero.dy, -0.005) << "the palm should fall";
  // A positive torque opposes gravity less than a negative one (or the other way round): the signs tell which
  // way gravity acts, and zero torque must fall the same way as the torque that helps gravity.
  const Outcome helping = push(zero.dq > 0 ? +3.0 : -3.0, 10);
  std::printf("%+.0f Nm (with gravity): dq %+.2f deg\n", zero.dq > 0 ? 3.0 : -3.0, helping.dq);
  EXPECT_GT(std::abs(helping.dq), std::abs(zero.dq));
}

}  // namespace
}  // namespace lancio::hil::test
