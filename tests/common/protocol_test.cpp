// lancio::common protocol: unit conversions, golden frames worked out by hand from the tables of
// docs/design.md "CAN protocol", round trips, decode errors, random frames, and no allocation on the
// real-time paths.
#include "lancio/common/protocol.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <random>
#include <set>

#include "alloc_counter.hpp"
#include "test_messages.hpp"

namespace lancio::can {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr std::int16_t kI16Max = std::numeric_limits<std::int16_t>::max();
constexpr std::int16_t kI16Min = std::numeric_limits<std::int16_t>::min();
constexpr std::int32_t kI32Max = std::numeric_limits<std::int32_t>::max();
constexpr std::int32_t kI32Min = std::numeric_limits<std::int32_t>::min();

Frame make_frame(std::uint32_t id, std::initializer_list<std::uint8_t> bytes) {
  Frame f;
  f.id = id;
  f.len = static_cast<std::uint8_t>(bytes.size());
  std::size_t i = 0;
  for (auto b : bytes) f.data[i++] = b;
  return f;
}

Errc decode_error(const Frame& f) {
  return decode(f).error();
}

// ---- ids -------------------------------------------------------------------------------------------------

TEST(Ids, LayoutMatchesDesign) {
  EXPECT_EQ(make_id(MsgClass::polling_motor, 0, 13), 0x00Du);
  EXPECT_EQ(make_id(MsgClass::polling_motor, 13, 0), 0x0D0u);
  EXPECT_EQ(make_id(MsgClass::periodic_motor, 3, 1), 0x131u);
  EXPECT_EQ(make_id(MsgClass::periodic_analog, kTrackerAddress, kPalmType), 0x3E1u);
  EXPECT_EQ(make_id(MsgClass::bootloader, 0, 13), 0x70Du);
  EXPECT_EQ(id_class(0x6F3), MsgClass::hil);
  EXPECT_EQ(id_src(0x6F3), 0xF);
  EXPECT_EQ(id_low(0x6F3), 3);
  EXPECT_EQ(bcast_bit(PeriodicType::position), 0x01u);
  EXPECT_EQ(bcast_bit(PeriodicType::torque), 0x80u);
}

TEST(Ids, JointsMapToBoardsAndAxes) {
  for (int j = 0; j < kAllJoints; ++j) {
    EXPECT_EQ(board_of_joint(j), 1 + j / 2);
    EXPECT_EQ(axis_of_joint(j), j % 2);
    EXPECT_EQ(joint_of(board_of_joint(j), axis_of_joint(j)), j);
  }
  EXPECT_EQ(board_of_joint(3), 2);
  EXPECT_EQ(axis_of_joint(3), 1);
  EXPECT_EQ(expected_board_type(1), BoardType::bll);
  EXPECT_EQ(expected_board_type(2), BoardType::bll);
  EXPECT_EQ(expected_board_type(3), BoardType::dc4);
  EXPECT_EQ(expected_board_type(8), BoardType::dc4);
}

// ---- unit conversions ------------------------------------------------------------------------------------

TEST(Units, DegreesAndTicks) {
  EXPECT_NEAR(kTicksPerDegree, 182.044, 1e-3);
  EXPECT_EQ(degrees_to_ticks(1.0), 182);  // 182.044 -> 182
  EXPECT_EQ(degrees_to_ticks(-1.0), -182);
  EXPECT_EQ(degrees_to_ticks(45.0), 8192);  // exactly 65536 / 8
  EXPECT_EQ(degrees_to_ticks(360.0), 65536);
  EXPECT_EQ(degrees_to_ticks(0.0027), 0);  // 0.49 tick -> 0
  EXPECT_EQ(degrees_to_ticks(0.0028), 1);  // 0.51 tick -> 1 (nearest, not truncation)
  EXPECT_EQ(degrees_to_ticks(-0.0028), -1);
  EXPECT_DOUBLE_EQ(ticks_to_degrees(65536), 360.0);
  EXPECT_DOUBLE_EQ(ticks_to_degrees(-8192), -45.0);
  EXPECT_NEAR(ticks_to_degrees(182), 0.99976, 1e-5);
}

TEST(Units, DegreesSaturateAtInt32) {
  EXPECT_EQ(degrees_to_ticks(1e12), kI32Max);
  EXPECT_EQ(degrees_to_ticks(-1e12), kI32Min);
  EXPECT_EQ(degrees_to_ticks(kInf), kI32Max);
  EXPECT_EQ(degrees_to_ticks(-kInf), kI32Min);
  EXPECT_EQ(degrees_to_ticks(kNaN), 0);
  // The last representable degrees map to the bound, one tick further does not wrap.
  EXPECT_EQ(degrees_to_ticks(ticks_to_degrees(kI32Max)), kI32Max);
  EXPECT_EQ(degrees_to_ticks(ticks_to_degrees(kI32Max) + 1.0), kI32Max);
  EXPECT_EQ(degrees_to_ticks(ticks_to_degrees(kI32Min) - 1.0), kI32Min);
}

TEST(Units, DegreesRoundTripWithinHalfATick) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> deg(-720.0, 720.0);
  for (int i = 0; i < 10000; ++i) {
    const double d = deg(rng);
    EXPECT_LE(std::abs(ticks_to_degrees(degrees_to_ticks(d)) - d), 0.5 / kTicksPerDegree + 1e-12);
  }
}

