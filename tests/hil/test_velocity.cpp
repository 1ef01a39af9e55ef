// (b) VELOCITY_MOVE at v on each arm joint 0..6 gives joint speed v +- 5 % after the ramp (POSITION frames).
// (c) When the commands stop, the joint stops within the velocity timeout (100 ms) plus one tick.
#include <gtest/gtest.h>

#include <cstdio>

#include "hil_fixture.hpp"

namespace lancio::hil::test {
namespace {

constexpr double kSpeed = 10.0;  // deg/s
constexpr double kAcc = 100.0;   // deg/s^2: 0.1 s ramp
constexpr int kMoveTicks = 80;   // 0.8 s of commands
constexpr double kDt = 0.01;

struct VelocityRun {
  std::vector<double> pos;  // joint position after each tick, deg
  std::vector<double> vel;  // VELOCITY frame, deg/s
  double direction = 1;
  int last_command_tick = 0;  // index in pos of the tick that applied the last VELOCITY_MOVE
};

// Starts a sim, moves `joint` towards its farther limit at kSpeed for kMoveTicks ticks (a VELOCITY_MOVE
// before every tick), then sends nothing for `after` ticks.
VelocityRun velocity_run(int joint, int after) {
  Session s(options());
  VelocityRun r;
  const auto& first = s.m().tick();
  const double q0 = first.position(joint);
  r.direction = (kUpperDeg[joint] - q0) > (q0 - kLowerDeg[joint]) ? 1.0 : -1.0;
  const double room = r.direction > 0 ? kUpperDeg[joint] - q0 : q0 - kLowerDeg[joint];
  EXPECT_GT(room, kSpeed * (kMoveTicks + 20) * kDt + 2)
      << "joint " << joint << " at " << q0 << " deg has no room";
  s.m().set_mode(joint, can::ControlMode::velocity);
  r.pos.push_back(q0);
  r.vel.push_back(first.joints[joint].velocity_deg_s);
  for (int i = 0; i < kMoveTicks + after; ++i) {
    if (i < kMoveTicks) {
      s.m().velocity_move(joint, r.direction * kSpeed, kAcc);
      r.last_command_tick = static_cast<int>(r.pos.size());
    }
    const auto& st = s.m().tick();
    r.pos.push_back(st.position(joint));
    r.vel.push_back(st.joints[joint].velocity_deg_s);
  }
  return r;
}

class HilVelocity : public ::testing::TestWithParam<int> {};

TEST_P(HilVelocity, SpeedMatchesTheCommandAfterTheRamp) {
  const int joint = GetParam();
  const VelocityRun r = velocity_run(joint, 0);
  // The ramp takes v / acc = 0.1 s; measure from 0.3 s to the end of the commands (0.8 s).
  const int a = 30, b = kMoveTicks;
  const double speed = (r.pos[b] - r.pos[a]) / ((b - a) * kDt);
  std::printf("joint %d: commanded %+.2f deg/s, measured %+.3f deg/s over %.2f s (%.2f%%)\n", joint,
              r.direction * kSpeed, speed, (b - a) * kDt, 100.0 * (speed / (r.direction * kSpeed) - 1.0));
  EXPECT_NEAR(speed, r.direction * kSpeed, 0.05 * kSpeed) << "joint " << joint;
  // The VELOCITY frames agree (averaged over the same window).
  double v = 0;
  for (int i = a + 1; i <= b; ++i) v += r.vel[i];
  v /= (b - a);
  EXPECT_NEAR(v, r.direction * kSpeed, 0.05 * kSpeed) << "joint " << joint << " VELOCITY frames";
}

TEST_P(HilVelocity, StopsWithinTheVelocityTimeoutPlusOneTick) {
  const int joint = GetParam();
  const int after = 40;  // 0.4 s without commands
  const VelocityRun r = velocity_run(joint, after);
  // The command applied last started tick L = last_command_tick (sim time L * dt); pos[i] is the position at
  // the end of tick i, speed_at(i) the mean speed during tick i. "Moving" = faster than 20 % of v (4 encoder
  // quanta of 0.0055 deg per tick; a stiff, gravity-loaded joint settles by a quantum or two after the stop).
  const auto speed_at = [&](int i) { return (r.pos[i] - r.pos[i - 1]) / kDt; };
  const int L = r.last_command_tick;
  int still = static_cast<int>(r.pos.size());  // first tick from which the joint never moves again
  while (still - 1 > L && std::abs(speed_at(still - 1)) < 0.2 * kSpeed) --still;
  const double stop_after = (still - L) * kDt;  // start of the first still tick - command time
  const double travel = std::abs(r.pos.back() - r.pos[L - 1]);  // from the start of the last command's tick
  std::string series;
  for (int i = L - 1; i < static_cast<int>(r.pos.size()) && i < L + 25; ++i) {
    char buf[48];
    std::snprintf(buf, sizeof buf, "%s%+.2f", i == L ? " | " : " ", speed_at(i));
    series += buf;
  }
  std::printf(
      "joint %d: stopped %.3f s after the last VELOCITY_MOVE, travelled %.3f deg after it (v * 100 ms = "
      "%.3f)\n",
      joint, stop_after, travel, kSpeed * 0.1);
  EXPECT_LE(stop_after, 0.100 + kDt + 1e-9)
      << "joint " << joint << ": per-tick speed (deg/s), | = the last command's tick:" << series;
  // It stays where it stopped.
  const double creep = std::abs(r.pos.back() - r.pos[r.pos.size() - 20]);
  EXPECT_LT(creep, 0.03) << "joint " << joint << " creeps after the stop";
  // It did not stop early either: the watchdog waits the full timeout, and the speed was kept until then.
  EXPECT_NEAR(travel, kSpeed * 0.1, 0.15 * kSpeed * 0.1) << "joint " << joint << series;
  EXPECT_GT(std::abs(speed_at(L + 9)), 0.9 * kSpeed)
      << "joint " << joint << " slowed before the timeout" << series;
}

INSTANTIATE_TEST_SUITE_P(ArmJoints, HilVelocity, ::testing::Range(0, 7));

}  // namespace
}  // namespace lancio::hil::test
