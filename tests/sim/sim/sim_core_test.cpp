// The simulator core (hil/sim) in-process, against an in-memory bus: lockstep order, determinism, fault
// injection, hand release, and the icub profile's repeatability calibration.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <functional>
#include <numeric>
#include <vector>

#include <Eigen/Eigenvalues>

#include "lancio/common/bus.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/sim/sim_core.hpp"

namespace {

using namespace lancio;
using sim::SimConfig;
using sim::SimCore;

constexpr double kDeg = 3.14159265358979323846 / 180.0;

class FakeBus : public can::Bus {
 public:
  std::deque<can::Frame> rx;
  std::vector<can::Frame> tx;
  Result<std::size_t> send(std::span<const can::Frame> frames) override {
    for (const auto& f : frames) tx.push_back(f);
    return frames.size();
  }
  Result<std::size_t> receive(std::span<can::Frame> out, std::span<can::RxMeta> meta) override {
    std::size_t n = 0;
    while (n < out.size() && !rx.empty()) {
      out[n] = rx.front();
      if (!meta.empty()) meta[n] = {};
      rx.pop_front();
      ++n;
    }
    return n;
  }
  Result<bool> wait_readable(std::int64_t) override { return !rx.empty(); }
  void push(const can::Message& m) { rx.push_back(can::encode(m)); }
};

can::Axis axis_of(int joint) {
  return {can::board_of_joint(joint), can::axis_of_joint(joint)};
}

struct Harness {
  FakeBus bus;
  SimCore core;
  std::uint32_t tick = 0;
  explicit Harness(const SimConfig& c) : core(c, bus) {}
  // Sends TICK after whatever is queued, pumps, returns the frames of that tick.
  std::vector<can::Frame> run_tick() {
    bus.push(can::TickFrame{tick++, 10000});
    bus.tx.clear();
    core.pump(0);
    return bus.tx;
  }
  can::PalmFrame last_palm() const {
    for (auto it = bus.tx.rbegin(); it != bus.tx.rend(); ++it) {
      if (it->id == 0x3E1) return std::get<can::PalmFrame>(can::decode(*it).value());
    }
    return {};
  }
};

SimConfig config(sim::Profile p, std::uint64_t seed) {
  SimConfig c;
  c.profile = p;
  c.seed = seed;
  return c;
}

// The calibration sequence: 1 s of velocity moves on the shoulder and elbow joints from the setup posture.
void push_sequence_step(Harness& h, int tick) {
  static constexpr double kVel[4] = {-15, 12, 10, 20};
  if (tick == 0) {
    for (int j = 0; j < 4; ++j) h.bus.push(can::SetControlMode{axis_of(j), can::ControlMode::velocity});
  }
  for (int j = 0; j < 4; ++j) {
    const double v = tick < 100 ? kVel[j] : 0.0;
    h.bus.push(can::VelocityMove{axis_of(j), can::velocity_move_raw(v * can::kTicksPerDegree),
                                 can::acceleration_move_raw(100 * can::kTicksPerDegree)});
  }
}

TEST(SimCore, PollingAnsweredBeforeFirstTickAndWorldFrozen) {
  Harness h(config(sim::Profile::ideal, 1));
  h.bus.push(can::BoardInfoRequest{1});
  h.bus.push(can::GetControlMode{axis_of(0)});
  h.bus.push(can::GetEncoderPosition{axis_of(3)});
  h.bus.push(can::PingRequest{8});
  h.core.pump(0);
  ASSERT_EQ(h.bus.tx.size(), 4u);
  EXPECT_EQ(std::get<can::BoardInfoReply>(can::decode(h.bus.tx[0]).value()).type, can::BoardType::bll);
  EXPECT_EQ(std::get<can::ControlModeReply>(can::decode(h.bus.tx[1]).value()).mode,
            can::ControlMode::position);
  EXPECT_TRUE(std::holds_alternative<can::EncoderPositionReply>(can::decode(h.bus.tx[2]).value()));
  EXPECT_TRUE(std::holds_alternative<can::PingReply>(can::decode(h.bus.tx[3]).value()));
  EXPECT_EQ(h.core.time(), 0.0);
  EXPECT_EQ(h.core.stats().ticks, 0u);
}

TEST(SimCore, LockstepOrderCommandsBeforeTickAndTickDoneLast) {
  Harness h(config(sim::Profile::ideal, 1));
  // Commands queued before TICK 0 act during tick 0.
  h.bus.push(can::SetControlMode{axis_of(3), can::ControlMode::velocity});
  h.bus.push(can::VelocityMove{axis_of(3), can::velocity_move_raw(20 * can::kTicksPerDegree),
                               can::acceleration_move_raw(10000 * can::kTicksPerDegree)});
  auto frames = h.run_tick();
  EXPECT_EQ(h.core.time_ms(), 10);
  EXPECT_GT(h.core.boards().velocity_reference(3), 19 * kDeg);
  ASSERT_FALSE(frames.empty());
  EXPECT_EQ(frames.back().id, can::kTickDoneId);
  EXPECT_EQ(std::get<can::TickDoneFrame>(can::decode(frames.back()).value()).tick, 0u);
  // First tick: 8 boards x POSITION, VELOCITY, TORQUE, STATUS + PALM + TRUTH + BALL + TICK_DONE.
  EXPECT_EQ(frames.size(), 8u * 4 + 4);
  EXPECT_EQ(frames[0].id, 0x111u);  // board 1 POSITION first
  EXPECT_EQ(frames[frames.size() - 4].id, 0x3E1u);
  EXPECT_EQ(frames[frames.size() - 3].id, can::kTruthId);
  EXPECT_EQ(frames[frames.size() - 2].id, can::kBallId);
  // Later ticks: no STATUS until it changes or 100 ms pass.
  frames = h.run_tick();
  EXPECT_EQ(frames.size(), 8u * 3 + 4);
  // A poll after TICK in the same batch is answered after TICK_DONE; one before it, before the state frames.
  h.bus.push(can::GetControlMode{axis_of(3)});
  h.bus.push(can::TickFrame{h.tick++, 10000});
  h.bus.push(can::GetControlMode{axis_of(2)});
  h.bus.tx.clear();
  h.core.pump(0);
  ASSERT_GE(h.bus.tx.size(), 3u);
  EXPECT_EQ(h.bus.tx.front().id, 0x020u);
  EXPECT_EQ(h.bus.tx[h.bus.tx.size() - 2].id, can::kTickDoneId);
  EXPECT_EQ(h.bus.tx.back().id, 0x020u);
  // PALM seq increments once per tick.
  auto frames2 = h.run_tick();
  EXPECT_EQ(h.last_palm().seq, 3);
}

TEST(SimCore, DeterministicIdealProfileWhateverTheSeed) {
  std::vector<can::Frame> a, b;
  for (std::uint64_t seed : {1u, 77u}) {
    Harness h(config(sim::Profile::ideal, seed));
    std::vector<can::Frame>& trace = seed == 1 ? a : b;
    for (int t = 0; t < 120; ++t) {
      push_sequence_step(h, t);
      for (const auto& f : h.run_tick()) trace.push_back(f);
    }
  }
  ASSERT_EQ(a.size(), b.size());
  EXPECT_TRUE(a == b);
}

TEST(SimCore, WatchdogUsesSimulatedTime) {
  Harness h(config(sim::Profile::ideal, 1));
  h.bus.push(can::SetControlMode{axis_of(1), can::ControlMode::velocity});
  h.bus.push(can::VelocityMove{axis_of(1), can::velocity_move_raw(20 * can::kTicksPerDegree),
                               can::acceleration_move_raw(10000 * can::kTicksPerDegree)});
  for (int t = 0; t < 9; ++t) h.run_tick();
  EXPECT_GT(h.core.boards().velocity_reference(1), 0);  // 90 ms
  h.run_tick();                                         // 100 ms: default timeout
  EXPECT_EQ(h.core.boards().velocity_reference(1), 0);
}

TEST(SimCore, MutedBoardGoesSilent) {
  SimConfig c = config(sim::Profile::ideal, 1);
  c.mutes.push_back({3, 0.05});
  Harness h(c);
  auto from3 = [](const std::vector<can::Frame>& fs) {
    int n = 0;
    for (const auto& f : fs) n += can::id_src(f.id) == 3 && can::id_class(f.id) != can::MsgClass::hil;
    return n;
  };
  EXPECT_GT(from3(h.run_tick()), 0);
  for (int t = 0; t < 4; ++t) h.run_tick();
  // t = 0.05: silent from here on, replies included.
  h.bus.push(can::GetControlMode{axis_of(4)});
  EXPECT_EQ(from3(h.run_tick()), 0);
  EXPECT_EQ(h.core.ignored()[static_cast<int>(sim::Ignore::muted)], 1u);
}

TEST(SimCore, BusOffSendsErrorFrameThenSilence) {
  SimConfig c = config(sim::Profile::ideal, 1);
  c.bus_off_at = 0.02;
  Harness h(c);
  h.run_tick();
  h.run_tick();
  auto frames = h.run_tick();  // bus-off happens at the start of this tick's advance (t = 0.02)
  bool err = false;
  int robot = 0, status_busoff = 0;
  for (const auto& f : frames) {
    if (f.id & 0x20000000u) {
      err = true;
      EXPECT_EQ(f.id & ~0x20000000u, sim::kCanErrBusOff);
      continue;
    }
    if (can::id_class(f.id) == can::MsgClass::hil) continue;
    ++robot;
    auto m = can::decode(f);
    if (m && std::holds_alternative<can::StatusFrame>(m.value()) &&
        (std::get<can::StatusFrame>(m.value()).can_status & sim::kCanStatusBusOff))
      ++status_busoff;
  }
  EXPECT_TRUE(err);
  EXPECT_EQ(status_busoff, 8);
  EXPECT_EQ(robot, 8);  // only the last STATUS frames
  EXPECT_EQ(frames.back().id, can::kTickDoneId);
  h.bus.push(can::GetControlMode{axis_of(0)});
  frames = h.run_tick();
  ASSERT_EQ(frames.size(), 3u);  // TRUTH, BALL, TICK_DONE
  EXPECT_EQ(frames.back().id, can::kTickDoneId);
  EXPECT_TRUE(h.core.bus_off());
}

// Lockstep with a delay in ticks: polling replies before the first TICK (lancio-rt's discovery, which comes
// before any TICK) leave at once; after it, every robot frame leaves N TICKs later.
TEST(SimCore, LockstepDelayInTicksDoesNotHoldDiscovery) {
  SimConfig c = config(sim::Profile::ideal, 1);
  c.delay_ticks = 3;
  Harness h(c);
  h.bus.push(can::BoardInfoRequest{1});
  h.bus.push(can::GetControlMode{axis_of(0)});
  h.core.pump(0);
  ASSERT_EQ(h.bus.tx.size(), 2u) << "replies before the first TICK were held back";
  EXPECT_EQ(h.bus.tx[0].id, 0x710u);  // board 1 -> host, bootloader class
  // After TICK 1 a reply and the state leave 3 TICKs later, in order, before that tick's own HIL frames.
  h.run_tick();
  h.bus.push(can::GetControlMode{axis_of(0)});
  h.bus.tx.clear();
  h.core.pump(0);
  EXPECT_TRUE(h.bus.tx.empty());
  EXPECT_EQ(h.run_tick().size(), 3u);  // TICK 2: TRUTH, BALL, TICK_DONE only
  EXPECT_EQ(h.run_tick().size(), 3u);  // TICK 3
  const auto f4 = h.run_tick();        // TICK 4: TICK 1's state, then the reply, then TICK 4's HIL frames
  ASSERT_GT(f4.size(), 4u);
  EXPECT_EQ(f4.front().id, 0x111u);
  EXPECT_EQ(f4.back().id, can::kTickDoneId);
  const auto reply = std::find_if(f4.begin(), f4.end(), [](const can::Frame& f) { return f.id == 0x010u; });
  EXPECT_NE(reply, f4.end()) << "the reply sent after TICK 1 did not come with TICK 4";
}

TEST(SimCore, EachModeRefusesTheOthersDelay) {
  SimConfig lock = config(sim::Profile::ideal, 1);
  lock.delay_ms = 20;
  FakeBus bus;
  EXPECT_THROW(SimCore(lock, bus), std::invalid_argument);
  SimConfig rt = config(sim::Profile::ideal, 1);
  rt.mode = sim::RunMode::realtime;
  rt.delay_ticks = 2;
  EXPECT_THROW(SimCore(rt, bus), std::invalid_argument);
}

TEST(SimCore, DropDelayCorrupt) {
  {
    SimConfig c = config(sim::Profile::ideal, 1);
    c.drop = 1.0;
    Harness h(c);
    h.bus.push(can::GetControlMode{axis_of(0)});
    auto frames = h.run_tick();
    EXPECT_EQ(frames.size(), 3u);  // only HIL frames survive
    EXPECT_EQ(h.core.ignored()[static_cast<int>(sim::Ignore::dropped)], 1u);
  }
  {
    SimConfig c = config(sim::Profile::ideal, 1);
    c.delay_ticks = 2;
    Harness h(c);
    auto f0 = h.run_tick();
    EXPECT_EQ(f0.size(), 3u);
    h.run_tick();
    auto f2 = h.run_tick();  // tick 0's frames come out during tick 2, before tick 2's HIL frames
    EXPECT_EQ(f2.front().id, 0x111u);
    EXPECT_EQ(f2.back().id, can::kTickDoneId);
  }
  {
    SimConfig plain = config(sim::Profile::ideal, 1);
    SimConfig c = plain;
    c.corrupt = 1.0;
    Harness a(plain), b(c);
    auto fa = a.run_tick(), fb = b.run_tick();
    ASSERT_EQ(fa.size(), fb.size());
    for (std::size_t i = 0; i < fa.size(); ++i) {
      if (can::id_class(fa[i].id) == can::MsgClass::hil) {
        EXPECT_EQ(fa[i], fb[i]);
      } else {
        EXPECT_EQ(fa[i].id, fb[i].id);
        int bits = 0;
        for (int k = 0; k < 8; ++k) bits += __builtin_popcount(fa[i].data[k] ^ fb[i].data[k]);
        EXPECT_EQ(bits, 1);
      }
    }
  }
}

TEST(SimCore, RealtimeIgnoresTicksAndSendsStateEvery10ms) {
  SimConfig c = config(sim::Profile::ideal, 1);
  c.mode = sim::RunMode::realtime;
  FakeBus bus;
  SimCore core(c, bus);
  bus.push(can::TickFrame{0, 10000});
  for (int i = 1; i <= 9; ++i) core.realtime_advance(i);
  EXPECT_TRUE(bus.tx.empty());
  EXPECT_EQ(core.next_wakeup_ms(), 10);
  core.realtime_advance(10);
  EXPECT_EQ(bus.tx.size(), 8u * 4 + 3);  // no TICK_DONE in realtime
  EXPECT_EQ(core.stats().ticks_ignored, 1u);
  EXPECT_EQ(core.time_ms(), 10);
}

// After a stall the world catches up in one go and sends the newest state once, not one per 10 ms missed.
TEST(SimCore, RealtimeCatchUpSendsOneStateNotABurst) {
  SimConfig c = config(sim::Profile::ideal, 1);
  c.mode = sim::RunMode::realtime;
  FakeBus bus;
  SimCore core(c, bus);
  core.realtime_advance(10);
  bus.tx.clear();
  core.realtime_advance(57);  // 47 ms late: boundaries 20, 30, 40, 50 passed
  EXPECT_EQ(core.time_ms(), 57);
  EXPECT_EQ(std::count_if(bus.tx.begin(), bus.tx.end(), [](const can::Frame& f) { return f.id == 0x111u; }),
            1)
      << "one state (at 50 ms), not four";
  EXPECT_EQ(core.stats().states_skipped, 3u);
  EXPECT_EQ(core.stats().ticks, 2u);
  EXPECT_EQ(core.next_wakeup_ms(), 60);
}

TEST(SimCore, MalformedFramesCountedNeverCrash) {
  Harness h(config(sim::Profile::ideal, 1));
  h.bus.rx.push_back({can::kTickId, 3, {1, 2, 3}});  // short TICK
  h.bus.rx.push_back({0x6F2, 4, {}});                // someone else's TICK_DONE
  h.bus.rx.push_back({0x00C, 1, {7}});               // board 12
  h.core.pump(0);
  EXPECT_EQ(h.core.time_ms(), 0);
  EXPECT_EQ(h.core.stats().bad_ticks, 1u);
  EXPECT_EQ(h.core.ignored()[static_cast<int>(sim::Ignore::bad_address)], 1u);
  EXPECT_EQ(h.core.ignored()[static_cast<int>(sim::Ignore::not_for_boards)], 1u);
  for (std::uint32_t id = 0; id < 0x800; id += 7)
    h.bus.rx.push_back({id, static_cast<std::uint8_t>(id % 9), {0xFF, 0x81}});
  h.core.pump(0);
  h.run_tick();
  EXPECT_GT(h.core.boards().ignored_total(), 100u);
}

// Sends the hand-open posture of actionsRenderingEngine's hand_sequences.ini at 100 deg/s.
void push_open_hand(Harness& h) {
  static constexpr double kOpen[9] = {20, 10, 10, 10, 10, 10, 10, 10, 10};
  for (int j = 7; j <= 15; ++j)
    h.bus.push(can::PositionMove{axis_of(j), can::degrees_to_ticks(kOpen[j - 7]), 1000});
}

TEST(SimCore, HandOpenReleasesBallAfterDelayIdeal) {
  Harness h(config(sim::Profile::ideal, 1));
  h.run_tick();
  push_open_hand(h);
  h.run_tick();  // the open command arrives at t = 0.01
  ASSERT_TRUE(h.core.open_command_time());
  EXPECT_DOUBLE_EQ(*h.core.open_command_time(), 0.01);
  while (!h.core.release_time() && h.core.time() < 1) h.run_tick();
  ASSERT_TRUE(h.core.release_time());
  EXPECT_NEAR(*h.core.release_time() - *h.core.open_command_time(), 0.37, 1e-9);
  // The ball flies and lands; BALL frames say so.
  while (!h.core.landing_point() && h.core.time() < 3) h.run_tick();
  ASSERT_TRUE(h.core.landing_point());
  h.run_tick();
  bool landed = false;
  for (const auto& f : h.bus.tx)
    if (f.id == can::kBallId)
      landed = std::get<can::BallFrame>(can::decode(f).value()).state == can::BallState::landed;
  EXPECT_TRUE(landed);
  EXPECT_NE(h.core.summary().find("ball=landed"), std::string::npos);
}

TEST(SimCore, HandOpenReleaseDelayStatisticsIcub) {
  std::vector<double> d;
  for (std::uint64_t seed = 1; seed <= 20; ++seed) {
    Harness h(config(sim::Profile::icub, seed));
    h.run_tick();
    push_open_hand(h);
    h.run_tick();
    while (!h.core.release_time() && h.core.time() < 1) h.run_tick();
    ASSERT_TRUE(h.core.release_time());
    d.push_back(*h.core.release_time() - *h.core.open_command_time());
  }
  const double mean = std::accumulate(d.begin(), d.end(), 0.0) / static_cast<double>(d.size());
  const double mx = *std::max_element(d.begin(), d.end());
  std::printf("release delay over 20 seeds: mean %.4f s, min %.4f s, max %.4f s\n", mean,
              *std::min_element(d.begin(), d.end()), mx);
  EXPECT_GE(mean, 0.35);
  EXPECT_LE(mean, 0.39);
  EXPECT_LE(mx, 0.425 + 1e-9);
}

// The operator hands the ball back: after a landing, closing the hand holds a new ball, and the next open
// throws it; with reload_ball off the hand closes on nothing.
TEST(SimCore, ClosingTheHandAfterALandingReloadsTheBall) {
  for (const bool reload : {true, false}) {
    sim::SimConfig c = config(sim::Profile::ideal, 1);
    c.reload_ball = reload;
    Harness h(c);
    h.run_tick();
    push_open_hand(h);
    while (!h.core.landing_point() && h.core.time() < 3) h.run_tick();
    ASSERT_TRUE(h.core.landing_point());
    static constexpr double kClosed[9] = {0, 90, 50, 50, 50, 60, 50, 70, 150};
    for (int j = 7; j <= 15; ++j)
      h.bus.push(can::PositionMove{axis_of(j), can::degrees_to_ticks(kClosed[j - 7]), 1000});
    for (int t = 0; t < 200; ++t) h.run_tick();
    EXPECT_EQ(h.core.world().ball_state() == sim::BallState::held, reload);
    EXPECT_EQ(h.core.stats().reloads, reload ? 1u : 0u);
    if (!reload) continue;
    EXPECT_LT((h.core.world().ball_position() - h.core.world().palm()).norm(), 1e-6);
    EXPECT_FALSE(h.core.open_command_time());
    push_open_hand(h);
    while (!h.core.landing_point() && h.core.time() < 8) h.run_tick();
    EXPECT_TRUE(h.core.landing_point()) << "the reloaded ball is thrown by the next hand-open";
  }
}

TEST(SimCore, PartialHandOpenDoesNotRelease) {
  Harness h(config(sim::Profile::ideal, 1));
  h.bus.push(can::PositionMove{axis_of(9), can::degrees_to_ticks(10), 1000});   // thumb only
  h.bus.push(can::PositionMove{axis_of(11), can::degrees_to_ticks(10), 1000});  // index
  for (int t = 0; t < 60; ++t) h.run_tick();
  EXPECT_FALSE(h.core.open_command_time());
  EXPECT_EQ(h.core.world().ball_state(), sim::BallState::held);
}

// The icub profile's calibration (hil/sim/README.md): one 1 s command sequence repeated from the setup
// posture in 20 runs (seeds 1..20) gives final palm positions whose distances to their mean have mean 6.4
// +- 1.0 mm and sd 2.4 +- 1.0 mm (the thesis's repeatability).
TEST(SimCore, IcubRepeatabilityCalibration) {
  std::vector<Eigen::Vector3d> finals;
  for (std::uint64_t seed = 1; seed <= 20; ++seed) {
    Harness h(config(sim::Profile::icub, seed));
    for (int t = 0; t < 120; ++t) {  // 1 s of moves, then 0.2 s to stop
      push_sequence_step(h, t);
      h.run_tick();
    }
    const auto p = h.last_palm();
    finals.emplace_back(can::palm_metres(p.x), can::palm_metres(p.y), can::palm_metres(p.z));
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : finals) mean += p;
  mean /= static_cast<double>(finals.size());
  std::vector<double> dist;
  for (const auto& p : finals) dist.push_back((p - mean).norm() * 1000);
  const double m = std::accumulate(dist.begin(), dist.end(), 0.0) / static_cast<double>(dist.size());
  double var = 0;
  for (double x : dist) var += (x - m) * (x - m);
  const double sd = std::sqrt(var / static_cast<double>(dist.size() - 1));
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : finals) cov += (p - mean) * (p - mean).transpose() * 1e6;
  cov /= static_cast<double>(finals.size() - 1);
  const Eigen::Vector3d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov).eigenvalues().cwiseSqrt();
  std::printf(
      "icub repeatability over 20 seeds: mean %.2f mm, sd %.2f mm (thesis: 6.4, 2.4); principal sd %.2f %.2f "
      "%.2f mm\n",
      m, sd, ev[0], ev[1], ev[2]);
  EXPECT_NEAR(m, 6.4, 1.0);
  EXPECT_NEAR(sd, 2.4, 1.0);
}