TEST(Units, VelocityMove) {
  // 10 deg/s = 1820.44 ticks/s -> 256 * 1820.44 / 1000 = 466.03 -> 466
  EXPECT_EQ(velocity_move_raw(10.0 * kTicksPerDegree), 466);
  EXPECT_EQ(velocity_move_raw(-10.0 * kTicksPerDegree), -466);
  EXPECT_EQ(velocity_move_raw(0.0), 0);
  EXPECT_EQ(velocity_move_raw(1.953125), 1);  // exactly 0.5 raw: rounds half away from zero
  EXPECT_EQ(velocity_move_raw(-1.953125), -1);
  EXPECT_EQ(velocity_move_raw(1.9), 0);  // 0.486 raw
  EXPECT_EQ(velocity_move_raw(1e9), kI16Max);
  EXPECT_EQ(velocity_move_raw(-1e9), kI16Min);
  EXPECT_EQ(velocity_move_raw(kInf), kI16Max);
  EXPECT_EQ(velocity_move_raw(kNaN), 0);
  // The bound itself: 32767 raw = 127996.09 ticks/s.
  EXPECT_EQ(velocity_move_raw(velocity_move_from_raw(kI16Max)), kI16Max);
  EXPECT_EQ(velocity_move_raw(velocity_move_from_raw(kI16Max) + 10.0), kI16Max);
  EXPECT_DOUBLE_EQ(velocity_move_from_raw(256), 1000.0);
  EXPECT_DOUBLE_EQ(velocity_move_from_raw(-256), -1000.0);
}

TEST(Units, AccelerationMoveIsAtLeastOne) {
  // 100 deg/s^2 = 18204.4 ticks/s^2 -> 256 * 18204.4 / 1e6 = 4.66 -> 5
  EXPECT_EQ(acceleration_move_raw(100.0 * kTicksPerDegree), 5);
  EXPECT_EQ(acceleration_move_raw(0.0), 1);
  EXPECT_EQ(acceleration_move_raw(1.0), 1);
  EXPECT_EQ(acceleration_move_raw(-1e6), 1);
  EXPECT_EQ(acceleration_move_raw(-1e12), 1);
  EXPECT_EQ(acceleration_move_raw(kNaN), 1);
  EXPECT_EQ(acceleration_move_raw(1e12), kI16Max);
  EXPECT_EQ(acceleration_move_raw(kInf), kI16Max);
  EXPECT_EQ(acceleration_move_raw(7812.5), 2);  // exactly 2.0 raw
  EXPECT_DOUBLE_EQ(acceleration_move_from_raw(256), 1e6);
}

TEST(Units, Torque) {
  EXPECT_EQ(torque_raw(0, 2.0), 8192);  // 32768 * 2 / 8
  EXPECT_EQ(torque_raw(3, -8.0), -32768);
  EXPECT_EQ(torque_raw(4, 2.0), 32768);  // joints 4-7: TorqueMax 2 Nm
  EXPECT_EQ(torque_raw(7, 0.5), 8192);
  EXPECT_EQ(torque_raw(0, 1e9), kI32Max);
  EXPECT_EQ(torque_raw(0, -1e9), kI32Min);
  EXPECT_EQ(torque_raw(0, kNaN), 0);
  EXPECT_EQ(torque_raw(-1, 1.0), 0);  // no TorqueMax: refuse rather than index out of bounds
  EXPECT_EQ(torque_raw(8, 1.0), 0);
  EXPECT_DOUBLE_EQ(torque_from_raw(0, 8192), 2.0);
  EXPECT_DOUBLE_EQ(torque_from_raw(5, -16384), -1.0);
  EXPECT_DOUBLE_EQ(torque_from_raw(8, 8192), 0.0);
  EXPECT_DOUBLE_EQ(torque_from_raw(-3, 8192), 0.0);
}

