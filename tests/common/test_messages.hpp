#pragma once
// Shared by the common tests: one sample of every Message alternative, and random valid messages.
#include <array>
#include <cstdint>
#include <random>
#include <vector>

#include "lancio/common/protocol.hpp"

namespace lancio::can::test {

inline constexpr std::array kModes = {ControlMode::idle,   ControlMode::position,   ControlMode::velocity,
                                      ControlMode::torque, ControlMode::force_idle, ControlMode::hw_fault};
inline constexpr std::array kSettableModes = {ControlMode::idle, ControlMode::position, ControlMode::velocity,
                                              ControlMode::torque, ControlMode::force_idle};
inline constexpr std::array kBoardTypes = {BoardType::dc4, BoardType::bll, BoardType::foc2};
inline constexpr std::array kBallStates = {BallState::held, BallState::flying, BallState::landed};

// Draws random but valid field values (the full wire range for integers, with the extremes often).
class Gen {
 public:
  explicit Gen(std::uint32_t seed) : rng_(seed) {}

  template <typename T>
  T integer() {
    // One draw in eight is an extreme: sign extension and saturation bugs live there.
    switch (std::uniform_int_distribution<int>(0, 15)(rng_)) {
      case 0:
        return std::numeric_limits<T>::min();
      case 1:
        return std::numeric_limits<T>::max();
      default: {
        using Wide = std::conditional_t<std::is_signed_v<T>, std::int64_t, std::uint64_t>;
        return static_cast<T>(std::uniform_int_distribution<Wide>(std::numeric_limits<T>::min(),
                                                                  std::numeric_limits<T>::max())(rng_));
      }
    }
  }
  int pick(int n) { return std::uniform_int_distribution<int>(0, n - 1)(rng_); }
  template <typename A>
  auto pick_of(const A& a) {
    return a[static_cast<std::size_t>(pick(static_cast<int>(a.size())))];
  }
  std::uint8_t board() { return static_cast<std::uint8_t>(1 + pick(8)); }
  Axis axis() { return {board(), static_cast<std::uint8_t>(pick(2))}; }

  // A random valid message of alternative `index` of Message.
  Message message(std::size_t index) {
    switch (index) {
      case 0:
        return GetControlMode{axis()};
      case 1:
        return SetControlMode{axis(), pick_of(kSettableModes)};
      case 2:
        return GetEncoderPosition{axis()};
      case 3:
        return PositionMove{axis(), integer<std::int32_t>(), integer<std::int16_t>()};
      case 4:
        return VelocityMove{axis(), integer<std::int16_t>(), integer<std::int16_t>()};
      case 5:
        return SetDesiredTorque{axis(), integer<std::int32_t>()};
      case 6:
        return StopTrajectory{axis()};
      case 7:
        return SetMinPosition{axis(), integer<std::int32_t>()};
      case 8:
        return SetMaxPosition{axis(), integer<std::int32_t>()};
      case 9:
        return SetMaxVelocity{axis(), integer<std::int16_t>()};
      case 10:
        return SetBcastPolicy{axis(), integer<std::uint32_t>()};
      case 11:
        return SetVelTimeout{axis(), integer<std::int16_t>()};
      case 12:
        return ControlModeReply{axis(), pick_of(kModes)};
      case 13:
        return EncoderPositionReply{axis(), integer<std::int32_t>(), integer<std::int16_t>()};
      case 14:
        return PositionFrame{board(), {integer<std::int32_t>(), integer<std::int32_t>()}};
      case 15: {
        StatusFrame s;
        s.board = board();
        for (auto& a : s.axis) a = {integer<std::uint8_t>(), pick_of(kModes)};
        s.can_status = integer<std::uint8_t>();
        s.overflow = integer<std::uint8_t>();
        s.tx_errors = integer<std::uint8_t>();
        s.rx_errors = integer<std::uint8_t>();
        return s;
      }
      case 16:
        return VelocityFrame{board(),
                             {integer<std::int16_t>(), integer<std::int16_t>()},
                             {integer<std::int16_t>(), integer<std::int16_t>()}};
      case 17:
        return TorqueFrame{board(), {integer<std::int32_t>(), integer<std::int32_t>()}};
      case 18:
        return PalmFrame{integer<std::int16_t>(), integer<std::int16_t>(), integer<std::int16_t>(),
                         integer<std::uint16_t>()};
      case 19:
        return TickFrame{integer<std::uint32_t>(), integer<std::uint32_t>()};
      case 20:
        return TickDoneFrame{integer<std::uint32_t>()};
      case 21:
        return BallFrame{integer<std::int16_t>(), integer<std::int16_t>(), integer<std::int16_t>(),
                         pick_of(kBallStates)};
      case 22:
        return TruthFrame{integer<std::int16_t>(), integer<std::int16_t>(), integer<std::int16_t>()};
      case 23:
        return BoardInfoRequest{board()};
      case 24:
        return PingRequest{board()};
      case 25:
        return BoardInfoReply{board(), pick_of(kBoardTypes), integer<std::uint8_t>(), integer<std::uint8_t>(),
                              integer<std::uint8_t>()};
      case 26:
        return PingReply{board()};
      case 27:
        return SimResetFrame{integer<std::uint32_t>()};
      default:
        return GetControlMode{};
    }
  }

 private:
  std::mt19937 rng_;
};

inline constexpr std::size_t kAlternatives = std::variant_size_v<Message>;
static_assert(kAlternatives == 28, "a new Message alternative needs a case in Gen::message");

}  // namespace lancio::can::test
