// (f) Hand open over 20 seeds (profile icub): release delay mean in 0.35..0.39 s, none above 0.425 s; the
// ball lands and its landing point is reported (BALL state 2, the sim's candump log and its exit summary).
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <regex>
#include <sstream>

#include "hil_fixture.hpp"
#include "lancio/common/candump_log.hpp"

namespace lancio::hil::test {
namespace {

constexpr double kDt = 0.01;

struct Throw {
  double delay_s = 0;       // hand-open command -> first BALL frame "flying" (middle of that tick)
  double sim_delay_s = -1;  // what the sim's event line says ("ball free in D s"), -1 if none
  bool landed = false;
  Vec3 landing;        // BALL frame with state 2
  std::string output;  // the sim's stdout/stderr
  std::string log;     // the sim's candump log
};

void open_hand(Master& m) {
  for (int j = 7; j <= 15; ++j) m.position_move(j, kHandOpenDeg[j - 7], 100.0);
}

Throw drop_ball(unsigned seed, const std::string& log_path = {}) {
  SimOptions o = options("icub", seed);
  o.log_file = log_path;
  o.quiet = false;  // keep the sim's event lines (hand open, ball released, landed) for the cross-check
  Session s(o);
  Throw t;
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(s.m().tick().ball_state, can::BallState::held) << "seed " << seed << ": ball not held at rest";
  }
  open_hand(s.m());
  const std::uint32_t command_tick =
      s.m().next_tick();  // the tick that applies the command starts at tick*dt
  std::optional<std::uint32_t> flying_tick;
  for (int i = 0; i < 150 && !t.landed; ++i) {
    const auto& st = s.m().tick();
    EXPECT_EQ(st.ball_frames, 1) << "one BALL frame per tick";
    if (!flying_tick && st.ball_state != can::BallState::held) flying_tick = st.tick;
    if (st.ball_state == can::BallState::landed) {
      t.landed = true;
      t.landing = st.ball;
    }
  }
  if (flying_tick) t.delay_s = (*flying_tick + 0.5 - command_tick) * kDt;
  s.sim->stop();
  t.output = s.sim->output();
  std::smatch ev;
  if (std::regex_search(t.output, ev, std::regex(R"(ball free in ([0-9.]+) s)")))
    t.sim_delay_s = std::stod(ev[1]);
  if (!log_path.empty()) {
    std::ifstream in(log_path);
    std::stringstream ss;
    ss << in.rdbuf();
    t.log = ss.str();
  }
  return t;
}

TEST(HilHand, ReleaseDelayOverTwentySeedsAndTheBallLands) {
  std::vector<double> delays;
  double max_delay = 0;
  for (unsigned seed = 1; seed <= 20; ++seed) {
    const Throw t = drop_ball(seed);
    ASSERT_GT(t.delay_s, 0) << "seed " << seed << ": the ball was never released\n" << t.output;
    EXPECT_TRUE(t.landed) << "seed " << seed << ": the ball did not land within 1.5 s";
    EXPECT_NEAR(t.landing.y, 0.0, 0.05) << "seed " << seed << ": landed above the floor?";
    std::printf(
        "seed %2u: release delay %.3f s on the bus (sim says %.3f s), landed at (%.4f, %.4f, %.4f) m\n", seed,
        t.delay_s, t.sim_delay_s, t.landing.x, t.landing.y, t.landing.z);
    // The bus measurement has the tick's resolution: within half a tick (+1 ms step) of what the sim drew.
    if (t.sim_delay_s >= 0) {
      EXPECT_NEAR(t.delay_s, t.sim_delay_s, 0.006) << "seed " << seed;
    }
    delays.push_back(t.delay_s);
    max_delay = std::max(max_delay, t.delay_s);
  }
  const double m = mean(delays);
  std::printf("release delay: mean %.4f s, sd %.4f s, max %.3f s (tick resolution 0.01 s)\n", m,
              stddev(delays), max_delay);
  EXPECT_GE(m, 0.35);
  EXPECT_LE(m, 0.39);
  EXPECT_LE(max_delay, 0.425);
  EXPECT_GT(stddev(delays), 0.0) << "the icub profile should vary the delay between seeds";
}

TEST(HilHand, LandingPointIsInTheLogAndTheSummary) {
  const std::string log_path = ::testing::TempDir() + "lancio-hil-hand.log";
  const Throw t = drop_ball(7, log_path);
  ASSERT_TRUE(t.landed);
  // The candump log has the same BALL frame (0x6F3, state 2) the master received.
  bool in_log = false;
  std::istringstream lines(t.log);
  for (std::string line; std::getline(lines, line);) {
    auto parsed = can::parse_candump_line(line);
    if (!parsed.ok() || parsed->frame.id != can::kBallId || parsed->frame.len != 7) continue;
    if (parsed->frame.data[6] != 2) continue;
    auto d = can::decode(parsed->frame);
    ASSERT_TRUE(d.ok());
    const auto& b = std::get<can::BallFrame>(d.value());
    EXPECT_NEAR(can::palm_metres(b.x), t.landing.x, 1e-4);
    EXPECT_NEAR(can::palm_metres(b.z), t.landing.z, 1e-4);
    in_log = true;
    break;
  }
  EXPECT_TRUE(in_log) << "no BALL state-2 frame in " << log_path;
  // The exit summary names the landing point ("ball=landed(x,y,z)m"), the same the BALL frame said.
  std::smatch m;
  ASSERT_TRUE(std::regex_search(t.output, m, std::regex(R"(landed\(([-0-9.]+),([-0-9.]+),([-0-9.]+)\))")))
      << "no landing point in the summary:\n"
      << t.output;
  EXPECT_NEAR(std::stod(m[1]), t.landing.x, 2e-4);
  EXPECT_NEAR(std::stod(m[2]), t.landing.y, 2e-4);
  EXPECT_NEAR(std::stod(m[3]), t.landing.z, 2e-4);
  std::printf("sim output:\n%s\n", t.output.c_str());
  std::remove(log_path.c_str());
}

}  // namespace
}  // namespace lancio::hil::test