TEST(Units, Palm) {
  // SETUP = (0.1141, 0.5582, 0.2639) m -> (1141, 5582, 2639) x 0.1 mm
  EXPECT_EQ(palm_units(0.1141), 1141);
  EXPECT_EQ(palm_units(0.5582), 5582);
  EXPECT_EQ(palm_units(0.2639), 2639);
  EXPECT_EQ(palm_units(-0.00004), 0);
  EXPECT_EQ(palm_units(-0.00006), -1);
  EXPECT_EQ(palm_units(10.0), kI16Max);  // +-3.2767 m is the wire range
  EXPECT_EQ(palm_units(-10.0), kI16Min);
  EXPECT_EQ(palm_units(kNaN), 0);
  EXPECT_DOUBLE_EQ(palm_metres(5582), 0.5582);
  EXPECT_DOUBLE_EQ(palm_metres(-1), -0.0001);
}

TEST(Units, PositionMoveSpeedAndVelocityFeedback) {
  EXPECT_EQ(position_move_speed_raw(20.0), 200);
  EXPECT_EQ(position_move_speed_raw(-0.04), 0);
  EXPECT_EQ(position_move_speed_raw(1e6), kI16Max);
  EXPECT_EQ(position_move_speed_raw(-1e6), kI16Min);
  EXPECT_DOUBLE_EQ(position_move_speed_from_raw(200), 20.0);
  // 10 deg/s = 1820.44 ticks/s -> 1820.44 * 32 / 1000 = 58.25 -> 58
  EXPECT_EQ(velocity_feedback_raw(10.0 * kTicksPerDegree), 58);
  EXPECT_EQ(velocity_feedback_raw(1e9), kI16Max);
  EXPECT_EQ(velocity_feedback_raw(-1e9), kI16Min);
  EXPECT_DOUBLE_EQ(velocity_feedback_from_raw(32), 1000.0);
}

// ---- golden frames, worked out by hand from docs/design.md "CAN protocol" ------------------------------

void expect_golden(const Message& m, const Frame& golden) {
  const Frame f = encode(m);
  EXPECT_EQ(f.id, golden.id) << std::hex << f.id;
  EXPECT_EQ(f.len, golden.len);
  EXPECT_EQ(f.data, golden.data);
  const auto d = decode(golden);
  ASSERT_TRUE(d.ok()) << to_string(d.error());
  EXPECT_EQ(d.value(), m);
}

TEST(Golden, VelocityMoveJoint3) {
  // Joint 3 -> board 1 + 3/2 = 2, axis 3%2 = 1; id = class 0 | src 0 | dst 2 = 0x002.
  // data[0] = 1<<7 | 28 = 0x9C. 10 deg/s = 1820.44 ticks/s;
  // vel = 256 * 1820.44 / 1000 = 466.03 -> 466 = 0x01D2 -> D2 01.
  // 100 deg/s^2 = 18204.4 ticks/s^2; acc = 256 * 18204.4 / 1e6 = 4.66 -> 5 -> 05 00. DLC 1 + 4 = 5.
  const VelocityMove m{{board_of_joint(3), axis_of_joint(3)},
                       velocity_move_raw(10 * kTicksPerDegree),
                       acceleration_move_raw(100 * kTicksPerDegree)};
  expect_golden(m, make_frame(0x002, {0x9C, 0xD2, 0x01, 0x05, 0x00}));
}

TEST(Golden, PositionMoveJoint0) {
  // Joint 0 -> board 1, axis 0; id 0x001; data[0] = 0<<7 | 27 = 0x1B.
  // 30 deg = 30 * 182.044 = 5461.33 -> 5461 = 0x00001555 -> 55 15 00 00; 20 deg/s in 0.1 deg/s = 200 = 0x00C8
  // -> C8 00. DLC 1 + 6 = 7.
  const PositionMove m{{1, 0}, degrees_to_ticks(30.0), position_move_speed_raw(20.0)};
  expect_golden(m, make_frame(0x001, {0x1B, 0x55, 0x15, 0x00, 0x00, 0xC8, 0x00}));
}

TEST(Golden, PositionMoveNegativeJoint1) {
  // Joint 1 -> board 1, axis 1; id 0x001; data[0] = 0x80 | 27 = 0x9B.
  // -30 deg -> -5461 = 0xFFFFEAAB -> AB EA FF FF (two's complement, little-endian); 10 deg/s -> 100 -> 64 00.
  const PositionMove m{{1, 1}, degrees_to_ticks(-30.0), position_move_speed_raw(10.0)};
  expect_golden(m, make_frame(0x001, {0x9B, 0xAB, 0xEA, 0xFF, 0xFF, 0x64, 0x00}));
}