// SIM_RESET: after any history the same frames give bit-identical results to those after time 0 (the
// palm's sequence number and the TICK_DONE counter apart), what the master configured survives, and the
// icub noise is reseeded from the reset's variant.
namespace sim_reset {

// The frames a tick sends, with the PALM sequence number and the TICK_DONE's tick (they keep counting)
// zeroed.
std::vector<can::Frame> comparable(std::vector<can::Frame> frames) {
  for (auto& f : frames) {
    if (f.id == 0x3E1) f.data[6] = f.data[7] = 0;
    if (f.id == can::kTickDoneId) f.data = {};
  }
  return frames;
}

// 150 ticks: the calibration's velocity moves, a hand-open at tick 20 (the ball flies and lands), then the
// shoulders in torque mode.
std::vector<can::Frame> run_sequence(Harness& h) {
  std::vector<can::Frame> trace;
  for (int t = 0; t < 150; ++t) {
    push_sequence_step(h, t);
    if (t == 20) push_open_hand(h);
    if (t == 120)
      for (int j = 0; j < 2; ++j) h.bus.push(can::SetControlMode{axis_of(j), can::ControlMode::torque});
    if (t >= 120)
      for (int j = 0; j < 2; ++j) h.bus.push(can::SetDesiredTorque{axis_of(j), can::torque_raw(j, 1.5)});
    for (const auto& f : comparable(h.run_tick())) trace.push_back(f);
  }
  return trace;
}

// Another history: different moves, the hand opened, a joint limit reached.
void wander(Harness& h) {
  for (int j = 0; j < 7; ++j) h.bus.push(can::SetControlMode{axis_of(j), can::ControlMode::velocity});
  for (int t = 0; t < 230; ++t) {
    for (int j = 0; j < 7; ++j)
      h.bus.push(can::VelocityMove{axis_of(j),
                                   can::velocity_move_raw((j % 2 ? 40 : -30) * can::kTicksPerDegree),
                                   can::acceleration_move_raw(300 * can::kTicksPerDegree)});
    if (t == 5) push_open_hand(h);
    (void)h.run_tick();
  }
}

void configure(Harness& h) {
  h.bus.push(can::SetMinPosition{axis_of(3), can::degrees_to_ticks(20)});
  h.bus.push(can::SetVelTimeout{axis_of(2), 50});
}

}  // namespace sim_reset

