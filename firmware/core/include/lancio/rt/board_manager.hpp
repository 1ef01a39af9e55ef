#pragma once
// BoardManager: discovery and configuration of boards 1..8 (start-up), and the measured state the loop sees
// (positions, velocities, torques, modes, STATUS per board, last-seen tick, the tracker's PALM, the HIL BALL,
// CAN error frames, TICK_DONE). Fixed-size storage; every per-tick function is real-time safe.
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "lancio/common/bus.hpp"
#include "lancio/common/error.hpp"
#include "lancio/common/frame.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/common/rt_config.hpp"
#include "lancio/rt/can_log.hpp"

namespace lancio::rt {

// Frames to send this tick. Fixed capacity; push beyond it is counted as an overflow and dropped.
struct TxBuffer {
  static constexpr std::size_t kCapacity = 160;
  std::array<can::Frame, kCapacity> frames{};
  std::size_t size = 0;
  std::size_t overflow = 0;
  // Real-time safe.
  void push(const can::Message& m) {
    if (size < kCapacity)
      frames[size++] = can::encode(m);
    else
      ++overflow;
  }
  void clear() { size = overflow = 0; }
  std::span<const can::Frame> view() const { return {frames.data(), size}; }
};

struct JointState {
  bool position_known = false;
  std::int32_t position_ticks = 0;
  double position_deg = 0;
  double velocity_deg_s = 0;
  std::int32_t torque_raw = 0;
  bool status_known = false;
  can::ControlMode mode = can::ControlMode::idle;
  std::uint8_t fault = 0;
};

struct BoardState {
  bool discovered = false;
  can::BoardInfoReply info{};
  bool position_seen = false;
  std::uint64_t last_position_tick = 0;
  bool status_seen = false;
  std::uint8_t can_status = 0;
};

// What the bus said since the supervisor last looked (consume_events()).
struct BusEvents {
  std::uint32_t error_classes = 0;  // OR of the CAN_ERR_* class bits of error frames received
  std::uint8_t error_ctrl = 0;      // OR of the controller-problem bytes (data[1]) of error frames
  std::uint32_t error_frames = 0;
  Errc receive_error = Errc::ok;    // the first receive() error
  std::uint32_t undecodable = 0;    // frames protocol decode rejected (counted, not a fault)
};

class BoardManager {
 public:
  // Configure time.
  void configure(const RtConfig& config) { config_ = config; }

  // Start-up, not real-time (waits on the bus; no allocation). Asks each board 1..8 for its bootloader info
  // (config.discovery_tries tries of discovery_timeout_ms). Fails with a message naming every missing board and
  // every board of the wrong type (the message is written into why, NUL-terminated).
  Status discover(can::Bus& bus, std::span<char> why, CanLogRing* log = nullptr);

  // Configure time (or a reset in the loop: real-time safe, only encodes frames). Appends the configuration of
  // every board: soft limits, max velocity and velocity timeout of the arm joints, broadcast policy per board,
  // position mode for every joint (the boards then hold where they are).
  void append_configuration(TxBuffer& tx) const;

  // Real-time safe. The tick that frames received from now on are stamped with (the tick that will supervise them).
  void set_stamp_tick(std::uint64_t tick) { stamp_tick_ = tick; }
  // Real-time safe. Marks every board as seen at `tick` (a grace period after configure or reset).
  void refresh_seen(std::uint64_t tick);
  // Real-time safe. Receives every pending frame (batches of 64) into the state; logs them if log is set.
  void drain(can::Bus& bus, CanLogRing* log);
  // Real-time safe. One frame into the state.
  void ingest(const can::Frame& frame, const can::RxMeta& meta);

  // Real-time safe accessors.
  const JointState& joint(int j) const { return joints_[j]; }
  const BoardState& board(std::uint8_t address) const { return boards_[address - 1]; }
  bool palm_valid() const { return palm_valid_; }
  const std::array<double, 3>& palm() const { return palm_; }
  std::uint64_t last_palm_tick() const { return last_palm_tick_; }
  bool ball_known() const { return ball_known_; }
  const std::array<double, 3>& ball() const { return ball_; }
  can::BallState ball_state() const { return ball_state_; }
  bool tick_done_seen(std::uint32_t tick) const { return tick_done_valid_ && last_tick_done_ == tick; }
  std::uint64_t frames_received() const { return frames_received_; }
  // Real-time safe. Returns and clears the bus events since the last call.
  BusEvents consume_events() {
    BusEvents e = events_;
    events_ = {};
    return e;
  }

 private:
  RtConfig config_{};
  std::array<JointState, can::kAllJoints> joints_{};
  std::array<BoardState, can::kBoards> boards_{};
  std::uint64_t stamp_tick_ = 0;
  bool palm_valid_ = false;
  std::array<double, 3> palm_{};
  std::uint64_t last_palm_tick_ = 0;
  bool ball_known_ = false;
  std::array<double, 3> ball_{};
  can::BallState ball_state_ = can::BallState::held;
  bool tick_done_valid_ = false;
  std::uint32_t last_tick_done_ = 0;
  std::uint64_t frames_received_ = 0;
  BusEvents events_{};
  std::array<can::Frame, 64> rx_{};
  std::array<can::RxMeta, 64> rx_meta_{};
};

}  // namespace lancio::rt
