// Board emulation (hil/boards) against the real ArmWorld and a fake plant.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "lancio/common/protocol.hpp"
#include "lancio/sim/arm_world.hpp"
#include "lancio/sim/boards.hpp"
#include "lancio/sim/world_plant.hpp"

namespace {

using namespace lancio;
using sim::Boards;
using sim::Ignore;

constexpr double kDeg = std::numbers::pi / 180.0;

using sim::WorldPlant;

// A plant that stays where it is told (hand-like for every joint); torques are recorded.
class FakePlant : public sim::Plant {
 public:
  std::array<double, 16> q{}, qd{}, tau{};
  double joint_position(int j) const override { return q[j]; }
  double joint_velocity(int j) const override { return qd[j]; }
  void apply_torque(int j, double nm) override { tau[j] = nm; }
  void set_hand_joint(int j, double rad) override { q[j] = rad; }
};

can::Axis axis_of(int joint) {
  return {can::board_of_joint(joint), can::axis_of_joint(joint)};
}

sim::BoardsConfig world_config() {
  sim::BoardsConfig c = sim::BoardsConfig::defaults();
  for (int j = 0; j < 16; ++j) {
    c.lower_rad[j] = sim::ArmWorld::lower_limit(j);
    c.upper_rad[j] = sim::ArmWorld::upper_limit(j);
  }
  return c;
}

// Boards + world stepped together at 1 ms, with the time kept by the fixture.
struct Rig {
  sim::ArmWorld world;
  WorldPlant plant{world};
  Boards boards{world_config()};
  std::vector<can::Frame> out;
  int ms = 0;
  Rig() { boards.reset(plant, 0.0); }
  double now() const { return ms * 1e-3; }
  bool send(const can::Message& m) { return boards.handle(can::encode(m), plant, now(), out); }
  void step(int n = 1) {
    for (int i = 0; i < n; ++i) {
      boards.step(plant, now(), 1e-3);
      world.step();
      ++ms;
    }
  }
  void settle(int n_ms = 1000) { step(n_ms); }
};

TEST(Boards, BoardInfoTypesAndPing) {
  FakePlant plant;
  Boards b;
  b.reset(plant, 0);
  std::vector<can::Frame> out;
  for (std::uint8_t addr = 1; addr <= 8; ++addr) {
    out.clear();
    ASSERT_TRUE(b.handle(can::encode(can::BoardInfoRequest{addr}), plant, 0, out));
    ASSERT_EQ(out.size(), 1u);
    EXPECT_EQ(out[0].id, 0x700u | addr << 4);
    auto m = can::decode(out[0]);
    ASSERT_TRUE(m);
    const auto& info = std::get<can::BoardInfoReply>(m.value());
    EXPECT_EQ(info.board, addr);
    EXPECT_EQ(info.type, addr <= 2 ? can::BoardType::bll : can::BoardType::dc4);
    EXPECT_GE(info.fw_major, 1);
    out.clear();
    ASSERT_TRUE(b.handle(can::encode(can::PingRequest{addr}), plant, 0, out));
    ASSERT_EQ(out.size(), 1u);
    EXPECT_TRUE(std::holds_alternative<can::PingReply>(can::decode(out[0]).value()));
  }
}

TEST(Boards, StartInPositionModeAndModeRules) {
  FakePlant plant;
  Boards b;
  b.reset(plant, 0);
  std::vector<can::Frame> out;
  auto mode_of = [&](int j) {
    out.clear();
    EXPECT_TRUE(b.handle(can::encode(can::GetControlMode{axis_of(j)}), plant, 0, out));
    EXPECT_EQ(out.size(), 1u);
    const auto r = std::get<can::ControlModeReply>(can::decode(out.at(0)).value());
    EXPECT_EQ(r.from, axis_of(j));
    return r.mode;
  };
  for (int j = 0; j < 16; ++j) EXPECT_EQ(mode_of(j), can::ControlMode::position) << j;
  ASSERT_TRUE(
      b.handle(can::encode(can::SetControlMode{axis_of(3), can::ControlMode::velocity}), plant, 0, out));
  EXPECT_EQ(mode_of(3), can::ControlMode::velocity);
  EXPECT_EQ(mode_of(2), can::ControlMode::position);  // the other axis of the board is untouched
  // hwFault: only forceIdle is accepted, and it ends in idle.
  b.inject_fault(3);
  EXPECT_EQ(mode_of(3), can::ControlMode::hw_fault);
  for (auto m : {can::ControlMode::position, can::ControlMode::velocity, can::ControlMode::torque,
                 can::ControlMode::idle}) {
    EXPECT_FALSE(b.handle(can::encode(can::SetControlMode{axis_of(3), m}), plant, 0, out));
    EXPECT_EQ(mode_of(3), can::ControlMode::hw_fault);
  }
  EXPECT_EQ(b.ignored()[static_cast<int>(Ignore::rejected)], 4u);
  ASSERT_TRUE(
      b.handle(can::encode(can::SetControlMode{axis_of(3), can::ControlMode::force_idle}), plant, 0, out));
  EXPECT_EQ(mode_of(3), can::ControlMode::idle);
  ASSERT_TRUE(
      b.handle(can::encode(can::SetControlMode{axis_of(3), can::ControlMode::torque}), plant, 0, out));
  EXPECT_EQ(mode_of(3), can::ControlMode::torque);
  // Hand joints are kinematic: no torque mode.
  EXPECT_FALSE(
      b.handle(can::encode(can::SetControlMode{axis_of(12), can::ControlMode::torque}), plant, 0, out));
  EXPECT_EQ(mode_of(12), can::ControlMode::position);
}

TEST(Boards, ModeSwitchResetsSetpointAndReferences) {
  FakePlant plant;
  Boards b;
  b.reset(plant, 0);
  std::vector<can::Frame> out;
  ASSERT_TRUE(
      b.handle(can::encode(can::SetControlMode{axis_of(1), can::ControlMode::velocity}), plant, 0, out));
  ASSERT_TRUE(
      b.handle(can::encode(can::VelocityMove{axis_of(1), can::velocity_move_raw(10 * can::kTicksPerDegree),
                                             can::acceleration_move_raw(1000 * can::kTicksPerDegree)}),
               plant, 0, out));
  for (int i = 0; i < 50; ++i) b.step(plant, i * 1e-3, 1e-3);
  EXPECT_GT(b.velocity_reference(1), 0.1);
  plant.q[1] = 0.5;  // the joint is somewhere else than the setpoint
  ASSERT_TRUE(
      b.handle(can::encode(can::SetControlMode{axis_of(1), can::ControlMode::position}), plant, 0.05, out));
  EXPECT_DOUBLE_EQ(b.setpoint(1), 0.5);
  EXPECT_EQ(b.velocity_reference(1), 0.0);
}

TEST(Boards, PositionMoveMinJerkReachesTargetOnTime) {
  Rig r;
  r.settle();
  // Elbow (joint 3) from setup to +10 deg at 20 deg/s average: 0.5 s.
  const double q0 = r.world.position(3);
  const double target = q0 + 10 * kDeg;
  const double t0 = r.now();
  ASSERT_TRUE(r.send(can::PositionMove{axis_of(3), can::degrees_to_ticks(target / kDeg), 200}));
  r.step(250);
  // Halfway in time, a min-jerk profile is halfway in space.
  EXPECT_NEAR(r.boards.setpoint(3), q0 + 5 * kDeg, 0.05 * kDeg);
  EXPECT_NEAR(r.world.position(3), q0 + 5 * kDeg, 1.0 * kDeg);
  r.step(250);
  EXPECT_NEAR(r.now() - t0, 0.5, 1e-9);
  EXPECT_FALSE(r.boards.trajectory_active(3));
  EXPECT_NEAR(r.boards.setpoint(3), target, 1e-4);
  r.step(300);
  EXPECT_NEAR(r.world.position(3), target, 0.2 * kDeg);
  // A hand joint follows the same profile kinematically.
  const double h0 = r.world.position(12);
  ASSERT_TRUE(r.send(can::PositionMove{axis_of(12), can::degrees_to_ticks(10), 1000}));  // 100 deg/s
  const double T = std::abs(h0 / kDeg - 10) / 100;
  r.step(static_cast<int>(std::lround(T * 1000)));
  EXPECT_NEAR(r.world.position(12), 10 * kDeg, 0.05 * kDeg);
}

TEST(Boards, MinJerkShape) {
  EXPECT_EQ(sim::min_jerk(0), 0);
  EXPECT_EQ(sim::min_jerk(1), 1);
  EXPECT_DOUBLE_EQ(sim::min_jerk(0.5), 0.5);
  EXPECT_LT(sim::min_jerk(0.1), 0.1);
}

// Commanded speed per arm joint and a direction away from the nearest limit.
struct VelCase {
  int joint;
  double deg_s;
};

class VelocityTracking : public ::testing::TestWithParam<VelCase> {};

TEST_P(VelocityTracking, SpeedWithinFivePercentAfterRamp) {
  const auto [joint, deg_s] = GetParam();
  Rig r;
  r.settle();
  ASSERT_TRUE(r.send(can::SetControlMode{axis_of(joint), can::ControlMode::velocity}));
  const double acc = 200;  // deg/s^2: ramp of 0.1 s at 20 deg/s
  const auto vm = can::VelocityMove{axis_of(joint), can::velocity_move_raw(deg_s * can::kTicksPerDegree),
                                    can::acceleration_move_raw(acc * can::kTicksPerDegree)};
  const double commanded =
      can::velocity_move_from_raw(vm.velocity) / can::kTicksPerDegree;  // deg/s after rounding
  const double ramp = std::abs(commanded) / acc;
  double worst = 0;
  for (int tick = 0; tick < 60; ++tick) {  // 0.6 s, a VELOCITY_MOVE every 10 ms
    ASSERT_TRUE(r.send(vm));
    r.step(10);
    const double t = (tick + 1) * 0.01;
    if (t > ramp + 0.1) {
      const double v = r.world.velocity(joint) / kDeg;
      worst = std::max(worst, std::abs(v - commanded) / std::abs(commanded));
    }
  }
  EXPECT_LT(worst, 0.05) << "joint " << joint << " commanded " << commanded << " deg/s";
}

INSTANTIATE_TEST_SUITE_P(ArmJoints, VelocityTracking,
                         ::testing::Values(VelCase{0, -20}, VelCase{1, 20}, VelCase{2, 20}, VelCase{3, 20},
                                           VelCase{4, 20}, VelCase{5, -20}, VelCase{6, 20}, VelCase{0, 10},
                                           VelCase{3, -10}));

// The motor's speed ceiling (PWM saturation against back-EMF): shoulder pitch asked for 300 deg/s while
// lifting the arm against gravity tops out below the 210 deg/s no-load speed and lags the reference; the
// elbow at 150 deg/s, below the line, still tracks within 5 %. Drives one joint in velocity mode
// (acceleration 5000 deg/s^2) for `ticks` control ticks; returns the fastest and the last measured speed
// (deg/s).
std::pair<double, double> velocity_burst(Rig& r, int joint, double deg_s, int ticks) {
  EXPECT_TRUE(r.send(can::SetMaxVelocity{axis_of(joint), 400}));
  EXPECT_TRUE(r.send(can::SetControlMode{axis_of(joint), can::ControlMode::velocity}));
  const auto vm = can::VelocityMove{axis_of(joint), can::velocity_move_raw(deg_s * can::kTicksPerDegree),
                                    can::acceleration_move_raw(5000 * can::kTicksPerDegree)};
  double top = 0, last = 0;
  for (int tick = 0; tick < ticks; ++tick) {
    EXPECT_TRUE(r.send(vm));
    r.step(10);
    last = std::abs(r.world.velocity(joint) / kDeg);
    top = std::max(top, last);
  }
  return {top, last};
}

TEST(Boards, MotorSpeedCeilingUnderLoad) {
  Rig pitch;
  pitch.settle();
  const auto [top_pitch, last_pitch] = velocity_burst(pitch, 0, -300, 12);  // negative pitch lifts the arm
  EXPECT_GT(top_pitch, 150);
  EXPECT_LT(top_pitch, 210);
  EXPECT_LT(pitch.boards.setpoint(0) - pitch.world.position(0), -5 * kDeg)
      << "the reference ran ahead: it lags";
  Rig elbow;
  elbow.settle();
  const auto [top_elbow, last_elbow] = velocity_burst(elbow, 3, 150, 12);
  EXPECT_NEAR(last_elbow, 150, 7.5);
  EXPECT_LT(top_elbow, 160);
}

TEST(Boards, VelocityWatchdogStopsJoint) {
  Rig r;
  r.settle();
  const int j = 3;
  ASSERT_TRUE(r.send(can::SetControlMode{axis_of(j), can::ControlMode::velocity}));
  ASSERT_TRUE(r.send(can::SetVelTimeout{axis_of(j), 50}));
  const auto vm = can::VelocityMove{axis_of(j), can::velocity_move_raw(20 * can::kTicksPerDegree),
                                    can::acceleration_move_raw(1000 * can::kTicksPerDegree)};
  for (int i = 0; i < 30; ++i) {
    ASSERT_TRUE(r.send(vm));
    r.step(10);
  }
  EXPECT_GT(r.world.velocity(j) / kDeg, 15);
  // The last VELOCITY_MOVE came at ms 290; now is ms 300.
  r.step(39);  // ms 339: 49 ms without a command
  EXPECT_GT(r.boards.velocity_reference(j), 0);
  r.step(1);  // ms 340: 50 ms, the watchdog fires
  EXPECT_EQ(r.boards.velocity_reference(j), 0);
  r.step(10);  // one control tick later the joint has stopped (below 10 % of the commanded 20 deg/s)
  EXPECT_LT(std::abs(r.world.velocity(j)) / kDeg, 2.0);
  const double q_stop = r.world.position(j);
  r.step(100);
  EXPECT_LT(std::abs(r.world.velocity(j)) / kDeg, 0.2);
  EXPECT_NEAR(r.world.position(j), q_stop, 0.2 * kDeg);
}

TEST(Boards, VelocityWatchdogDefaultIs100ms) {
  FakePlant plant;
  Boards b;
  b.reset(plant, 0);
  std::vector<can::Frame> out;
  ASSERT_TRUE(
      b.handle(can::encode(can::SetControlMode{axis_of(13), can::ControlMode::velocity}), plant, 0, out));
  ASSERT_TRUE(
      b.handle(can::encode(can::VelocityMove{axis_of(13), can::velocity_move_raw(20 * can::kTicksPerDegree),
                                             can::acceleration_move_raw(100000)}),
               plant, 0, out));
  int stopped_at = -1;
  for (int i = 0; i < 200 && stopped_at < 0; ++i) {
    b.step(plant, i * 1e-3, 1e-3);
    if (i > 5 && b.velocity_reference(13) == 0) stopped_at = i + 1;
  }
  EXPECT_EQ(stopped_at, 100);
}

TEST(Boards, SoftLimitsNeverPassed) {
  Rig r;
  r.settle();
  const int j = 3;  // elbow
  const double q0 = r.world.position(j);
  const double max = q0 + 5 * kDeg;
  ASSERT_TRUE(r.send(can::SetMaxPosition{axis_of(j), can::degrees_to_ticks(max / kDeg)}));
  ASSERT_TRUE(r.send(can::SetControlMode{axis_of(j), can::ControlMode::velocity}));
  const auto vm = can::VelocityMove{axis_of(j), can::velocity_move_raw(40 * can::kTicksPerDegree),
                                    can::acceleration_move_raw(400 * can::kTicksPerDegree)};
  double highest = -1e9;
  for (int i = 0; i < 100; ++i) {
    ASSERT_TRUE(r.send(vm));
    for (int k = 0; k < 10; ++k) {
      r.step();
      EXPECT_LE(r.boards.setpoint(j), r.boards.max_position(j) + 1e-12);
      highest = std::max(highest, r.world.position(j));
    }
  }
  EXPECT_LE(highest, max + 0.1 * kDeg);
  EXPECT_NEAR(r.world.position(j), max, 0.2 * kDeg);
  // A position move beyond the limit is clamped to it.
  ASSERT_TRUE(r.send(can::SetControlMode{axis_of(j), can::ControlMode::position}));
  ASSERT_TRUE(r.send(can::PositionMove{axis_of(j), can::degrees_to_ticks(max / kDeg + 20), 300}));
  EXPECT_NEAR(r.boards.position_target(j), r.boards.max_position(j), 1e-12);
  // Hardware limits bound the soft ones.
  ASSERT_TRUE(r.send(can::SetMinPosition{axis_of(j), can::degrees_to_ticks(-170)}));
  EXPECT_DOUBLE_EQ(r.boards.min_position(j), sim::ArmWorld::lower_limit(j));
}

TEST(Boards, TorqueModeSignAndGravity) {
  // Zero torque: the shoulder pitch moves under gravity (the arm falls).
  {
    Rig r;
    r.settle();
    const double q0 = r.world.position(0);
    ASSERT_TRUE(r.send(can::SetControlMode{axis_of(0), can::ControlMode::torque}));
    r.step(100);
    EXPECT_GT(std::abs(r.world.position(0) - q0), 0.5 * kDeg);
    EXPECT_EQ(r.boards.torque_output(0), 0.0);
  }
  for (double nm : {+4.0, -4.0}) {
    Rig r;
    r.settle();
    // Hold gravity with the position-mode torque, then add nm on top through torque mode.
    const double hold = r.boards.torque_output(0);
    ASSERT_TRUE(r.send(can::SetControlMode{axis_of(0), can::ControlMode::torque}));
    ASSERT_TRUE(r.send(can::SetDesiredTorque{axis_of(0), can::torque_raw(0, hold + nm)}));
    const double q0 = r.world.position(0);
    r.step(50);
    EXPECT_NEAR(r.boards.torque_output(0), hold + nm, 1e-3);
    EXPECT_EQ(r.world.position(0) > q0, nm > 0) << nm;
  }
}

TEST(Boards, MalformedFramesCountedAndIgnored) {
  FakePlant plant;
  Boards b;
  b.reset(plant, 0);
  std::vector<can::Frame> out;
  auto count = [&](Ignore r) { return b.ignored()[static_cast<int>(r)]; };
  can::Frame f = can::encode(can::PositionMove{axis_of(2), 1000, 100});
  f.len = 5;  // too short
  EXPECT_FALSE(b.handle(f, plant, 0, out));
  EXPECT_EQ(count(Ignore::bad_length), 1u);
  can::Frame unknown{0x003, 2, {0x55, 0}};  // command 0x55 to board 3
  EXPECT_FALSE(b.handle(unknown, plant, 0, out));
  EXPECT_EQ(count(Ignore::unknown_command), 1u);
  can::Frame bad_addr = can::encode(can::GetControlMode{{1, 0}});
  bad_addr.id = 0x00A;  // board 10 does not exist
  EXPECT_FALSE(b.handle(bad_addr, plant, 0, out));
  EXPECT_EQ(count(Ignore::bad_address), 1u);
  can::Frame bad_mode = can::encode(can::SetControlMode{axis_of(0), can::ControlMode::idle});
  bad_mode.data[1] = 0x42;
  EXPECT_FALSE(b.handle(bad_mode, plant, 0, out));
  can::Frame reply = can::encode(can::ControlModeReply{{2, 0}, can::ControlMode::idle});  // a board's reply
  EXPECT_FALSE(b.handle(reply, plant, 0, out));
  can::Frame huge{0x001, 9, {}};
  EXPECT_FALSE(b.handle(huge, plant, 0, out));
  can::Frame cls5{0x501, 1, {}};
  EXPECT_FALSE(b.handle(cls5, plant, 0, out));
  EXPECT_TRUE(out.empty());
  EXPECT_EQ(b.ignored_total(), 7u);
  EXPECT_EQ(b.mode(0), can::ControlMode::position);
}

// Everything the boards expose, to tell whether a frame changed anything.
struct BoardsSnapshot {
  std::array<can::ControlMode, 16> mode{};
  std::array<double, 16> setpoint{}, vel_ref{}, torque{}, target{}, min_pos{}, max_pos{};
  std::array<bool, 16> trajectory{};
  std::array<std::uint32_t, 8> mask{};
  std::uint64_t position_moves = 0;
  bool operator==(const BoardsSnapshot&) const = default;
};
BoardsSnapshot snapshot(const Boards& b) {
  BoardsSnapshot s;
  for (int j = 0; j < 16; ++j) {
    s.mode[j] = b.mode(j);
    s.setpoint[j] = b.setpoint(j);
    s.vel_ref[j] = b.velocity_reference(j);
    s.torque[j] = b.torque_output(j);
    s.target[j] = b.position_target(j);
    s.min_pos[j] = b.min_position(j);
    s.max_pos[j] = b.max_position(j);
    s.trajectory[j] = b.trajectory_active(j);
  }
  for (std::uint8_t board = 1; board <= 8; ++board) s.mask[board - 1] = b.bcast_mask(board);
  s.position_moves = b.position_moves();
  return s;
}

// The contract of Boards::handle: a frame it does not use (returns false) is counted once, answers nothing
// and changes nothing. Every id, every length and first bytes that name every command the boards know (so
// valid commands are among them and change the state, as they should): after each ignored frame the state is
// what it was, and at the end the boards behave exactly as a twin that was sent only the frames they used.
TEST(Boards, IgnoredFramesChangeNothing) {
  FakePlant plant;  // at the setup posture: inside every joint's limits, so the final moves are not blocked
  for (int j = 0; j < robot::kArmJoints; ++j) plant.q[j] = robot::kSetupDeg[j] * kDeg;
  Boards b;
  Boards twin;
  b.reset(plant, 0);
  twin.reset(plant, 0);
  std::vector<can::Frame> out, twin_out;
  std::uint64_t used = 0, ignored = 0;
  const std::uint8_t first_bytes[] = {0x00, 0x04, 0x07, 0x87, 0x09, 0x89, 0x14, 0x1B, 0x1C, 0x9C,
                                      0x2C, 0x2E, 0x40, 0x42, 0x44, 0x49, 0x56, 0x7F, 0xFF};
  for (std::uint32_t id = 0; id < 0x800; ++id) {
    for (std::uint8_t len = 0; len <= 8; ++len) {
      for (const std::uint8_t first : first_bytes) {
        const can::Frame g{id, len, {first, 0x02, 0x37, 0x80, 0, 1, 2, 3}};
        const BoardsSnapshot before = snapshot(b);
        const std::uint64_t ignored_before = b.ignored_total();
        out.clear();
        if (b.handle(g, plant, 0, out)) {
          ++used;
          twin_out.clear();
          ASSERT_TRUE(twin.handle(g, plant, 0, twin_out));
          ASSERT_EQ(out, twin_out);
          continue;
        }
        ++ignored;
        ASSERT_TRUE(out.empty()) << "ignored frame 0x" << std::hex << id << " len " << int{len}
                                 << " answered";
        ASSERT_EQ(b.ignored_total(), ignored_before + 1) << std::hex << "frame 0x" << id;
        ASSERT_TRUE(snapshot(b) == before)
            << "ignored frame 0x" << std::hex << id << " len " << std::dec << int{len} << " first byte 0x"
            << std::hex << int{first} << " changed the boards";
      }
    }
  }
  // Both kinds were exercised: valid commands and the frames the boards cannot use.
  EXPECT_GT(used, 100u);
  EXPECT_GT(ignored, 100000u);
  EXPECT_EQ(b.ignored_total(), ignored + twin.ignored_total());
  // Hidden state (timeouts, ramps, integrators, STATUS schedule) shows in what the boards do next: run both
  // for 300 ms through a velocity move of every arm joint that the watchdog ends, against identical plants.
  FakePlant p1 = plant, p2 = plant;
  for (auto* boards : {&b, &twin}) {
    std::vector<can::Frame> ignore_replies;
    for (int j = 0; j < robot::kArmJoints; ++j) {
      ASSERT_TRUE(boards->handle(can::encode(can::SetControlMode{axis_of(j), can::ControlMode::velocity}),
                                 plant, 0, ignore_replies));
      const auto velocity = static_cast<std::int16_t>(j % 2 == 0 ? 200 : -200);
      ASSERT_TRUE(boards->handle(can::encode(can::VelocityMove{axis_of(j), velocity, 100}), plant, 0,
                                 ignore_replies));
    }
  }
  for (int ms = 0; ms < 300; ++ms) {
    const double now = ms * 1e-3;
    b.step(p1, now, 1e-3);
    twin.step(p2, now, 1e-3);
    ASSERT_EQ(p1.tau, p2.tau) << "at " << ms << " ms";
    ASSERT_EQ(p1.q, p2.q) << "at " << ms << " ms";
    if (ms % 10 == 0) {
      out.clear();
      twin_out.clear();
      b.emit_periodic(p1, now, out);
      twin.emit_periodic(p2, now, twin_out);
      ASSERT_EQ(out, twin_out) << "at " << ms << " ms";
    }
  }
  EXPECT_TRUE(snapshot(b) == snapshot(twin));
}

TEST(Boards, PeriodicFramesAndBroadcastPolicy) {
  FakePlant plant;
  plant.q[0] = 10 * kDeg;
  plant.q[1] = -5 * kDeg;
  Boards b;
  b.reset(plant, 0);
  std::vector<can::Frame> out;
  b.emit_periodic(plant, 0.01, out);
  // Default: POSITION, VELOCITY, TORQUE, STATUS (first time) for each of the 8 boards.
  ASSERT_EQ(out.size(), 32u);
  auto pos = std::get<can::PositionFrame>(can::decode(out[0]).value());
  EXPECT_EQ(pos.board, 1);
  EXPECT_NEAR(pos.position[0], 10 * can::kTicksPerDegree, 1);
  EXPECT_NEAR(pos.position[1], -5 * can::kTicksPerDegree, 1);
  auto st = std::get<can::StatusFrame>(can::decode(out[3]).value());
  EXPECT_EQ(st.axis[0].mode, can::ControlMode::position);
  // STATUS only on change or every 100 ms.
  out.clear();
  b.emit_periodic(plant, 0.02, out);
  EXPECT_EQ(out.size(), 24u);
  ASSERT_TRUE(
      b.handle(can::encode(can::SetControlMode{axis_of(4), can::ControlMode::idle}), plant, 0.02, out));
  out.clear();
  b.emit_periodic(plant, 0.03, out);
  EXPECT_EQ(out.size(), 25u);  // board 3's STATUS changed
  out.clear();
  b.emit_periodic(plant, 0.11, out);
  EXPECT_EQ(out.size(), 31u);  // 100 ms since the first STATUS (board 3's came at 0.03)
  // Only POSITION on board 2.
  ASSERT_TRUE(b.handle(can::encode(can::SetBcastPolicy{{2, 0}, can::bcast_bit(can::PeriodicType::position)}),
                       plant, 0.11, out));
  out.clear();
  b.emit_periodic(plant, 0.12, out);
  EXPECT_EQ(out.size(), 22u);  // board 2: POSITION only
  b.set_muted(5, true);
  out.clear();
  b.emit_periodic(plant, 0.13, out);
  EXPECT_EQ(out.size(),
            20u);  // board 5 muted: 6 x 3 + board 2's POSITION + board 3's STATUS (due 100 ms after 0.03)
  ASSERT_FALSE(b.handle(can::encode(can::GetControlMode{{5, 0}}), plant, 0.13, out));
  EXPECT_EQ(b.ignored()[static_cast<int>(Ignore::muted)], 1u);
}

TEST(Boards, EncoderPositionReply) {
  FakePlant plant;
  plant.q[6] = 12.5 * kDeg;
  plant.qd[6] = 10 * kDeg;
  Boards b;
  b.reset(plant, 0);
  std::vector<can::Frame> out;
  ASSERT_TRUE(b.handle(can::encode(can::GetEncoderPosition{axis_of(6)}), plant, 0, out));
  ASSERT_EQ(out.size(), 1u);
  const auto r = std::get<can::EncoderPositionReply>(can::decode(out[0]).value());
  EXPECT_EQ(r.from, axis_of(6));
  EXPECT_NEAR(r.position, 12.5 * can::kTicksPerDegree, 1);
  EXPECT_NEAR(r.speed * can::kVelocityFeedbackScale, 10 * can::kTicksPerDegree, can::kVelocityFeedbackScale);
}

TEST(Boards, StopTrajectoryHoldsWhereTheProfileIs) {
  Rig r;
  r.settle();
  const double q0 = r.world.position(2);
  ASSERT_TRUE(r.send(can::PositionMove{axis_of(2), can::degrees_to_ticks(q0 / kDeg + 20), 200}));
  r.step(300);
  ASSERT_TRUE(r.send(can::StopTrajectory{axis_of(2)}));
  const double sp = r.boards.setpoint(2);
  r.step(500);
  EXPECT_DOUBLE_EQ(r.boards.setpoint(2), sp);
  EXPECT_LT(sp, q0 + 20 * kDeg);
  EXPECT_GT(sp, q0 + 1 * kDeg);
}

}  // namespace