TEST(SimCore, SimResetRepeatsTimeZeroBitForBit) {
  Harness fresh(config(sim::Profile::ideal, 1));
  sim_reset::configure(fresh);
  const auto reference = sim_reset::run_sequence(fresh);

  Harness h(config(sim::Profile::ideal, 1));
  sim_reset::configure(h);
  sim_reset::wander(h);
  ASSERT_NE(h.core.world().ball_state(), sim::BallState::held);
  h.bus.push(can::SimResetFrame{1234});
  const double before = h.core.time();
  const auto again = sim_reset::run_sequence(h);
  EXPECT_EQ(h.core.stats().resets, 1u);
  EXPECT_DOUBLE_EQ(h.core.time(), before + 1.5);  // the simulator's own clock goes on
  EXPECT_DOUBLE_EQ(h.core.world_time(), 1.5);
  EXPECT_EQ(h.core.boards().min_position(3), can::ticks_to_degrees(can::degrees_to_ticks(20)) * kDeg)
      << "the master's configuration survives";
  ASSERT_EQ(again.size(), reference.size());
  for (std::size_t i = 0; i < reference.size(); ++i)
    ASSERT_TRUE(again[i] == reference[i]) << "frame " << i << " (id 0x" << std::hex << reference[i].id << ")";
  EXPECT_NE(h.core.summary().find("resets=1"), std::string::npos);
}

