// The CAN-log analysis on a small synthetic candump log written here with common's formatter: TRUTH at a
// tick, the hand-open tick and lead, the flying and landed ticks, the reach measurement with missing
// telemetry steps.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "lancio/common/candump_log.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/host/experiment.hpp"
#include "lancio/host/throwing.hpp"

namespace lancio::experiment {
namespace {

// A lockstep log as the recorder writes it: per tick t, lancio-rt's commands of tick t, TICK(t), then the
// state frames the simulator sends at the end of tick t.
class LogWriter {
 public:
  void frame(const can::Message& m) { line(can::encode(m)); }
  void line(const can::Frame& f, bool error = false) {
    char buf[can::kCandumpLineMax];
    const auto n = can::format_candump_line(buf, ts_ += 1000, "vcan0", f, error);
    ASSERT_TRUE(n.ok());
    text_.append(buf, n.value());
  }
  void tick(std::uint32_t t) { frame(can::TickFrame{t, 10000}); }
  // The true palm at the end of tick t: a function of t, so a misplaced frame shows.
  static Vec3 truth(std::uint64_t t) { return {0.1 + 1e-4 * static_cast<double>(t % 100), 0.55, 0.26}; }
  void state(std::uint32_t t, can::BallState ball, Vec3 ball_at = {0.1, 0.5, 0.3}) {
    const Vec3 p = truth(t);
    frame(can::TruthFrame{can::palm_units(p[0]), can::palm_units(p[1]), can::palm_units(p[2])});
    frame(can::PalmFrame{can::palm_units(p[0] + 0.001), can::palm_units(p[1]), can::palm_units(p[2]),
                         static_cast<std::uint16_t>(t)});
    frame(can::BallFrame{can::palm_units(ball_at[0]), can::palm_units(ball_at[1]),
                         can::palm_units(ball_at[2]), ball});
  }
  // lancio-rt's hand POSITION_MOVEs: one to each of joints 7..15.
  void hand(double deg) {
    for (int j = 7; j <= 15; ++j)
      frame(can::PositionMove{
          {can::board_of_joint(j), can::axis_of_joint(j)}, can::degrees_to_ticks(deg), 1000});
  }
  const std::string& text() const { return text_; }