TEST(Golden, PositionPeriodicBoard3) {
  // Board 3 (joints 4, 5) POSITION: id = class 1 | src 3 | type 1 = 0x131.
  // pos0 = 45 deg = 45 * 65536 / 360 = 8192 = 0x00002000 -> 00 20 00 00;
  // pos1 = -90 deg = -16384 = 0xFFFFC000 -> 00 C0 FF FF. DLC 8.
  const PositionFrame m{3, {degrees_to_ticks(45.0), degrees_to_ticks(-90.0)}};
  expect_golden(m, make_frame(0x131, {0x00, 0x20, 0x00, 0x00, 0x00, 0xC0, 0xFF, 0xFF}));
}

TEST(Golden, SetControlModeJoint5Velocity) {
  // Joint 5 -> board 3, axis 1; id 0x003; data[0] = 0x80 | 9 = 0x89; mode velocity = 0x02. DLC 2.
  const SetControlMode m{{board_of_joint(5), axis_of_joint(5)}, ControlMode::velocity};
  expect_golden(m, make_frame(0x003, {0x89, 0x02}));
}

TEST(Golden, SetDesiredTorqueJoint0) {
  // 2 Nm on joint 0 (TorqueMax 8): 32768 * 2 / 8 = 8192 = 0x00002000 -> 00 20 00 00.
  // Board 1 axis 0: id 0x001, data[0] = 44 = 0x2C. DLC 5.
  const SetDesiredTorque m{{1, 0}, torque_raw(0, 2.0)};
  expect_golden(m, make_frame(0x001, {0x2C, 0x00, 0x20, 0x00, 0x00}));
}

TEST(Golden, SetDesiredTorqueJoint4Negative) {
  // -1 Nm on joint 4 (TorqueMax 2): 32768 * -1 / 2 = -16384 = 0xFFFFC000 -> 00 C0 FF FF.
  // Joint 4 -> board 3 axis 0: id 0x003, data[0] = 0x2C. DLC 5.
  const SetDesiredTorque m{{3, 0}, torque_raw(4, -1.0)};
  expect_golden(m, make_frame(0x003, {0x2C, 0x00, 0xC0, 0xFF, 0xFF}));
}

TEST(Golden, PalmAtSetup) {
  // SETUP = (0.1141, 0.5582, 0.2639) m -> (1141, 5582, 2639) in 0.1 mm.
  // 1141 = 0x0475 -> 75 04; 5582 = 0x15CE -> CE 15; 2639 = 0x0A4F -> 4F 0A; seq 7 -> 07 00.
  // id = class 3 | src 14 | type 1 = 0x3E1. DLC 8.
  const PalmFrame m{palm_units(0.1141), palm_units(0.5582), palm_units(0.2639), 7};
  expect_golden(m, make_frame(0x3E1, {0x75, 0x04, 0xCE, 0x15, 0x4F, 0x0A, 0x07, 0x00}));
}

TEST(Golden, Tick) {
  // TICK 1000 with dt 10 ms: 1000 = 0x3E8 -> E8 03 00 00; 10000 us = 0x2710 -> 10 27 00 00. id 0x601, DLC 8.
  expect_golden(TickFrame{1000, 10000}, make_frame(0x601, {0xE8, 0x03, 0x00, 0x00, 0x10, 0x27, 0x00, 0x00}));
}

TEST(Golden, SimReset) {
  // SIM_RESET variant 0x12345678: id 0x602, 78 56 34 12, DLC 4.
  expect_golden(SimResetFrame{0x12345678}, make_frame(0x602, {0x78, 0x56, 0x34, 0x12}));
}

TEST(Golden, TickDoneAndBall) {
  // TICK_DONE 1000: id 0x6F2, E8 03 00 00, DLC 4.
  expect_golden(TickDoneFrame{1000}, make_frame(0x6F2, {0xE8, 0x03, 0x00, 0x00}));
  // BALL flying at (0, 1, 0.5) m -> (0, 10000, 5000) = (0x0000, 0x2710, 0x1388), state 1. id 0x6F3, DLC 7.
  expect_golden(BallFrame{0, 10000, 5000, BallState::flying},
                make_frame(0x6F3, {0x00, 0x00, 0x10, 0x27, 0x88, 0x13, 0x01}));
  // TRUTH (-0.0001, 0, 0.0002) m -> (-1, 0, 2) -> FF FF 00 00 02 00. id 0x6F4, DLC 6.
  expect_golden(TruthFrame{-1, 0, 2}, make_frame(0x6F4, {0xFF, 0xFF, 0x00, 0x00, 0x02, 0x00}));
}