TEST(SimCore, SimResetReseedsTheIcubNoiseFromItsVariant) {
  auto after_reset = [](std::uint32_t variant, bool history) {
    Harness h(config(sim::Profile::icub, 5));
    if (history) sim_reset::wander(h);
    h.bus.push(can::SimResetFrame{variant});
    return sim_reset::run_sequence(h);
  };
  const auto a = after_reset(7, false);
  EXPECT_TRUE(a == after_reset(7, true)) << "the same variant: the same noise, whatever came before";
  EXPECT_FALSE(a == after_reset(8, false)) << "another variant: other noise";
}

TEST(SimCore, SimResetIsIgnoredInRealtime) {
  SimConfig c = config(sim::Profile::ideal, 1);
  c.mode = sim::RunMode::realtime;
  FakeBus bus;
  SimCore core(c, bus);
  core.realtime_advance(100);
  bus.push(can::SimResetFrame{1});
  core.realtime_advance(110);
  EXPECT_EQ(core.stats().resets, 0u);
  EXPECT_EQ(core.stats().resets_ignored, 1u);
  EXPECT_DOUBLE_EQ(core.world_time(), 0.11);
}

// lancio-sim --config: the arm starts (and settles) at lancio-rt's configured setup posture.
TEST(SimCore, StartsAtTheConfiguredSetupPosture) {
  SimConfig c = config(sim::Profile::ideal, 1);
  c.setup_deg = {-20, 40, 25, 60, 5, -5, 3};
  Harness h(c);
  (void)h.run_tick();
  for (int j = 0; j < robot::kArmJoints; ++j)
    EXPECT_NEAR(h.core.world().position(j) / kDeg, c.setup_deg[static_cast<std::size_t>(j)], 0.05) << j;
  Harness d(config(sim::Profile::ideal, 1));
  (void)d.run_tick();
  EXPECT_NEAR(d.core.world().position(3) / kDeg, robot::kSetupDeg[3], 0.05);
}

}  // namespace