 private:
  std::string text_;
  std::int64_t ts_ = 1'700'000'000'000'000'000;
};

constexpr std::uint32_t kFirst = 100, kPlanStart = 110, kSteps = 50, kRelease = 49, kOpen = 113, kFree = 149,
                        kLand = 180;

LogWriter throw_log() {
  LogWriter w;
  // Before the first TICK: cannot be placed in time, ignored.
  w.frame(can::TruthFrame{1, 2, 3});
  w.hand(90);
  for (std::uint32_t t = kFirst; t <= 200; ++t) {
    // Commands of tick t (sent before TICK(t)).
    if (t == kFirst + 1) w.hand(60);  // the setup move closes the hand: before the plan, not the hand-open
    if (t >= kPlanStart && t < kPlanStart + kSteps)
      w.frame(can::VelocityMove{{4, 0}, 100, 20});  // joint 6 on board 4: not a hand joint
    if (t == kOpen) w.hand(10);
    if (t == kOpen + 5) w.hand(10);  // a repeated open later in the plan does not move the hand-open tick
    w.tick(t);
    const can::BallState ball = t < kFree   ? can::BallState::held
                                : t < kLand ? can::BallState::flying
                                            : can::BallState::landed;
    const Vec3 at = t < kLand ? Vec3{0.1, 0.5, 0.3} : Vec3{0.12, 0.0, 0.71};
    w.state(t, ball, at);
    w.frame(can::TickDoneFrame{t});
  }
  // An error frame and an id lancio does not know: skipped.
  can::Frame err;
  err.id = 0x004;
  err.len = 8;
  w.line(err, true);
  can::Frame unknown;
  unknown.id = 0x7FF;
  unknown.len = 1;
  w.line(unknown);
  return w;
}

std::vector<std::uint64_t> step_ticks(bool with_gaps) {
  std::vector<std::uint64_t> t(kSteps);
  for (std::uint32_t k = 0; k < kSteps; ++k) t[k] = kPlanStart + k;
  if (with_gaps) t[0] = t[17] = t[kSteps - 1] = 0;  // records the telemetry stream lost
  return t;
}

TEST(CanLog, TruthBallAndHandByTick) {
  const RunLog log = RunLog::parse(throw_log().text(), "can.log");
  EXPECT_TRUE(log.has_ticks());
  EXPECT_EQ(log.ticks(), 101u);
  ASSERT_TRUE(log.truth_at(120));
  EXPECT_NEAR((*log.truth_at(120))[0], LogWriter::truth(120)[0], 0.6e-4);
  EXPECT_NEAR((*log.palm_at(120))[0], LogWriter::truth(120)[0] + 0.001, 0.6e-4);
  EXPECT_FALSE(log.truth_at(99));  // the frame before the first TICK was not placed
  EXPECT_FALSE(log.truth_at(201));
  // The hand commands by the tick they were sent in: the setup's in 101, the open in 113 and 118.
  EXPECT_EQ(log.hand_commands(0, 1000).size(), 27u);
  const auto open = log.hand_commands(kPlanStart, kPlanStart + kSteps - 1);
  ASSERT_EQ(open.size(), 18u);
  EXPECT_EQ(open.front().tick, kOpen);
  EXPECT_EQ(open.front().joint, 7);
  EXPECT_NEAR(open.front().target_deg, 10.0, 0.01);
  const auto flying = log.first_ball(can::BallState::flying, 0);
  ASSERT_TRUE(flying);
  EXPECT_EQ(flying->tick, kFree);
}

TEST(CanLog, ThrowMeasurement) {
  for (const bool gaps : {false, true}) {
    const RunLog log = RunLog::parse(throw_log().text(), "can.log");
    const ThrowMeasurement m = measure_throw(log, step_ticks(gaps), kRelease, 300);
    ASSERT_TRUE(m.hand_open_tick) << gaps;
    EXPECT_EQ(*m.hand_open_tick, kOpen);
    EXPECT_EQ(m.hand_open_frames, 9);
    ASSERT_TRUE(m.release_step_tick);
    EXPECT_EQ(*m.release_step_tick, kPlanStart + kRelease);    // filled in from the other steps when lost
    EXPECT_EQ(*m.release_step_tick - *m.hand_open_tick, 46u);  // lancio-rt's lead
    ASSERT_TRUE(m.flying_tick);
    EXPECT_EQ(*m.flying_tick, kFree);
    EXPECT_EQ(*m.flying_tick + 1 - *m.hand_open_tick, 37u);  // the ideal hand's 0.37 s
    ASSERT_TRUE(m.landed_tick);
    EXPECT_EQ(*m.landed_tick, kLand);
    ASSERT_TRUE(m.landing);
    EXPECT_NEAR((*m.landing)[0], 0.12, 1e-4);
    EXPECT_NEAR((*m.landing)[1], 0.0, 1e-4);
    EXPECT_NEAR((*m.landing)[2], 0.71, 1e-4);
    ASSERT_TRUE(m.ball_release_point);
    EXPECT_NEAR((*m.ball_release_point)[2], 0.3, 1e-4);
    // TRUTH from the plan's first step to the landing.
    EXPECT_EQ(m.actual.size(), kLand - kPlanStart + 1);
  }
}

TEST(CanLog, ReachMeasurement) {
  const RunLog log = RunLog::parse(throw_log().text(), "can.log");
  const ReachMeasurement m = measure_reach(log, step_ticks(true), 30);
  ASSERT_TRUE(m.reached);
  const std::uint64_t last = kPlanStart + kSteps - 1;
  EXPECT_NEAR((*m.reached)[0], LogWriter::truth(last)[0], 0.6e-4);
  ASSERT_TRUE(m.settled);
  EXPECT_NEAR((*m.settled)[0], LogWriter::truth(last + 30)[0], 0.6e-4);
  ASSERT_EQ(m.actual.size(), kSteps + 30u);
  for (std::size_t k = 0; k < m.actual.size(); ++k) {
    ASSERT_TRUE(m.actual[k]) << k;
    EXPECT_NEAR((*m.actual[k])[0], LogWriter::truth(kPlanStart + k)[0], 0.6e-4) << k;
  }
  // No telemetry step at all: nothing can be placed.
  EXPECT_FALSE(measure_reach(log, std::vector<std::uint64_t>(kSteps, 0), 30).reached);
  // A log without TRUTH at the end (the recorder stopped early): no reached point.
  std::vector<std::uint64_t> late_ticks(kSteps);
  for (std::uint32_t k = 0; k < kSteps; ++k) late_ticks[k] = 190 + k;
  const ReachMeasurement late = measure_reach(log, late_ticks, 30);
  EXPECT_FALSE(late.reached);
  EXPECT_TRUE(late.actual[0]);
}

TEST(CanLog, NoHandOpenInThePlan) {
  // A reach plan's log: the setup move's hand commands only, the ball held throughout.
  LogWriter w;
  for (std::uint32_t t = 10; t < 80; ++t) {
    if (t == 11) w.hand(60);
    w.tick(t);
    w.state(t, can::BallState::held);
  }
  const RunLog log = RunLog::parse(w.text(), "reach.log");
  std::vector<std::uint64_t> ticks(40);
  for (std::uint32_t k = 0; k < 40; ++k) ticks[k] = 20 + k;
  const ThrowMeasurement m = measure_throw(log, ticks, 39, 10);
  EXPECT_FALSE(m.hand_open_tick);
  EXPECT_FALSE(m.flying_tick);
  EXPECT_FALSE(m.landing);
  EXPECT_EQ(m.actual.size(), 50u);  // the 40 steps and the 10-tick wait
}

TEST(ArmTiming, APalmInFreeFlightLandsTheSameWheneverTheHandLetsGo) {
  // The palm flies the ball's own parabola through the release window: every instant lands the same point
  // (to the quadratic interpolation's error), which is the throw a timing-robust plan aims for.
  const throwing::ReleaseDelay d;  // 0.37 +- 0.025 s in [0.32, 0.425]
  const Vec3 p0{0.1, 0.6, 0.2}, up{0.0, 3.0, 1.0}, v0{0.0, 1.2, 1.1};
  std::vector<std::optional<Vec3>> flying, moving;
  for (int k = 0; k < 120; ++k) {
    const double t = (k + 1) * kTickS;
    flying.push_back(Vec3{p0[0], p0[1] + up[1] * t - throwing::kGravity * t * t / 2, p0[2] + up[2] * t});
    moving.push_back(Vec3{p0[0], p0[1] + v0[1] * t, p0[2] + v0[2] * t});  // no deceleration at all
  }
  const throwing::Landing l = throwing::land(p0, up, 0.0);  // as if released at time 0
  const Vec3 on{l.point[0], 0.0, l.point[2]};
  const auto a = arm_timing(flying, p0, 0.0, d, on);  // hand open at time 0: released 0.32-0.425 s later
  ASSERT_TRUE(a);
  EXPECT_LT(a->landing_spread_m, 1e-3);
  EXPECT_DOUBLE_EQ(a->within_share, 1.0);
  const auto off = arm_timing(flying, p0, 0.0, d, {on[0], 0.0, on[2] + 0.08});
  ASSERT_TRUE(off);
  EXPECT_DOUBLE_EQ(off->within_share, 0.0);
  // A palm that keeps its speed moves the landing with the release instant: the spread is that of the
  // instant (25 ms sd, cut to [0.32, 0.425] s) times how fast the landing moves, more than 1 m/s here.
  const throwing::Landing mid = throwing::land(*moving[36], v0, 0.0);  // released at the mean delay
  const auto m = arm_timing(moving, p0, 0.0, d, {mid.point[0], 0.0, mid.point[2]});
  ASSERT_TRUE(m);
  EXPECT_GT(m->landing_spread_m, 0.02);
  EXPECT_GT(m->within_share, 0.2);
  EXPECT_LT(m->within_share, 1.0);
  // Not measured around every instant of the window: no figure.
  auto gap = flying;
  gap[40].reset();
  EXPECT_FALSE(arm_timing(gap, p0, 0.0, d, on));
  EXPECT_FALSE(arm_timing(flying, p0, 0.9, d, on)) << "the window ends after the measured palm";
}

TEST(CanLog, MalformedLineNamesFileAndLine) {
  std::string text = throw_log().text();
  const auto third = text.find('\n', text.find('\n', text.find('\n') + 1) + 1);
  text.insert(third + 1, "(1700000000.000000) vcan0 6F4#12Z4\n");
  try {
    RunLog::parse(text, "run/can.log");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("run/can.log:4: not a candump -l line", 0), 0u) << e.what();
  }
  EXPECT_THROW(RunLog::read("/nonexistent/can.log"), InputError);
}

}  // namespace
}  // namespace lancio::experiment
