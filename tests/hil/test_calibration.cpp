// (h) The icub profile's calibration, measured over the bus: one 1 s command sequence repeated 20 times from
// the setup posture (seeds 1..20); the final palm positions' distances to their mean have mean 6.4 +- 1.0 mm
// and sd 2.4 +- 1.0 mm (the thesis's repeatability on the real robot).
#include <gtest/gtest.h>

#include <cstdio>

#include "hil_fixture.hpp"

namespace lancio::hil::test {
namespace {

struct Final {
  Vec3 palm, truth;
};

// The sequence: shoulder pitch, shoulder roll, elbow and wrist pitch in velocity mode, a VELOCITY_MOVE every
// tick for 1 s (100 ticks), moving the palm forward/up and back a little.
Final run_sequence(unsigned seed) {
  Session s(options("icub", seed));
  for (int j : {0, 1, 3, 5}) s.m().set_mode(j, can::ControlMode::velocity);
  for (int i = 0; i < 100; ++i) {
    const double t = i * 0.01;
    s.m().velocity_move(0, t < 0.6 ? -20.0 : 0.0, 300.0);
    s.m().velocity_move(1, t < 0.5 ? 10.0 : -5.0, 300.0);
    s.m().velocity_move(3, t < 0.6 ? 25.0 : -10.0, 300.0);
    s.m().velocity_move(5, -10.0, 300.0);
    s.m().tick();
  }
  return {s.m().state().palm, s.m().state().truth};
}

std::pair<double, double> spread(const std::vector<Vec3>& points) {
  Vec3 c;
  for (const auto& p : points) {
    c.x += p.x / static_cast<double>(points.size());
    c.y += p.y / static_cast<double>(points.size());
    c.z += p.z / static_cast<double>(points.size());
  }
  std::vector<double> d;
  for (const auto& p : points) d.push_back(distance(p, c) * 1000.0);
  return {mean(d), stddev(d)};
}

TEST(HilCalibration, IcubRepeatabilityMatchesTheThesis) {
  std::vector<Vec3> palms, truths;
  for (unsigned seed = 1; seed <= 20; ++seed) {
    const Final f = run_sequence(seed);
    palms.push_back(f.palm);
    truths.push_back(f.truth);
    std::printf("seed %2u: palm (%.4f, %.4f, %.4f) truth (%.4f, %.4f, %.4f) m\n", seed, f.palm.x, f.palm.y,
                f.palm.z, f.truth.x, f.truth.y, f.truth.z);
  }
  const auto [pm, ps] = spread(palms);
  const auto [tm, ts] = spread(truths);
  std::printf("distance to the mean, PALM (tracker): mean %.2f mm, sd %.2f mm\n", pm, ps);
  std::printf("distance to the mean, TRUTH:          mean %.2f mm, sd %.2f mm\n", tm, ts);
  // The tracker's PALM frame is what a user measures over the bus.
  EXPECT_NEAR(pm, 6.4, 1.0);
  EXPECT_NEAR(ps, 2.4, 1.0);
}

}  // namespace
}  // namespace lancio::hil::test