TEST(Golden, BoardInfo) {
  // Request to board 5: id = class 7 | src 0 | dst 5 = 0x705, [0xFF], DLC 1.
  expect_golden(BoardInfoRequest{5}, make_frame(0x705, {0xFF}));
  // Reply from board 2 (BLL = 4), firmware 1.2 build 3: id = class 7 | src 2 | dst 0 = 0x720,
  // [0xFF, 4, 1, 2, 3], DLC 5.
  expect_golden(BoardInfoReply{2, BoardType::bll, 1, 2, 3},
                make_frame(0x720, {0xFF, 0x04, 0x01, 0x02, 0x03}));
  // Ping board 8 and its reply: 0x708 [4] and 0x780 [4].
  expect_golden(PingRequest{8}, make_frame(0x708, {0x04}));
  expect_golden(PingReply{8}, make_frame(0x780, {0x04}));
}

TEST(Golden, EncoderPositionReply) {
  // Board 4 axis 1 answers GET_ENCODER_POSITION: id = class 0 | src 4 | dst 0 = 0x040;
  // data[0] = 0x80 | 20 = 0x94; pos 1000 = 0x3E8 -> E8 03 00 00; speed -2 = 0xFFFE -> FE FF. DLC 7.
  expect_golden(EncoderPositionReply{{4, 1}, 1000, -2},
                make_frame(0x040, {0x94, 0xE8, 0x03, 0x00, 0x00, 0xFE, 0xFF}));
  // And the request: id 0x004, [0x94], DLC 1.
  expect_golden(GetEncoderPosition{{4, 1}}, make_frame(0x004, {0x94}));
}

TEST(Golden, StatusAndBcastPolicy) {
  // Board 1 STATUS: id 0x113; axis 0 fault 0 mode velocity (2), axis 1 fault 1 mode hwFault (0xA0),
  // can_status 0, overflow 0, tx 3, rx 4.
  StatusFrame s;
  s.board = 1;
  s.axis[0] = {0, ControlMode::velocity};
  s.axis[1] = {1, ControlMode::hw_fault};
  s.tx_errors = 3;
  s.rx_errors = 4;
  expect_golden(s, make_frame(0x113, {0x00, 0x02, 0x01, 0xA0, 0x00, 0x00, 0x03, 0x04}));
  // SET_BCAST_POLICY POSITION | STATUS | VELOCITY = bit0 | bit2 | bit6 = 0x45 to board 1 axis 0:
  // id 0x001, data[0] = 73 = 0x49, 45 00 00 00. DLC 5.
  const std::uint32_t mask =
      bcast_bit(PeriodicType::position) | bcast_bit(PeriodicType::status) | bcast_bit(PeriodicType::velocity);
  expect_golden(SetBcastPolicy{{1, 0}, mask}, make_frame(0x001, {0x49, 0x45, 0x00, 0x00, 0x00}));
  // SET_VEL_TIMEOUT 100 ms to board 2 axis 0: id 0x002, [86 = 0x56, 0x64, 0x00], DLC 3.
  expect_golden(SetVelTimeout{{2, 0}, 100}, make_frame(0x002, {0x56, 0x64, 0x00}));
}

// ---- round trips ---------------------------------------------------------------------------------------

TEST(RoundTrip, EveryAlternativeWithRandomValues) {
  test::Gen gen(42);
  std::set<std::size_t> seen;
  for (int rep = 0; rep < 500; ++rep) {
    for (std::size_t i = 0; i < test::kAlternatives; ++i) {
      const Message m = gen.message(i);
      ASSERT_EQ(m.index(), i);
      const Frame f = encode(m);
      ASSERT_LE(f.len, 8);
      for (std::size_t b = f.len; b < 8; ++b) ASSERT_EQ(f.data[b], 0) << "bytes past len are zero";
      const auto d = decode(f);
      ASSERT_TRUE(d.ok()) << "alternative " << i << ": " << to_string(d.error());
      ASSERT_EQ(d.value(), m) << "alternative " << i;
      seen.insert(d.value().index());
    }
  }
  EXPECT_EQ(seen.size(), test::kAlternatives);
}

TEST(RoundTrip, ExpectedLengths) {
  const std::pair<Message, int> cases[] = {
      {GetControlMode{}, 1},     {SetControlMode{}, 2},
      {GetEncoderPosition{}, 1}, {PositionMove{}, 7},
      {VelocityMove{}, 5},       {SetDesiredTorque{}, 5},
      {StopTrajectory{}, 1},     {SetMinPosition{}, 5},
      {SetMaxPosition{}, 5},     {SetMaxVelocity{}, 3},
      {SetBcastPolicy{}, 5},     {SetVelTimeout{}, 3},
      {ControlModeReply{}, 2},   {EncoderPositionReply{}, 7},
      {PositionFrame{}, 8},      {StatusFrame{}, 8},
      {VelocityFrame{}, 8},      {TorqueFrame{}, 8},
      {PalmFrame{}, 8},          {TickFrame{}, 8},
      {TickDoneFrame{}, 4},      {BallFrame{}, 7},
      {TruthFrame{}, 6},         {BoardInfoRequest{}, 1},
      {PingRequest{}, 1},        {BoardInfoReply{}, 5},
      {PingReply{}, 1},          {SimResetFrame{}, 4},
  };
  static_assert(std::size(cases) == test::kAlternatives);
  for (const auto& [m, len] : cases) EXPECT_EQ(encode(m).len, len) << "alternative " << m.index();
}

