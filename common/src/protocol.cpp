// The iCub-like CAN protocol: unit conversions and encode/decode of every lancio frame.
// Everything here is real-time safe: no allocation, no exceptions, no reads past frame.len.
#include "lancio/common/protocol.hpp"

#include <cmath>
#include <cstddef>
#include <limits>
#include <type_traits>

namespace lancio::can {
namespace {

// ---- numeric helpers -------------------------------------------------------------------------------------

// Rounds to nearest and saturates at T's bounds. Clamping happens in double before the cast, because
// casting an out-of-range (or NaN) double to an integer is undefined behaviour.
template <typename T>
T saturate(double v) {
  if (std::isnan(v)) return T{0};
  constexpr double lo = static_cast<double>(std::numeric_limits<T>::min());
  constexpr double hi = static_cast<double>(std::numeric_limits<T>::max());
  const double r = std::round(v);
  if (r <= lo) return std::numeric_limits<T>::min();
  if (r >= hi) return std::numeric_limits<T>::max();
  return static_cast<T>(r);
}

constexpr double kVelocityScale = static_cast<double>(1 << kVelocityShift);  // 2^shift

bool torque_joint_ok(int joint) {
  return joint >= 0 && joint < 8;
}

// ---- little-endian field access --------------------------------------------------------------------------

void put_u8(Frame& f, std::size_t at, std::uint8_t v) {
  f.data[at] = v;
}
void put_u16(Frame& f, std::size_t at, std::uint16_t v) {
  f.data[at] = static_cast<std::uint8_t>(v);
  f.data[at + 1] = static_cast<std::uint8_t>(v >> 8);
}
void put_u32(Frame& f, std::size_t at, std::uint32_t v) {
  for (std::size_t i = 0; i < 4; ++i) f.data[at + i] = static_cast<std::uint8_t>(v >> (8 * i));
}
// Signed values go on the wire as their two's-complement bit pattern (well defined since C++20).
void put_i16(Frame& f, std::size_t at, std::int16_t v) {
  put_u16(f, at, static_cast<std::uint16_t>(v));
}
void put_i32(Frame& f, std::size_t at, std::int32_t v) {
  put_u32(f, at, static_cast<std::uint32_t>(v));
}

std::uint16_t get_u16(const Frame& f, std::size_t at) {
  return static_cast<std::uint16_t>(f.data[at] | f.data[at + 1] << 8);
}
std::uint32_t get_u32(const Frame& f, std::size_t at) {
  std::uint32_t v = 0;
  for (std::size_t i = 0; i < 4; ++i) v |= static_cast<std::uint32_t>(f.data[at + i]) << (8 * i);
  return v;
}
std::int16_t get_i16(const Frame& f, std::size_t at) {
  return static_cast<std::int16_t>(get_u16(f, at));
}
std::int32_t get_i32(const Frame& f, std::size_t at) {
  return static_cast<std::int32_t>(get_u32(f, at));
}

// ---- enum validation (never pass an unnamed enum value on) -----------------------------------------------

bool valid_mode(std::uint8_t b) {
  switch (static_cast<ControlMode>(b)) {
    case ControlMode::idle:
    case ControlMode::position:
    case ControlMode::velocity:
    case ControlMode::torque:
    case ControlMode::force_idle:
    case ControlMode::current:
    case ControlMode::mixed:
    case ControlMode::direct:
    case ControlMode::open_loop:
    case ControlMode::calibration:
    case ControlMode::hw_fault:
    case ControlMode::not_configured:
      return true;
  }
  return false;
}
// The modes lancio commands; the others are only ever reported by a board.
bool settable_mode(std::uint8_t b) {
  switch (static_cast<ControlMode>(b)) {
    case ControlMode::idle:
    case ControlMode::position:
    case ControlMode::velocity:
    case ControlMode::torque:
    case ControlMode::force_idle:
      return true;
    default:
      return false;
  }
}

bool valid_board_type(std::uint8_t b) {
  switch (static_cast<BoardType>(b)) {
    case BoardType::dc4:
    case BoardType::bll:
    case BoardType::foc2:
      return true;
  }
  return false;
}

bool valid_ball_state(std::uint8_t b) {
  return b <= static_cast<std::uint8_t>(BallState::landed);
}

bool is_board(std::uint8_t a) {
  return a >= kFirstBoard && a <= kLastBoard;
}

// ---- encoding --------------------------------------------------------------------------------------------

constexpr std::uint8_t cmd_byte(std::uint8_t axis, Command cmd) {
  return static_cast<std::uint8_t>((axis & 1u) << 7 | (static_cast<std::uint8_t>(cmd) & 0x7Fu));
}

// A host -> board polling frame with data[0] set; the caller writes the payload.
Frame polling(const Axis& to, Command cmd, std::uint8_t len) {
  Frame f;
  f.id = make_id(MsgClass::polling_motor, kHostAddress, to.board);
  f.len = len;
  f.data[0] = cmd_byte(to.axis, cmd);
  return f;
}
// A board -> host polling reply.
Frame reply(const Axis& from, Command cmd, std::uint8_t len) {
  Frame f;
  f.id = make_id(MsgClass::polling_motor, from.board, kHostAddress);
  f.len = len;
  f.data[0] = cmd_byte(from.axis, cmd);
  return f;
}
Frame periodic(std::uint8_t board, PeriodicType t) {
  Frame f;
  f.id = make_id(MsgClass::periodic_motor, board, static_cast<std::uint8_t>(t));
  f.len = 8;
  return f;
}
Frame fixed(std::uint32_t id, std::uint8_t len) {
  Frame f;
  f.id = id;
  f.len = len;
  return f;
}
void put_xyz(Frame& f, std::int16_t x, std::int16_t y, std::int16_t z) {
  put_i16(f, 0, x);
  put_i16(f, 2, y);
  put_i16(f, 4, z);
}

struct Encoder {
  Frame operator()(const GetControlMode& m) const { return polling(m.to, Command::get_control_mode, 1); }
  Frame operator()(const SetControlMode& m) const {
    Frame f = polling(m.to, Command::set_control_mode, 2);
    put_u8(f, 1, static_cast<std::uint8_t>(m.mode));
    return f;
  }
  Frame operator()(const GetEncoderPosition& m) const {
    return polling(m.to, Command::get_encoder_position, 1);
  }
  Frame operator()(const PositionMove& m) const {
    Frame f = polling(m.to, Command::position_move, 7);
    put_i32(f, 1, m.position);
    put_i16(f, 5, m.velocity);
    return f;
  }
  Frame operator()(const VelocityMove& m) const {
    Frame f = polling(m.to, Command::velocity_move, 5);
    put_i16(f, 1, m.velocity);
    put_i16(f, 3, m.acceleration);
    return f;
  }
  Frame operator()(const SetDesiredTorque& m) const {
    Frame f = polling(m.to, Command::set_desired_torque, 5);
    put_i32(f, 1, m.torque);
    return f;
  }
  Frame operator()(const StopTrajectory& m) const { return polling(m.to, Command::stop_trajectory, 1); }
  Frame operator()(const SetMinPosition& m) const {
    Frame f = polling(m.to, Command::set_min_position, 5);
    put_i32(f, 1, m.position);
    return f;
  }
  Frame operator()(const SetMaxPosition& m) const {
    Frame f = polling(m.to, Command::set_max_position, 5);
    put_i32(f, 1, m.position);
    return f;
  }
  Frame operator()(const SetMaxVelocity& m) const {
    Frame f = polling(m.to, Command::set_max_velocity, 3);
    put_i16(f, 1, m.deg_per_s);
    return f;
  }
  Frame operator()(const SetBcastPolicy& m) const {
    Frame f = polling(m.to, Command::set_bcast_policy, 5);
    put_u32(f, 1, m.mask);
    return f;
  }
  Frame operator()(const SetVelTimeout& m) const {
    Frame f = polling(m.to, Command::set_vel_timeout, 3);
    put_i16(f, 1, m.ms);
    return f;
  }
  Frame operator()(const ControlModeReply& m) const {
    Frame f = reply(m.from, Command::get_control_mode, 2);
    put_u8(f, 1, static_cast<std::uint8_t>(m.mode));
    return f;
  }
  Frame operator()(const EncoderPositionReply& m) const {
    Frame f = reply(m.from, Command::get_encoder_position, 7);
    put_i32(f, 1, m.position);
    put_i16(f, 5, m.speed);
    return f;
  }
  Frame operator()(const PositionFrame& m) const {
    Frame f = periodic(m.board, PeriodicType::position);
    put_i32(f, 0, m.position[0]);
    put_i32(f, 4, m.position[1]);
    return f;
  }
  Frame operator()(const StatusFrame& m) const {
    Frame f = periodic(m.board, PeriodicType::status);
    put_u8(f, 0, m.axis[0].fault);
    put_u8(f, 1, static_cast<std::uint8_t>(m.axis[0].mode));
    put_u8(f, 2, m.axis[1].fault);
    put_u8(f, 3, static_cast<std::uint8_t>(m.axis[1].mode));
    put_u8(f, 4, m.can_status);
    put_u8(f, 5, m.overflow);
    put_u8(f, 6, m.tx_errors);
    put_u8(f, 7, m.rx_errors);
    return f;
  }
  Frame operator()(const VelocityFrame& m) const {
    Frame f = periodic(m.board, PeriodicType::velocity);
    put_i16(f, 0, m.velocity[0]);
    put_i16(f, 2, m.velocity[1]);
    put_i16(f, 4, m.acceleration[0]);
    put_i16(f, 6, m.acceleration[1]);
    return f;
  }
  Frame operator()(const TorqueFrame& m) const {
    Frame f = periodic(m.board, PeriodicType::torque);
    put_i32(f, 0, m.torque[0]);
    put_i32(f, 4, m.torque[1]);
    return f;
  }
  Frame operator()(const PalmFrame& m) const {
    Frame f = fixed(make_id(MsgClass::periodic_analog, kTrackerAddress, kPalmType), 8);
    put_xyz(f, m.x, m.y, m.z);
    put_u16(f, 6, m.seq);
    return f;
  }
  Frame operator()(const TickFrame& m) const {
    Frame f = fixed(kTickId, 8);
    put_u32(f, 0, m.tick);
    put_u32(f, 4, m.dt_us);
    return f;
  }
  Frame operator()(const TickDoneFrame& m) const {
    Frame f = fixed(kTickDoneId, 4);
    put_u32(f, 0, m.tick);
    return f;
  }
  Frame operator()(const SimResetFrame& m) const {
    Frame f = fixed(kSimResetId, 4);
    put_u32(f, 0, m.variant);
    return f;
  }
  Frame operator()(const BallFrame& m) const {
    Frame f = fixed(kBallId, 7);
    put_xyz(f, m.x, m.y, m.z);
    put_u8(f, 6, static_cast<std::uint8_t>(m.state));
    return f;
  }
  Frame operator()(const TruthFrame& m) const {
    Frame f = fixed(kTruthId, 6);
    put_xyz(f, m.x, m.y, m.z);
    return f;
  }
  Frame operator()(const BoardInfoRequest& m) const {
    Frame f = fixed(make_id(MsgClass::bootloader, kHostAddress, m.board), 1);
    put_u8(f, 0, kBootBoardInfo);
    return f;
  }
  Frame operator()(const PingRequest& m) const {
    Frame f = fixed(make_id(MsgClass::bootloader, kHostAddress, m.board), 1);
    put_u8(f, 0, kBootPing);
    return f;
  }
  Frame operator()(const BoardInfoReply& m) const {
    Frame f = fixed(make_id(MsgClass::bootloader, m.board, kHostAddress), 5);
    put_u8(f, 0, kBootBoardInfo);
    put_u8(f, 1, static_cast<std::uint8_t>(m.type));
    put_u8(f, 2, m.fw_major);
    put_u8(f, 3, m.fw_minor);
    put_u8(f, 4, m.build);
    return f;
  }
  Frame operator()(const PingReply& m) const {
    Frame f = fixed(make_id(MsgClass::bootloader, m.board, kHostAddress), 1);
    put_u8(f, 0, kBootPing);
    return f;
  }
};

// ---- decoding --------------------------------------------------------------------------------------------
// Order of checks: class/type known -> addresses -> data[0] present -> command known -> exact DLC -> values.

Result<Message> decode_polling_command(const Frame& f, Axis to, Command cmd) {
  auto need = [&](std::uint8_t len) { return f.len == len; };
  switch (cmd) {
    case Command::get_control_mode:
      if (!need(1)) return Errc::bad_length;
      return Message{GetControlMode{to}};
    case Command::set_control_mode:
      if (!need(2)) return Errc::bad_length;
      if (!settable_mode(f.data[1])) return Errc::out_of_range;
      return Message{SetControlMode{to, static_cast<ControlMode>(f.data[1])}};
    case Command::get_encoder_position:
      if (!need(1)) return Errc::bad_length;
      return Message{GetEncoderPosition{to}};
    case Command::position_move:
      if (!need(7)) return Errc::bad_length;
      return Message{PositionMove{to, get_i32(f, 1), get_i16(f, 5)}};
    case Command::velocity_move:
      if (!need(5)) return Errc::bad_length;
      return Message{VelocityMove{to, get_i16(f, 1), get_i16(f, 3)}};
    case Command::set_desired_torque:
      if (!need(5)) return Errc::bad_length;
      return Message{SetDesiredTorque{to, get_i32(f, 1)}};
    case Command::stop_trajectory:
      if (!need(1)) return Errc::bad_length;
      return Message{StopTrajectory{to}};
    case Command::set_min_position:
      if (!need(5)) return Errc::bad_length;
      return Message{SetMinPosition{to, get_i32(f, 1)}};
    case Command::set_max_position:
      if (!need(5)) return Errc::bad_length;
      return Message{SetMaxPosition{to, get_i32(f, 1)}};
    case Command::set_max_velocity:
      if (!need(3)) return Errc::bad_length;
      return Message{SetMaxVelocity{to, get_i16(f, 1)}};
    case Command::set_bcast_policy:
      if (!need(5)) return Errc::bad_length;
      return Message{SetBcastPolicy{to, get_u32(f, 1)}};
    case Command::set_vel_timeout:
      if (!need(3)) return Errc::bad_length;
      return Message{SetVelTimeout{to, get_i16(f, 1)}};
  }
  return Errc::unknown_command;
}

Result<Message> decode_polling_reply(const Frame& f, Axis from, Command cmd) {
  switch (cmd) {
    case Command::get_control_mode:
      if (f.len != 2) return Errc::bad_length;
      if (!valid_mode(f.data[1])) return Errc::out_of_range;
      return Message{ControlModeReply{from, static_cast<ControlMode>(f.data[1])}};
    case Command::get_encoder_position:
      if (f.len != 7) return Errc::bad_length;
      return Message{EncoderPositionReply{from, get_i32(f, 1), get_i16(f, 5)}};
    default:
      return Errc::unknown_command;  // boards answer only the two GET commands
  }
}

// Is the low 7 bits of data[0] a command lancio knows?
bool known_command(std::uint8_t c) {
  switch (static_cast<Command>(c)) {
    case Command::get_control_mode:
    case Command::set_control_mode:
    case Command::get_encoder_position:
    case Command::position_move:
    case Command::velocity_move:
    case Command::set_desired_torque:
    case Command::stop_trajectory:
    case Command::set_min_position:
    case Command::set_max_position:
    case Command::set_max_velocity:
    case Command::set_bcast_policy:
    case Command::set_vel_timeout:
      return true;
  }
  return false;
}

Result<Message> decode_polling(const Frame& f) {
  const std::uint8_t src = id_src(f.id);
  const std::uint8_t dst = id_low(f.id);
  const bool from_host = src == kHostAddress;  // direction by the src nibble
  const std::uint8_t board = from_host ? dst : src;
  if (!is_board(board) || (!from_host && dst != kHostAddress)) return Errc::bad_address;
  if (f.len < 1) return Errc::bad_length;
  const Axis axis{board, static_cast<std::uint8_t>(f.data[0] >> 7)};
  const std::uint8_t c = f.data[0] & 0x7Fu;
  if (!known_command(c)) return Errc::unknown_command;
  return from_host ? decode_polling_command(f, axis, static_cast<Command>(c))
                   : decode_polling_reply(f, axis, static_cast<Command>(c));
}

Result<Message> decode_periodic_motor(const Frame& f) {
  const std::uint8_t board = id_src(f.id);
  const std::uint8_t type = id_low(f.id);
  switch (static_cast<PeriodicType>(type)) {
    case PeriodicType::position:
    case PeriodicType::status:
    case PeriodicType::velocity:
    case PeriodicType::torque:
      break;
    default:
      return Errc::unknown_message;
  }
  if (!is_board(board)) return Errc::bad_address;
  if (f.len != 8) return Errc::bad_length;
  switch (static_cast<PeriodicType>(type)) {
    case PeriodicType::position: {
      PositionFrame m;
      m.board = board;
      m.position[0] = get_i32(f, 0);
      m.position[1] = get_i32(f, 4);
      return Message{m};
    }
    case PeriodicType::status: {
      if (!valid_mode(f.data[1]) || !valid_mode(f.data[3])) return Errc::out_of_range;
      StatusFrame m;
      m.board = board;
      m.axis[0] = {f.data[0], static_cast<ControlMode>(f.data[1])};
      m.axis[1] = {f.data[2], static_cast<ControlMode>(f.data[3])};
      m.can_status = f.data[4];
      m.overflow = f.data[5];
      m.tx_errors = f.data[6];
      m.rx_errors = f.data[7];
      return Message{m};
    }
    case PeriodicType::velocity: {
      VelocityFrame m;
      m.board = board;
      m.velocity[0] = get_i16(f, 0);
      m.velocity[1] = get_i16(f, 2);
      m.acceleration[0] = get_i16(f, 4);
      m.acceleration[1] = get_i16(f, 6);
      return Message{m};
    }
    case PeriodicType::torque: {
      TorqueFrame m;
      m.board = board;
      m.torque[0] = get_i32(f, 0);
      m.torque[1] = get_i32(f, 4);
      return Message{m};
    }
  }
  return Errc::unknown_message;  // unreachable: the first switch filtered the type
}

Result<Message> decode_hil(const Frame& f) {
  switch (f.id) {
    case kTickId:
      if (f.len != 8) return Errc::bad_length;
      return Message{TickFrame{get_u32(f, 0), get_u32(f, 4)}};
    case kTickDoneId:
      if (f.len != 4) return Errc::bad_length;
      return Message{TickDoneFrame{get_u32(f, 0)}};
    case kSimResetId:
      if (f.len != 4) return Errc::bad_length;
      return Message{SimResetFrame{get_u32(f, 0)}};
    case kBallId:
      if (f.len != 7) return Errc::bad_length;
      if (!valid_ball_state(f.data[6])) return Errc::out_of_range;
      return Message{
          BallFrame{get_i16(f, 0), get_i16(f, 2), get_i16(f, 4), static_cast<BallState>(f.data[6])}};
    case kTruthId:
      if (f.len != 6) return Errc::bad_length;
      return Message{TruthFrame{get_i16(f, 0), get_i16(f, 2), get_i16(f, 4)}};
    default:
      return Errc::unknown_message;
  }
}

Result<Message> decode_bootloader(const Frame& f) {
  const std::uint8_t src = id_src(f.id);
  const std::uint8_t dst = id_low(f.id);
  const bool from_host = src == kHostAddress;
  const std::uint8_t board = from_host ? dst : src;
  if (!is_board(board) || (!from_host && dst != kHostAddress)) return Errc::bad_address;
  if (f.len < 1) return Errc::bad_length;
  const std::uint8_t c = f.data[0];
  if (c == kBootBoardInfo) {
    if (from_host) {
      if (f.len != 1) return Errc::bad_length;
      return Message{BoardInfoRequest{board}};
    }
    if (f.len != 5) return Errc::bad_length;
    if (!valid_board_type(f.data[1])) return Errc::out_of_range;
    return Message{BoardInfoReply{board, static_cast<BoardType>(f.data[1]), f.data[2], f.data[3], f.data[4]}};
  }
  if (c == kBootPing) {
    if (f.len != 1) return Errc::bad_length;
    return from_host ? Message{PingRequest{board}} : Message{PingReply{board}};
  }
  return Errc::unknown_command;
}

}  // namespace

// ---- units -----------------------------------------------------------------------------------------------

std::int32_t degrees_to_ticks(double deg) {
  return saturate<std::int32_t>(deg * kTicksPerDegree);
}
double ticks_to_degrees(std::int32_t ticks) {
  return ticks / kTicksPerDegree;
}

std::int16_t velocity_move_raw(double ticks_per_s) {
  return saturate<std::int16_t>(kVelocityScale * ticks_per_s / 1000.0);
}
double velocity_move_from_raw(std::int16_t raw) {
  return raw * 1000.0 / kVelocityScale;
}

std::int16_t acceleration_move_raw(double ticks_per_s2) {
  // The board takes a magnitude and treats 0 as "never get there": at least 1.
  const std::int16_t raw = saturate<std::int16_t>(kVelocityScale * ticks_per_s2 / 1e6);
  return raw < 1 ? std::int16_t{1} : raw;
}
double acceleration_move_from_raw(std::int16_t raw) {
  return raw * 1e6 / kVelocityScale;
}

std::int32_t torque_raw(int joint, double newton_metres) {
  if (!torque_joint_ok(joint)) return 0;
  return saturate<std::int32_t>(newton_metres * 32768.0 / kTorqueMaxNm[joint]);
}
double torque_from_raw(int joint, std::int32_t raw) {
  if (!torque_joint_ok(joint)) return 0.0;
  return raw * kTorqueMaxNm[joint] / 32768.0;
}

std::int16_t palm_units(double metres) {
  return saturate<std::int16_t>(metres * kPalmUnitsPerMetre);
}
double palm_metres(std::int16_t units) {
  return units / kPalmUnitsPerMetre;
}

std::int16_t position_move_speed_raw(double deg_per_s) {
  return saturate<std::int16_t>(deg_per_s * 10.0);
}
double position_move_speed_from_raw(std::int16_t raw) {
  return raw / 10.0;
}

std::int16_t velocity_feedback_raw(double ticks_per_s) {
  return saturate<std::int16_t>(ticks_per_s / kVelocityFeedbackScale);
}
double velocity_feedback_from_raw(std::int16_t raw) {
  return raw * kVelocityFeedbackScale;
}

// ---- frames ----------------------------------------------------------------------------------------------

Frame encode(const Message& msg) {
  return std::visit(Encoder{}, msg);
}

Result<Message> decode(const Frame& f) {
  if (f.len > 8) return Errc::bad_length;
  if (f.id > 0x7FFu) return Errc::unknown_message;  // not an 11-bit id
  switch (id_class(f.id)) {
    case MsgClass::polling_motor:
      return decode_polling(f);
    case MsgClass::periodic_motor:
      return decode_periodic_motor(f);
    case MsgClass::periodic_analog:
      if (f.id != make_id(MsgClass::periodic_analog, kTrackerAddress, kPalmType))
        return Errc::unknown_message;
      if (f.len != 8) return Errc::bad_length;
      return Message{PalmFrame{get_i16(f, 0), get_i16(f, 2), get_i16(f, 4), get_u16(f, 6)}};
    case MsgClass::hil:
      return decode_hil(f);
    case MsgClass::bootloader:
      return decode_bootloader(f);
    default:
      return Errc::unknown_message;
  }
}

}  // namespace lancio::can
