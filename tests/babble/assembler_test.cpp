// Building a babbling Trial from lancio-rt's telemetry (host/babble TrialAssembler): step alignment, the
// interruptions (safety-zone margin, joint margin), faults, lost records.
#include <gtest/gtest.h>

#include <cmath>

#include "lancio/host/babble.hpp"

namespace {
using namespace lancio;
using V = babble::TrialAssembler::Verdict;
namespace tf = command::telemetry_flag;

babble::Limits limits() {
  return babble::limits_of(babble::GeneratorConfig{}, 0.005, 0.1);
}

command::TelemetrySample at_step(std::uint64_t tick, int step) {
  command::TelemetrySample s;
  s.tick = tick;
  s.plan_step = step;
  s.state = 4;
  s.phase = 2;
  s.flags = tf::commands_sent | tf::palm_valid;
  const robot::PerArmJoint<double> setup = robot::kSetupDeg;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    s.commands[static_cast<std::size_t>(j)] = step * 0.1 + j;
    s.joint_deg[static_cast<std::size_t>(j)] = setup[static_cast<std::size_t>(j)] + step * 0.01;
  }
  s.measured_palm = {0.1141, 0.5582 + step * 1e-4, 0.2639};
  return s;
}

command::TelemetrySample setup_move(std::uint64_t tick) {
  auto s = at_step(tick, 0);
  s.plan_step = -1;
  s.phase = 1;
  s.flags = tf::palm_valid;
  return s;
}

TEST(Assembler, RecordsEveryStepInOrder) {
  dataset::TrialMeta m;
  m.index = 9;
  babble::TrialAssembler a(m, 5, limits(), 100, 0);
  EXPECT_EQ(a.feed(at_step(99, 3)), V::pending);  // before the start: ignored
  EXPECT_EQ(a.feed(setup_move(101)), V::pending);
  EXPECT_EQ(a.feed(setup_move(102)), V::pending);
  for (int k = 0; k < 4; ++k) EXPECT_EQ(a.feed(at_step(103 + k, k)), V::pending);
  EXPECT_EQ(a.feed(at_step(107, 4)), V::complete);
  const auto& t = a.trial();
  EXPECT_EQ(t.meta.index, 9u);
  ASSERT_EQ(t.steps.size(), 5u);
  for (int k = 0; k < 5; ++k) {
    EXPECT_DOUBLE_EQ(t.steps[static_cast<std::size_t>(k)].command[2], k * 0.1 + 2);     // u(k)
    EXPECT_DOUBLE_EQ(t.steps[static_cast<std::size_t>(k)].joints[0], -30 + k * 0.01);   // q(k)
    EXPECT_DOUBLE_EQ(t.steps[static_cast<std::size_t>(k)].palm[1], 0.5582 + k * 1e-4);  // y(k)
  }
  EXPECT_EQ(a.first_tick(), 103u);
  EXPECT_EQ(a.last_tick(), 107u);
}

TEST(Assembler, PalmNearTheZoneIsDiscarded) {
  babble::TrialAssembler a({}, 100, limits(), 0, 0);
  EXPECT_EQ(a.feed(at_step(1, 0)), V::pending);
  auto s = at_step(2, 1);
  s.measured_palm[1] = 0.474;  // within 5 mm of 0.47
  EXPECT_EQ(a.feed(s), V::discard);
  EXPECT_EQ(a.reason(), "left the safety zone (Y below 0.47 m)");
  EXPECT_EQ(a.trial().steps.size(), 2u);  // the steps up to the interruption

  babble::TrialAssembler b({}, 100, limits(), 0, 0);
  s = at_step(1, 0);
  s.measured_palm[1] = 0.797;
  EXPECT_EQ(b.feed(s), V::discard);
  EXPECT_EQ(b.reason(), "left the safety zone (Y above 0.80 m)");
}