TEST(RoundTrip, DecodeIgnoresBytesPastLen) {
  test::Gen gen(7);
  for (std::size_t i = 0; i < test::kAlternatives; ++i) {
    const Message m = gen.message(i);
    Frame f = encode(m);
    for (std::size_t b = f.len; b < 8; ++b) f.data[b] = 0xA5;
    const auto d = decode(f);
    ASSERT_TRUE(d.ok());
    EXPECT_EQ(d.value(), m);
  }
}

TEST(RoundTrip, DirectionFollowsSrcNibble) {
  // Same board and command byte: from the host it is a command, from the board a reply.
  auto cmd = decode(make_frame(0x003, {0x07}));
  ASSERT_TRUE(cmd.ok());
  EXPECT_TRUE(std::holds_alternative<GetControlMode>(cmd.value()));
  auto rep = decode(make_frame(0x030, {0x07, 0x01}));
  ASSERT_TRUE(rep.ok());
  ASSERT_TRUE(std::holds_alternative<ControlModeReply>(rep.value()));
  EXPECT_EQ(std::get<ControlModeReply>(rep.value()).from, (Axis{3, 0}));
  EXPECT_EQ(std::get<ControlModeReply>(rep.value()).mode, ControlMode::position);
}

// ---- decode errors ----------------------------------------------------------------------------------------

TEST(DecodeErrors, BadLength) {
  EXPECT_EQ(decode_error(make_frame(0x001, {})), Errc::bad_length);      // no command byte
  EXPECT_EQ(decode_error(make_frame(0x001, {0x09})), Errc::bad_length);  // SET_CONTROL_MODE w/o mode
  EXPECT_EQ(decode_error(make_frame(0x001, {0x09, 0x01, 0x00})), Errc::bad_length);     // one byte too many
  EXPECT_EQ(decode_error(make_frame(0x001, {0x07, 0x00})), Errc::bad_length);           // GET with payload
  EXPECT_EQ(decode_error(make_frame(0x001, {0x1B, 0, 0, 0, 0, 0})), Errc::bad_length);  // POSITION_MOVE 6
  EXPECT_EQ(decode_error(make_frame(0x001, {0x1B, 0, 0, 0, 0, 0, 0, 0})),
            Errc::bad_length);                                                          // POSITION_MOVE 8
  EXPECT_EQ(decode_error(make_frame(0x001, {0x1C, 0, 0, 0})), Errc::bad_length);        // VELOCITY_MOVE 4
  EXPECT_EQ(decode_error(make_frame(0x001, {0x2E, 0})), Errc::bad_length);              // STOP 2
  EXPECT_EQ(decode_error(make_frame(0x001, {0x56, 0x64})), Errc::bad_length);           // SET_VEL_TIMEOUT 2
  EXPECT_EQ(decode_error(make_frame(0x010, {0x14, 0, 0, 0, 0, 0})), Errc::bad_length);  // encoder reply 6
  EXPECT_EQ(decode_error(make_frame(0x010, {0x07})), Errc::bad_length);                 // mode reply 1
  EXPECT_EQ(decode_error(make_frame(0x111, {0, 0, 0, 0, 0, 0, 0})), Errc::bad_length);  // POSITION 7
  EXPECT_EQ(decode_error(make_frame(0x113, {})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x3E1, {0, 0, 0, 0, 0, 0})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x601, {0, 0, 0, 0})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x6F2, {0, 0, 0, 0, 0})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x6F3, {0, 0, 0, 0, 0, 0})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x6F4, {0, 0, 0, 0, 0, 0, 0})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x701, {})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x701, {0xFF, 0x00})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x710, {0xFF, 4, 1, 2})), Errc::bad_length);
  EXPECT_EQ(decode_error(make_frame(0x710, {0x04, 0x00})), Errc::bad_length);
  Frame too_long = make_frame(0x111, {0, 0, 0, 0, 0, 0, 0, 0});
  too_long.len = 9;  // a corrupt driver value: never read data[8]
  EXPECT_EQ(decode_error(too_long), Errc::bad_length);
  too_long.len = 255;
  EXPECT_EQ(decode_error(too_long), Errc::bad_length);
}

