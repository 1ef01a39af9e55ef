#pragma once
// A fake bus with a fake robot behind it, for the rt_core tests: boards 1..8 answer discovery and polling
// commands, move their joints (POSITION_MOVE at its speed, VELOCITY_MOVE, torque ignored), and on step() send
// POSITION / STATUS frames and the tracker's PALM. Fixed-size storage only: no allocation after construction.
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <span>
#include <variant>

#include "lancio/common/bus.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/rt/clocks.hpp"

namespace lancio::test {

// The clocks the tests give the controller (it reads none itself): the steady clock for discovery's
// deadlines; no CAN log stamps.
inline std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
inline constexpr rt::Clocks kTestClocks{&steady_ns, nullptr};

class FakeRobot final : public can::Bus {
 public:
  static constexpr std::size_t kQueue = 4096;
  static constexpr std::size_t kSentLog = 512;

  FakeRobot() {
    const double setup[7] = {-30, 30, 20, 50, 0, 0, 0};
    for (int j = 0; j < robot::kArmJoints; ++j) q_[j] = setup[j];
    for (int j = 7; j < 16; ++j) q_[j] = 50;
    modes_.fill(can::ControlMode::position);
    target_ = q_;
    palm_ = robot::kSetupPalm;
    start_q_ = q_;
  }

  // ---- Bus ----
  Result<std::size_t> send(std::span<const can::Frame> frames) override {
    if (send_error_ != Errc::ok) return send_error_;
    for (const auto& f : frames) {
      if (sent_count_ < kSentLog) sent_[sent_count_] = f;
      ++sent_count_;
      if (lose(f)) continue;
      handle(f);
    }
    return frames.size();
  }
  Result<std::size_t> receive(std::span<can::Frame> out, std::span<can::RxMeta> meta) override {
    if (receive_error_ != Errc::ok) return receive_error_;
    std::size_t n = 0;
    while (n < out.size() && head_ != tail_) {
      out[n] = queue_[tail_ % kQueue];
      if (!meta.empty()) meta[n] = meta_[tail_ % kQueue];
      ++tail_;
      ++n;
    }
    return n;
  }
  Result<bool> wait_readable(std::int64_t) override { return head_ != tail_; }

  // ---- the robot ----
  // Advances dt and sends the periodic frames (as the sim after a TICK).
  void step(double dt) {
    for (int j = 0; j < 16; ++j) {
      if (frozen_) break;
      if (modes_[j] == can::ControlMode::velocity) {
        q_[j] += vel_[j] * dt;
      } else if (modes_[j] == can::ControlMode::position) {
        const double d = target_[j] - q_[j];
        const double maxd = speed_[j] * dt;
        q_[j] += std::fabs(d) <= maxd ? d : (d > 0 ? maxd : -maxd);
      }
    }
    for (std::uint8_t b = 1; b <= 8; ++b) {
      if (muted_[b - 1]) continue;
      can::PositionFrame p;
      p.board = b;
      for (std::uint8_t a = 0; a < 2; ++a) p.position[a] = can::degrees_to_ticks(q_[can::joint_of(b, a)]);
      push(can::encode(p));
      can::StatusFrame s;
      s.board = b;
      for (std::uint8_t a = 0; a < 2; ++a) {
        const int j = can::joint_of(b, a);
        s.axis[a].mode = report_mode_override_ && b == override_board_ ? can::ControlMode::idle : modes_[j];
        s.axis[a].fault = fault_bits_[j];
      }
      s.can_status = can_status_;
      push(can::encode(s));
    }
    if (palm_from_joints_) {
      for (int a = 0; a < 3; ++a) {
        palm_[a] = robot::kSetupPalm[a] + palm_offset_[a];
        for (int j = 0; j < robot::kArmJoints; ++j)
          palm_[a] += palm_per_deg_[a][j] * (q_[j] - robot::kSetupDeg[j]);
      }
    }
    if (tracker_on_) {
      can::PalmFrame pf{can::palm_units(palm_[0]), can::palm_units(palm_[1]), can::palm_units(palm_[2]),
                        seq_++};
      push(can::encode(pf));
    }
  }
  void push(const can::Frame& f, bool error_frame = false) {
    if (head_ - tail_ >= kQueue) return;
    queue_[head_ % kQueue] = f;
    meta_[head_ % kQueue] = {0, error_frame};
    ++head_;
  }
  void push_error_frame(std::uint32_t classes, std::uint8_t ctrl = 0) {
    can::Frame f;
    f.id = classes;
    f.len = 8;
    f.data[1] = ctrl;
    push(f, true);
  }

  // A POSITION frame of one board as it is, with one axis reading `deg` instead (a corrupted frame).
  void push_position(std::uint8_t board, int axis, double deg) {
    can::PositionFrame p;
    p.board = board;
    for (std::uint8_t a = 0; a < 2; ++a) p.position[a] = can::degrees_to_ticks(q_[can::joint_of(board, a)]);
    p.position[axis] = can::degrees_to_ticks(deg);
    push(can::encode(p));
  }
  // The frames the robot loses before they reach a board (as a bus that drops them): the next `lose_count_`
  // frames of this command to this joint.
  can::Command lose_command_ = can::Command::set_control_mode;
  int lose_joint_ = -1;
  int lose_count_ = 0;

