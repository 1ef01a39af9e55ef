#pragma once
// The iCub-like CAN protocol of lancio (docs/design.md "CAN protocol"; facts in reference/icub-facts.md).
// This header is the one place that knows ids, classes, addresses, command numbers, wire layouts and units.
// Everything here is real-time safe: constexpr or plain functions on fixed-size values, no allocation.
#include <cstdint>
#include <optional>
#include <variant>

#include "lancio/common/error.hpp"
#include "lancio/common/frame.hpp"
#include "lancio/common/robot.hpp"

namespace lancio::can {

// ---- ids -------------------------------------------------------------------------------------------------
// id = class[10:8] | src[7:4] | dst[3:0]; periodic classes put the message type in the low nibble.
enum class MsgClass : std::uint8_t {
  polling_motor = 0,
  periodic_motor = 1,
  polling_analog = 2,
  periodic_analog = 3,
  hil = 6,  // lancio's HIL-only class (TICK, TICK_DONE, BALL, TRUTH); never on a robot
  bootloader = 7,
};

constexpr std::uint32_t make_id(MsgClass cls, std::uint8_t src, std::uint8_t low_nibble) {
  return (static_cast<std::uint32_t>(cls) & 0x7u) << 8 | (src & 0xFu) << 4 | (low_nibble & 0xFu);
}
constexpr MsgClass id_class(std::uint32_t id) {
  return static_cast<MsgClass>((id >> 8) & 0x7u);
}
constexpr std::uint8_t id_src(std::uint32_t id) {
  return static_cast<std::uint8_t>((id >> 4) & 0xFu);
}
constexpr std::uint8_t id_low(std::uint32_t id) {
  return static_cast<std::uint8_t>(id & 0xFu);
}

// ---- addresses and joints
// ----------------------------------------------------------------------------------
inline constexpr std::uint8_t kHostAddress = 0;      // lancio-rt, the only bus master
inline constexpr std::uint8_t kTrackerAddress = 14;  // palm tracker (class 3)
inline constexpr std::uint8_t kSimAddress = 15;      // the HIL simulator (class 6)
inline constexpr int kAllJoints = 16;  // 0..6 arm (robot::kArmJoints), 7 hand_finger, 8..15 hand
static_assert(kAllJoints == robot::kHandFirstJoint + robot::kHandJoints);
inline constexpr std::uint8_t kFirstBoard = 1;
inline constexpr std::uint8_t kLastBoard = 8;
inline constexpr int kBoards = 8;

constexpr std::uint8_t board_of_joint(int joint) {
  return static_cast<std::uint8_t>(1 + joint / 2);
}
constexpr std::uint8_t axis_of_joint(int joint) {
  return static_cast<std::uint8_t>(joint % 2);
}
constexpr int joint_of(std::uint8_t board, std::uint8_t axis) {
  return (board - 1) * 2 + (axis & 1);
}

enum class BoardType : std::uint8_t { dc4 = 3, bll = 4, foc2 = 8 };  // bootloader board-info types
// Addresses 1-2 are BLL, 3-8 are 4DC (docs/design.md "CAN protocol").
constexpr BoardType expected_board_type(std::uint8_t board) {
  return board <= 2 ? BoardType::bll : BoardType::dc4;
}

// ---- class 0: polling motor control
// ------------------------------------------------------------------------
enum class Command : std::uint8_t {
  get_control_mode = 7,
  set_control_mode = 9,
  get_encoder_position = 20,
  position_move = 27,
  velocity_move = 28,
  set_desired_torque = 44,
  stop_trajectory = 46,
  set_min_position = 64,
  set_max_position = 66,
  set_max_velocity = 68,
  set_bcast_policy = 73,
  set_vel_timeout = 86,
};

enum class ControlMode : std::uint8_t {
  idle = 0x00,
  position = 0x01,
  velocity = 0x02,
  torque = 0x03,
  force_idle = 0x09,
  // Reported only: a real board may be found in these (lancio never sets them; the sim never enters them).
  current = 0x06,
  mixed = 0x07,
  direct = 0x08,
  open_loop = 0x50,
  calibration = 0x60,
  hw_fault = 0xA0,
  not_configured = 0xB0,
};

// ---- class 1: periodic motor control (board -> all)
// --------------------------------------------------------
enum class PeriodicType : std::uint8_t { position = 1, status = 3, velocity = 7, torque = 8 };
constexpr std::uint32_t bcast_bit(PeriodicType t) {
  return 1u << (static_cast<std::uint8_t>(t) - 1);
}

// ---- class 3: tracker -------------------------------------------------------------------------------------
inline constexpr std::uint8_t kPalmType = 1;

// ---- class 6: HIL
// --------------------------------------------------------------------------------------------
inline constexpr std::uint32_t kTickId = 0x601;      // host -> sim
inline constexpr std::uint32_t kSimResetId = 0x602;  // host -> sim: put the simulated arm back to its start
inline constexpr std::uint32_t kTickDoneId = 0x6F2;  // sim -> host
inline constexpr std::uint32_t kBallId = 0x6F3;
inline constexpr std::uint32_t kTruthId = 0x6F4;

// ---- class 7: bootloader
// -----------------------------------------------------------------------------------
inline constexpr std::uint8_t kBootBoardInfo = 0xFF;
inline constexpr std::uint8_t kBootPing = 4;

// ---- units
// ---------------------------------------------------------------------------------------------------
inline constexpr double kTicksPerDegree = 65536.0 / 360.0;       // 1 tick = 1 iCubDegree = 360/65536 deg
inline constexpr int kVelocityShift = 8;                         // VELOCITY_MOVE shift of the arm template
inline constexpr double kVelocityFeedbackScale = 1000.0 / 32.0;  // VELOCITY frame: ticks/s per raw unit
inline constexpr double kPalmUnitsPerMetre = 10000.0;            // 0.1 mm
inline constexpr double kTorqueMaxNm[8] = {8, 8, 8, 8, 2, 2, 2, 2};  // joints 0-3: 8 Nm, 4-7: 2 Nm
static_assert(
    [] {
      for (int j = 0; j < robot::kArmJoints; ++j)
        if (kTorqueMaxNm[j] != robot::kTorqueMaxNm[j]) return false;
      return true;
    }(),
    "the SET_DESIRED_TORQUE scale is the arm's TorqueMax (lancio/common/robot.hpp)");

// Conversions round to nearest (half away from zero) and saturate at the wire type's bounds (a command never
// wraps around); NaN gives 0 (acceleration: 1). All real-time safe: no allocation, no exceptions.
std::int32_t degrees_to_ticks(double deg);
double ticks_to_degrees(std::int32_t ticks);
std::int16_t velocity_move_raw(double ticks_per_s);  // 2^shift * ticks/s / 1000
double velocity_move_from_raw(std::int16_t raw);
std::int16_t acceleration_move_raw(
    double ticks_per_s2);  // 2^shift * ticks/s^2 / 1e6, at least 1 (a magnitude)
double acceleration_move_from_raw(std::int16_t raw);
std::int32_t torque_raw(int joint,
                        double newton_metres);        // Nm * 32768 / TorqueMax(joint); joint 0..7, else 0
double torque_from_raw(int joint, std::int32_t raw);  // joint 0..7, else 0
std::int16_t palm_units(double metres);
double palm_metres(std::int16_t units);
// POSITION_MOVE average speed field, 0.1 deg/s units.
std::int16_t position_move_speed_raw(double deg_per_s);
double position_move_speed_from_raw(std::int16_t raw);
// VELOCITY periodic frame: raw = ticks/s * 32 / 1000 (the sim encodes, the firmware decodes).
std::int16_t velocity_feedback_raw(double ticks_per_s);
double velocity_feedback_from_raw(std::int16_t raw);  // ticks/s

// ---- messages -------------------------------------------------------------------------------------------
// Host -> board polling commands. `board` is the destination address 1..8, `axis` 0 or 1.
struct Axis {
  std::uint8_t board = 1;
  std::uint8_t axis = 0;
  bool operator==(const Axis&) const = default;
};
struct GetControlMode {
  Axis to;
  bool operator==(const GetControlMode&) const = default;
};
struct SetControlMode {
  Axis to;
  ControlMode mode = ControlMode::idle;
  bool operator==(const SetControlMode&) const = default;
};
struct GetEncoderPosition {
  Axis to;
  bool operator==(const GetEncoderPosition&) const = default;
};
struct PositionMove {
  Axis to;
  std::int32_t position = 0;
  std::int16_t velocity = 0;
  bool operator==(const PositionMove&) const = default;
};  // ticks, 0.1 deg/s
struct VelocityMove {
  Axis to;
  std::int16_t velocity = 0;
  std::int16_t acceleration = 1;
  bool operator==(const VelocityMove&) const = default;
};  // raw (shift 8)
struct SetDesiredTorque {
  Axis to;
  std::int32_t torque = 0;
  bool operator==(const SetDesiredTorque&) const = default;
};  // raw
struct StopTrajectory {
  Axis to;
  bool operator==(const StopTrajectory&) const = default;
};
struct SetMinPosition {
  Axis to;
  std::int32_t position = 0;
  bool operator==(const SetMinPosition&) const = default;
};
struct SetMaxPosition {
  Axis to;
  std::int32_t position = 0;
  bool operator==(const SetMaxPosition&) const = default;
};
struct SetMaxVelocity {
  Axis to;
  std::int16_t deg_per_s = 0;
  bool operator==(const SetMaxVelocity&) const = default;
};
struct SetBcastPolicy {
  Axis to;
  std::uint32_t mask = 0;
  bool operator==(const SetBcastPolicy&) const = default;
};
struct SetVelTimeout {
  Axis to;
  std::int16_t ms = 100;
  bool operator==(const SetVelTimeout&) const = default;
};

// Board -> host polling replies (id 0x0s0).
struct ControlModeReply {
  Axis from;
  ControlMode mode = ControlMode::idle;
  bool operator==(const ControlModeReply&) const = default;
};
struct EncoderPositionReply {
  Axis from;
  std::int32_t position = 0;
  std::int16_t speed = 0;
  bool operator==(const EncoderPositionReply&) const = default;
};

// Periodic board frames (id 0x1s t), two axes each.
struct PositionFrame {
  std::uint8_t board = 1;
  std::int32_t position[2] = {0, 0};
  bool operator==(const PositionFrame&) const = default;
};
struct AxisStatus {
  std::uint8_t fault = 0;
  ControlMode mode = ControlMode::idle;
  bool operator==(const AxisStatus&) const = default;
};
struct StatusFrame {
  std::uint8_t board = 1;
  AxisStatus axis[2];
  std::uint8_t can_status = 0, overflow = 0, tx_errors = 0, rx_errors = 0;
  bool operator==(const StatusFrame&) const = default;
};
struct VelocityFrame {
  std::uint8_t board = 1;
  std::int16_t velocity[2] = {0, 0};
  std::int16_t acceleration[2] = {0, 0};
  bool operator==(const VelocityFrame&) const = default;
};
struct TorqueFrame {
  std::uint8_t board = 1;
  std::int32_t torque[2] = {0, 0};
  bool operator==(const TorqueFrame&) const = default;
};

// Tracker and HIL frames. Positions in 0.1 mm units, world frame (Y up).
struct PalmFrame {
  std::int16_t x = 0, y = 0, z = 0;
  std::uint16_t seq = 0;
  bool operator==(const PalmFrame&) const = default;
};
struct TickFrame {
  std::uint32_t tick = 0;
  std::uint32_t dt_us = 10000;
  bool operator==(const TickFrame&) const = default;
};
struct TickDoneFrame {
  std::uint32_t tick = 0;
  bool operator==(const TickDoneFrame&) const = default;
};
// HIL only (lancio-rt with bus.sim_reset, lockstep): the simulator puts the arm, the boards' motion and the
// hand and ball back as they were at its time 0, and reseeds its noise from its seed and `variant` (lancio-rt
// sends the fingerprint of the plan about to start, folded to 32 bits), so what follows depends on the
// commands only.
struct SimResetFrame {
  std::uint32_t variant = 0;
  bool operator==(const SimResetFrame&) const = default;
};
enum class BallState : std::uint8_t { held = 0, flying = 1, landed = 2 };
struct BallFrame {
  std::int16_t x = 0, y = 0, z = 0;
  BallState state = BallState::held;
  bool operator==(const BallFrame&) const = default;
};
struct TruthFrame {
  std::int16_t x = 0, y = 0, z = 0;
  bool operator==(const TruthFrame&) const = default;
};

// Bootloader (host -> 0x70d, board -> 0x7d0).
struct BoardInfoRequest {
  std::uint8_t board = 1;
  bool operator==(const BoardInfoRequest&) const = default;
};
struct PingRequest {
  std::uint8_t board = 1;
  bool operator==(const PingRequest&) const = default;
};
struct BoardInfoReply {
  std::uint8_t board = 1;
  BoardType type = BoardType::dc4;
  std::uint8_t fw_major = 0, fw_minor = 0, build = 0;
  bool operator==(const BoardInfoReply&) const = default;
};
struct PingReply {
  std::uint8_t board = 1;
  bool operator==(const PingReply&) const = default;
};

using Message =
    std::variant<GetControlMode, SetControlMode, GetEncoderPosition, PositionMove, VelocityMove,
                 SetDesiredTorque, StopTrajectory, SetMinPosition, SetMaxPosition, SetMaxVelocity,
                 SetBcastPolicy, SetVelTimeout, ControlModeReply, EncoderPositionReply, PositionFrame,
                 StatusFrame, VelocityFrame, TorqueFrame, PalmFrame, TickFrame, TickDoneFrame, BallFrame,
                 TruthFrame, BoardInfoRequest, PingRequest, BoardInfoReply, PingReply, SimResetFrame>;

// Encodes any message into its frame. Host commands are sent from kHostAddress; replies and periodic
// frames from the board address they carry. Never fails and does not validate: board and axis are masked to
// their wire widths (4 bits, 1 bit), so pass addresses 1..8 and axes 0..1 (decode() rejects boards 0, 9..15).
// Bytes from len to 8 are zero. Real-time safe.
Frame encode(const Message& msg);

// Decodes a frame into the message it carries. Errors: bad_length (DLC does not match), bad_address
// (board outside 1..8 where a board is required, a polling/bootloader frame neither from nor to the host),
// unknown_command, unknown_message, out_of_range (a mode, board-type or ball-state byte lancio does not know,
// or SET_CONTROL_MODE to the report-only hwFault). Total on every input: reads only data[0..len). Real-time
// safe. For every frame that decodes, encode(decoded) reproduces its id, len and first len bytes.
Result<Message> decode(const Frame& frame);

}  // namespace lancio::can
