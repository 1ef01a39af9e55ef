// (g) Lockstep is not paced: 1000 ticks take less wall time than the 10 s they simulate. Two runs with the
// same seed on the `ideal` profile give identical palm traces.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>

#include "hil_fixture.hpp"

namespace lancio::hil::test {
namespace {

// A fixed command sequence on three arm joints; returns the PALM and TRUTH frames of every tick.
std::vector<std::array<double, 6>> palm_trace(const std::string& profile, unsigned seed, int ticks) {
  Session s(options(profile, seed));
  for (int j : {0, 3, 5}) s.m().set_mode(j, can::ControlMode::velocity);
  std::vector<std::array<double, 6>> trace;
  for (int i = 0; i < ticks; ++i) {
    const double sign = i < ticks / 2 ? 1.0 : -1.0;
    s.m().velocity_move(0, -8.0 * sign, 200.0);
    s.m().velocity_move(3, 12.0 * sign, 200.0);
    s.m().velocity_move(5, -6.0 * sign, 200.0);
    const auto& st = s.m().tick();
    EXPECT_EQ(st.palm_frames, 1);
    trace.push_back({st.palm.x, st.palm.y, st.palm.z, st.truth.x, st.truth.y, st.truth.z});
  }
  return trace;
}

TEST(HilLockstep, ThousandTicksRunFasterThanRealTime) {
  Session s(options());
  s.m().tick();
  const auto t0 = std::chrono::steady_clock::now();
  const double sim0 = s.m().time_s();
  for (int i = 0; i < 1000; ++i) s.m().tick();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double simulated = s.m().time_s() - sim0;
  std::printf("1000 ticks: %.2f s simulated in %.3f s wall: speed factor %.1f\n", simulated, wall,
              simulated / wall);
  EXPECT_NEAR(simulated, 10.0, 1e-9);
  EXPECT_GT(simulated / wall, 1.0);
}

TEST(HilLockstep, SameSeedOnIdealGivesIdenticalPalmTraces) {
  const auto a = palm_trace("ideal", 42, 150);
  const auto b = palm_trace("ideal", 42, 150);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) ASSERT_EQ(a[i], b[i]) << "tick " << i;
  // And the trace is a real motion, not a frozen arm.
  const double moved = distance(Vec3{a.front()[0], a.front()[1], a.front()[2]},
                                Vec3{a[a.size() / 2][0], a[a.size() / 2][1], a[a.size() / 2][2]});
  std::printf("palm moved %.4f m in the first half\n", moved);
  EXPECT_GT(moved, 0.02);
}

TEST(HilLockstep, SameSeedOnIcubAlsoRepeatsAndAnotherSeedDiffers) {
  const auto a = palm_trace("icub", 5, 60);
  const auto b = palm_trace("icub", 5, 60);
  const auto c = palm_trace("icub", 6, 60);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
}

}  // namespace
}  // namespace lancio::hil::test