  void clear_sent() { sent_count_ = 0; }
  std::span<const can::Frame> sent() const {
    return {sent_.data(), sent_count_ < kSentLog ? sent_count_ : kSentLog};
  }
  template <typename M>
  int count_sent() const {
    int n = 0;
    for (const auto& f : sent()) {
      const auto m = can::decode(f);
      if (m.ok() && std::holds_alternative<M>(m.value())) ++n;
    }
    return n;
  }

  // Knobs.
  std::array<double, 16> q_{}, target_{}, vel_{}, speed_{};
  std::array<can::ControlMode, 16> modes_{};
  std::array<std::uint8_t, 16> fault_bits_{};
  std::array<std::int16_t, 16> last_velocity_raw_{};
  std::array<std::int32_t, 16> last_torque_raw_{};
  std::array<bool, 8> muted_{};
  std::array<bool, 8> answers_discovery_{true, true, true, true, true, true, true, true};
  std::array<can::BoardType, 8> types_{can::BoardType::bll, can::BoardType::bll, can::BoardType::dc4,
                                       can::BoardType::dc4, can::BoardType::dc4, can::BoardType::dc4,
                                       can::BoardType::dc4, can::BoardType::dc4};
  std::array<double, 3> palm_{};
  // A linear arm: when on, step() puts the palm at SETUP + palm_offset_ + palm_per_deg_ (q - setup posture).
  bool palm_from_joints_ = false;
  std::array<std::array<double, robot::kArmJoints>, 3> palm_per_deg_{};
  std::array<double, 3> palm_offset_{};
  bool tracker_on_ = true;
  bool frozen_ = false;
  bool report_mode_override_ = false;
  std::uint8_t override_board_ = 0;
  std::uint8_t can_status_ = 0;
  Errc send_error_ = Errc::ok;
  Errc receive_error_ = Errc::ok;
  std::uint32_t position_moves_hand_ = 0;
  // Commands that do not match the axis's mode (the sim counts them as wrong_mode and ignores them):
  // VELOCITY_MOVE outside velocity mode, SET_DESIRED_TORQUE outside torque mode, POSITION_MOVE outside
  // position mode.
  std::uint32_t wrong_mode_ = 0;
  // SIM_RESET: counted; the arm jumps back to where it started (position mode, at rest), as lancio-sim does.
  std::uint32_t sim_resets_ = 0, last_sim_reset_variant_ = 0;
  std::array<double, 16> start_q_{};

 private:
  void handle(const can::Frame& f) {
    const auto m = can::decode(f);
    if (!m.ok()) return;
    const can::Message& msg = m.value();
    auto joint = [](const can::Axis& a) { return can::joint_of(a.board, a.axis); };
    if (const auto* reset = std::get_if<can::SimResetFrame>(&msg)) {
      ++sim_resets_;
      last_sim_reset_variant_ = reset->variant;
      q_ = target_ = start_q_;
      vel_ = {};
      modes_.fill(can::ControlMode::position);
    } else if (const auto* r = std::get_if<can::BoardInfoRequest>(&msg)) {
      if (!answers_discovery_[r->board - 1] || muted_[r->board - 1]) return;
      push(can::encode(can::BoardInfoReply{r->board, types_[r->board - 1], 1, 2, 3}));
    } else if (const auto* sm = std::get_if<can::SetControlMode>(&msg)) {
      const int j = joint(sm->to);
      modes_[j] = sm->mode;
      target_[j] = q_[j];
      vel_[j] = 0;
    } else if (const auto* pm = std::get_if<can::PositionMove>(&msg)) {
      const int j = joint(pm->to);
      if (modes_[j] != can::ControlMode::position) {
        ++wrong_mode_;
        return;
      }
      target_[j] = can::ticks_to_degrees(pm->position);
      speed_[j] = can::position_move_speed_from_raw(pm->velocity);
      if (j >= 7) ++position_moves_hand_;
    } else if (const auto* vm = std::get_if<can::VelocityMove>(&msg)) {
      const int j = joint(vm->to);
      if (modes_[j] != can::ControlMode::velocity) {
        ++wrong_mode_;
        return;
      }
      last_velocity_raw_[j] = vm->velocity;
      vel_[j] = can::velocity_move_from_raw(vm->velocity) / can::kTicksPerDegree;
    } else if (const auto* t = std::get_if<can::SetDesiredTorque>(&msg)) {
      if (modes_[joint(t->to)] != can::ControlMode::torque) {
        ++wrong_mode_;
        return;
      }
      last_torque_raw_[joint(t->to)] = t->torque;
    }
  }
  bool lose(const can::Frame& f) {
    if (lose_count_ <= 0 || can::id_class(f.id) != can::MsgClass::polling_motor || f.len == 0) return false;
    const int j = can::joint_of(can::id_low(f.id), f.data[0] >> 7);
    if (j != lose_joint_ || (f.data[0] & 0x7F) != static_cast<std::uint8_t>(lose_command_)) return false;
    --lose_count_;
    return true;
  }

  std::array<can::Frame, kQueue> queue_{};
  std::array<can::RxMeta, kQueue> meta_{};
  std::size_t head_ = 0, tail_ = 0;
  std::array<can::Frame, kSentLog> sent_{};
  std::size_t sent_count_ = 0;
  std::uint16_t seq_ = 0;
};

}  // namespace lancio::test