TEST(Assembler, LooksAheadByTheLastVelocity) {
  // Falling 5 mm per tick from 0.55: at 0.52 the palm is 50 mm above the bound, but 0.1 s ahead it is below.
  babble::TrialAssembler a({}, 100, limits(), 0, 0);
  for (int k = 0; k < robot::kArmJoints; ++k) {
    auto s = at_step(static_cast<std::uint64_t>(1 + k), k);
    s.measured_palm[1] = 0.55 - 0.005 * k;
    const auto v = a.feed(s);
    const double ahead = s.measured_palm[1] - 0.005 * 10;
    if (ahead < 0.475) {
      EXPECT_EQ(v, V::discard) << k;
      EXPECT_EQ(a.reason(), "left the safety zone (Y below 0.47 m)");
      EXPECT_EQ(k, 6);  // 0.525 - 0.05 = 0.475 is not yet inside the margin, 0.52 - 0.05 is
      break;
    }
    EXPECT_EQ(v, V::pending) << k;
  }
  // A joint moving 1 deg per tick towards its limit: stopped 10 deg early.
  babble::TrialAssembler b({}, 100, limits(), 0, 0);
  for (int k = 0; k < 20; ++k) {
    auto s = at_step(static_cast<std::uint64_t>(1 + k), k);
    s.joint_deg[3] = 80.0 + k;  // soft max 104 - margin 5 = 99
    if (b.feed(s) == V::discard) {
      EXPECT_EQ(b.reason(), "near the limit of joint 3");
      EXPECT_EQ(k, 10);  // 90 + 10 > 99
      break;
    }
    ASSERT_LT(k, 19);
  }
  // No lookahead: only the measured value counts.
  auto l = limits();
  l.lookahead_s = 0;
  babble::TrialAssembler c({}, 100, l, 0, 0);
  for (int k = 0; k < 5; ++k) {
    auto s = at_step(static_cast<std::uint64_t>(1 + k), k);
    s.measured_palm[1] = 0.55 - 0.01 * k;
    EXPECT_EQ(c.feed(s), V::pending);
  }
}

TEST(Assembler, JointNearItsLimitIsDiscarded) {
  babble::TrialAssembler a({}, 100, limits(), 0, 0);
  auto s = at_step(1, 0);
  s.joint_deg[1] = 15.9;  // soft min 11 + margin 5 = 16
  EXPECT_EQ(a.feed(s), V::discard);
  EXPECT_EQ(a.reason(), "near the limit of joint 1");
  babble::TrialAssembler b({}, 100, limits(), 0, 0);
  s = at_step(1, 0);
  s.joint_deg[6] = 18.1;  // soft max 23 - 5
  EXPECT_EQ(b.feed(s), V::discard);
  EXPECT_EQ(b.reason(), "near the limit of joint 6");
  babble::TrialAssembler c({}, 100, limits(), 0, 0);
  s = at_step(1, 0);
  s.joint_deg[6] = 17.9;
  EXPECT_EQ(c.feed(s), V::pending);
}

TEST(Assembler, FaultsLostRecordsAndEarlyEnds) {
  babble::TrialAssembler a({}, 100, limits(), 0, 0);
  EXPECT_EQ(a.feed(at_step(1, 0)), V::pending);
  auto f = setup_move(2);
  f.state = 6;
  f.fault = 3;
  EXPECT_EQ(a.feed(f), V::fault);

  babble::TrialAssembler b({}, 100, limits(), 0, 5);
  auto s = at_step(1, 0);
  s.dropped = 7;
  EXPECT_EQ(b.feed(s), V::lost);

  babble::TrialAssembler c({}, 100, limits(), 0, 0);
  EXPECT_EQ(c.feed(at_step(1, 0)), V::pending);
  EXPECT_EQ(c.feed(at_step(2, 2)), V::lost);  // step 1 missing

  babble::TrialAssembler d({}, 100, limits(), 0, 0);
  EXPECT_EQ(d.feed(at_step(1, 0)), V::pending);
  auto held = setup_move(2);
  held.state = 5;
  held.phase = 3;
  EXPECT_EQ(d.feed(held), V::ended_early);

  babble::TrialAssembler e({}, 100, limits(), 0, 0);
  s = at_step(1, 0);
  s.flags &= ~tf::palm_valid;
  s.measured_palm = {NAN, NAN, NAN};
  EXPECT_EQ(e.feed(s), V::lost);
}

TEST(Assembler, ClassifiesFaults) {
  const auto l = limits();
  EXPECT_EQ(babble::classify_fault("safety_zone_measured", "measured palm ...", {0.1, 0.46, 0.2}, l),
            "left the safety zone (Y below 0.47 m)");
  EXPECT_EQ(babble::classify_fault("safety_zone_measured", "", {0.1, 0.81, 0.2}, l),
            "left the safety zone (Y above 0.80 m)");
  EXPECT_EQ(babble::classify_fault("joint_limit",
                                   "joint 3 at 104.2 deg, outside its soft limits [17.0, 104.0]", {}, l),
            "near the limit of joint 3");
  EXPECT_FALSE(babble::classify_fault("board_silent", "board 3 ...", {}, l).has_value());
  EXPECT_FALSE(babble::classify_fault("tracker_silent", "", {}, l).has_value());
}

}  // namespace