TEST(DecodeErrors, BadAddress) {
  EXPECT_EQ(decode_error(make_frame(0x000, {0x07})), Errc::bad_address);  // axis frame to board 0
  EXPECT_EQ(decode_error(make_frame(0x009, {0x07})), Errc::bad_address);  // board 9 does not exist
  EXPECT_EQ(decode_error(make_frame(0x00E, {0x07})), Errc::bad_address);  // the tracker has no axes
  EXPECT_EQ(decode_error(make_frame(0x00F, {0x07})), Errc::bad_address);
  EXPECT_EQ(decode_error(make_frame(0x090, {0x07, 0x00})), Errc::bad_address);  // reply from board 9
  EXPECT_EQ(decode_error(make_frame(0x012, {0x07, 0x00})), Errc::bad_address);  // board 1 to board 2
  EXPECT_EQ(decode_error(make_frame(0x101, {0, 0, 0, 0, 0, 0, 0, 0})), Errc::bad_address);  // periodic, src 0
  EXPECT_EQ(decode_error(make_frame(0x191, {0, 0, 0, 0, 0, 0, 0, 0})), Errc::bad_address);  // periodic, src 9
  EXPECT_EQ(decode_error(make_frame(0x700, {0xFF})), Errc::bad_address);
  EXPECT_EQ(decode_error(make_frame(0x709, {0xFF})), Errc::bad_address);
  EXPECT_EQ(decode_error(make_frame(0x790, {0x04})), Errc::bad_address);
  EXPECT_EQ(decode_error(make_frame(0x713, {0x04})), Errc::bad_address);
}

TEST(DecodeErrors, UnknownCommand) {
  EXPECT_EQ(decode_error(make_frame(0x001, {0x00})), Errc::unknown_command);
  EXPECT_EQ(decode_error(make_frame(0x001, {0x7F})), Errc::unknown_command);
  EXPECT_EQ(decode_error(make_frame(0x001, {0x80 | 23, 0, 0})),
            Errc::unknown_command);  // SET_DESIRED_VELOCITY
  EXPECT_EQ(decode_error(make_frame(0x010, {0x1B, 0, 0, 0, 0, 0, 0})),
            Errc::unknown_command);  // a reply to a move
  EXPECT_EQ(decode_error(make_frame(0x010, {0x09, 0x01})), Errc::unknown_command);
  EXPECT_EQ(decode_error(make_frame(0x701, {0x00})),
            Errc::unknown_command);  // bootloader restart: not lancio's
  EXPECT_EQ(decode_error(make_frame(0x710, {0x05})), Errc::unknown_command);
}

TEST(DecodeErrors, UnknownMessage) {
  const std::uint32_t ids[] = {0x112, 0x114, 0x11F, 0x200, 0x3E2, 0x3D1,
                               0x400, 0x500, 0x600, 0x603, 0x6F1, 0x6F5};
  for (std::uint32_t id : ids) {
    EXPECT_EQ(decode_error(make_frame(id, {0, 0, 0, 0, 0, 0, 0, 0})), Errc::unknown_message)
        << std::hex << id;
  }
  EXPECT_EQ(decode_error(make_frame(0x800, {0x07})), Errc::unknown_message);  // not an 11-bit id
  EXPECT_EQ(decode_error(make_frame(0x1FFFFFFF, {0x07})), Errc::unknown_message);
}

TEST(DecodeErrors, OutOfRangeEnumBytes) {
  EXPECT_EQ(decode_error(make_frame(0x001, {0x09, 0x55})), Errc::out_of_range);  // no such mode
  EXPECT_EQ(decode_error(make_frame(0x001, {0x09, 0x06})), Errc::out_of_range);  // current: not lancio's
  EXPECT_EQ(decode_error(make_frame(0x001, {0x09, 0xA0})), Errc::out_of_range);  // hwFault is reported only
  EXPECT_EQ(decode_error(make_frame(0x001, {0x09, 0xB0})), Errc::out_of_range);  // notConfigured: report only
  EXPECT_EQ(decode_error(make_frame(0x113, {0, 0x02, 0, 0x44, 0, 0, 0, 0})), Errc::out_of_range);
  EXPECT_EQ(decode_error(make_frame(0x6F3, {0, 0, 0, 0, 0, 0, 3})), Errc::out_of_range);
  EXPECT_EQ(decode_error(make_frame(0x710, {0xFF, 5, 1, 2, 3})), Errc::out_of_range);  // unknown board type
  // Every iCub mode is fine where a board reports it: a real board may be found calibrating or unconfigured.
  EXPECT_TRUE(decode(make_frame(0x010, {0x07, 0xB0})).ok());
  EXPECT_TRUE(decode(make_frame(0x113, {0, 0x07, 0, 0x60, 0, 0, 0, 0})).ok());
  EXPECT_TRUE(decode(make_frame(0x113, {0, 0x50, 0, 0x01, 0, 0, 0, 0})).ok());
  // hwFault is fine where it is reported.
  EXPECT_TRUE(decode(make_frame(0x010, {0x07, 0xA0})).ok());
  EXPECT_TRUE(decode(make_frame(0x113, {0, 0xA0, 0, 0xA0, 0, 0, 0, 0})).ok());
}

// ---- random frames ---------------------------------------------------------------------------------------

// Any frame either fails cleanly or decodes to a message whose encoding is that very frame.
void check_frame(const Frame& f) {
  const auto d = decode(f);
  if (!d.ok()) {
    ASSERT_NE(d.error(), Errc::ok);
    return;
  }
  const Frame again = encode(d.value());
  ASSERT_EQ(again.id, f.id);
  ASSERT_EQ(again.len, f.len);
  for (std::size_t i = 0; i < f.len; ++i) ASSERT_EQ(again.data[i], f.data[i]) << std::hex << f.id;
}

TEST(RandomFrames, NeverCrashAndDecodedFramesAreCanonical) {
  std::mt19937 rng(1234);
  std::uniform_int_distribution<std::uint32_t> any_id(0, 0x7FF);
  std::uniform_int_distribution<int> byte(0, 255);
  std::uniform_int_distribution<int> len(0, 8);
  // Known ids and plausible first bytes so that many frames get past the first checks.
  const std::uint32_t hot_ids[] = {0x001, 0x004, 0x008, 0x010, 0x080, 0x111, 0x183, 0x127, 0x148,
                                   0x3E1, 0x601, 0x6F2, 0x6F3, 0x6F4, 0x701, 0x730, 0x000, 0x0F0};
  const std::uint8_t hot_cmd[] = {7, 9, 20, 27, 28, 44, 46, 64, 66, 68, 73, 86, 0xFF, 4};
  int decoded = 0;
  for (int i = 0; i < 200000; ++i) {
    Frame f;
    const bool hot = i % 2 == 0;
    f.id = hot ? hot_ids[rng() % std::size(hot_ids)] : any_id(rng);
    f.len = static_cast<std::uint8_t>(len(rng));
    for (auto& b : f.data) b = static_cast<std::uint8_t>(byte(rng));
    if (hot && rng() % 2) {
      f.data[0] = static_cast<std::uint8_t>(hot_cmd[rng() % std::size(hot_cmd)] | (rng() % 2 ? 0x80 : 0));
    }
    if (i % 1000 == 0) f.len = static_cast<std::uint8_t>(9 + rng() % 247);  // corrupt lengths
    if (i % 1001 == 0) f.id = 0x800 + rng() % 0x1000;                       // ids beyond 11 bits
    check_frame(f);
    if (decode(f).ok()) ++decoded;
  }
  EXPECT_GT(decoded, 5000) << "the generator should reach the decoders, not only the first checks";
}

TEST(RandomFrames, EveryShortFrameOfEveryKnownId) {
  // Exhaustive over ids and lengths with a few payloads: all 2048 ids x 9 lengths x 3 patterns.
  const std::uint8_t patterns[] = {0x00, 0xFF, 0x5A};
  for (std::uint32_t id = 0; id <= 0x7FF; ++id) {
    for (std::uint8_t len = 0; len <= 8; ++len) {
      for (std::uint8_t p : patterns) {
        Frame f;
        f.id = id;
        f.len = len;
        f.data.fill(p);
        check_frame(f);
      }
    }
  }
}

// ---- real-time safety -------------------------------------------------------------------------------------

TEST(RealTime, EncodeDecodeAndConversionsDoNotAllocate) {
  test::Gen gen(99);
  Message msgs[test::kAlternatives];
  for (std::size_t i = 0; i < test::kAlternatives; ++i) msgs[i] = gen.message(i);
  std::size_t ok = 0;
  double sink = 0;
  const ::lancio::test::AllocationGuard guard;
  for (const auto& m : msgs) {
    const Frame f = encode(m);
    const auto d = decode(f);
    ok += d.ok() ? 1 : 0;
    (void)decode(make_frame(0x001, {0x7F}));
  }
  sink += degrees_to_ticks(12.0) + ticks_to_degrees(5) + velocity_move_raw(1e3) + acceleration_move_raw(1e4) +
          torque_raw(2, 1.0) + torque_from_raw(2, 100) + palm_units(0.3) + palm_metres(3);
  EXPECT_EQ(guard.allocations(), 0u);
  EXPECT_EQ(ok, test::kAlternatives);
  EXPECT_NE(sink, 0.0);
}

}  // namespace
}  // namespace lancio::can
