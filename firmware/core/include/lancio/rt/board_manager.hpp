#pragma once
// BoardManager: discovery and configuration of boards 1..8 (start-up), and the measured state the loop sees
// (positions, velocities, torques, modes, STATUS per board, last-seen tick, the tracker's PALM, the HIL BALL,
// CAN error frames, TICK_DONE). Fixed-size storage; every per-tick function is real-time safe.
//
// Readings are checked for plausibility before they count (RtConfig "Plausibility of readings"): an arm joint
// position or a PALM that jumped further than it can move since its last plausible reading is dropped and
// counted, and so is a STATUS frame that the board's next STATUS contradicts (STATUS fields take effect once
// two consecutive STATUS frames of the board agree). The first reading of a joint or of the palm counts once
// the next one agrees with it. Frames only a bus master sends (host commands, TICKs, board-info requests) are
// never ours (a CAN_RAW socket does not receive its own frames): they are counted as a foreign master's.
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
#include "lancio/rt/clocks.hpp"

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
  bool position_known = false;  // a plausible position was read (arm joints: confirmed by a second one)
  std::int32_t position_ticks = 0;
  double position_deg = 0;
  std::uint64_t position_tick = 0;  // the tick of the last plausible position
  int implausible_streak = 0;       // arm joints: consecutive implausible positions (dropped)
  double implausible_deg = 0;       // the last of them
  double velocity_deg_s = 0;
  std::int32_t torque_raw = 0;
  bool status_known = false;
  std::uint64_t status_tick = 0;  // the tick a STATUS of the board last confirmed mode and fault
  can::ControlMode mode = can::ControlMode::idle;
  std::uint8_t fault = 0;
};

struct BoardState {
  bool discovered = false;
  can::BoardInfoReply info{};
  bool position_seen = false;
  std::uint64_t last_position_tick = 0;
  bool status_seen = false;  // a STATUS frame confirmed by the next one
  std::uint8_t can_status = 0;
  int status_streak = 0;  // consecutive STATUS frames contradicted by the next one
};

// What the bus said since the supervisor last looked (consume_events()).
struct BusEvents {
  std::uint32_t error_classes = 0;  // OR of the CAN_ERR_* class bits of error frames received
  std::uint8_t error_ctrl = 0;      // OR of the controller-problem bytes (data[1]) of error frames
  std::uint32_t error_frames = 0;
  Errc receive_error = Errc::ok;     // the first receive() error
  std::uint32_t undecodable = 0;     // frames protocol decode rejected (counted, not a fault)
  std::uint32_t foreign_frames = 0;  // frames only a bus master sends (another master's)
  can::Frame foreign_frame{};        // the first of them
};

// Totals of the plausibility checks since start.
struct PlausibilityCounts {
  std::uint64_t implausible_joint = 0, implausible_palm = 0, unconfirmed_status = 0, foreign_frames = 0;
};

// Real-time safe. Whether a frame is one only a bus master sends: a class-0 / class-2 polling request or a
// class-7 bootloader request from the host address, or a HIL TICK or SIM_RESET.
bool is_master_frame(const can::Frame& frame);
// Real-time safe. "TICK (0x601)", "command 9 to board 3 (0x003)", ... into out (NUL-terminated, truncated).
void describe_master_frame(const can::Frame& frame, std::span<char> out);

class BoardManager {
 public:
  // Configure time.
  void configure(const RtConfig& config) { config_ = config; }
  // Configure time. The caller's clocks (discovery's deadlines, the CAN log's stamps).
  void set_clocks(const Clocks& clocks) { clocks_ = clocks; }

  // Start-up, not real-time (waits on the bus; no allocation). Listens config.foreign_master_listen_ms for
  // another bus master first, then asks each board 1..8 for its bootloader info (config.discovery_tries tries
  // of discovery_timeout_ms; a board that answers with the wrong type is asked again, a corrupted reply must
  // not stop the start). Fails with a message naming the other master's frames, every missing board and every
  // board of the wrong type (the message is written into why, NUL-terminated); foreign_master_seen() then
  // says which kind of failure it was. Needs the monotonic clock of set_clocks.
  Status discover(can::Bus& bus, std::span<char> why, CanLogRing* log = nullptr);
  bool foreign_master_seen() const { return discovery_foreign_; }

  // Configure time (or a reset in the loop: real-time safe, only encodes frames). Appends the configuration
  // of every board: soft limits, max velocity and velocity timeout of the arm joints, broadcast policy per
  // board, position mode for every joint (the boards then hold where they are).
  void append_configuration(TxBuffer& tx) const;

  // Real-time safe. The tick that frames received from now on are stamped with (the tick that will supervise
  // them).
  void set_stamp_tick(std::uint64_t tick) { stamp_tick_ = tick; }
  // Real-time safe. Marks every board as seen at `tick` (a grace period after configure or reset).
  void refresh_seen(std::uint64_t tick);
  // Real-time safe. Forgets what the readings were (a reset: the arm may have been moved by hand, a board
  // restarted): the next arm joint and PALM readings are taken once two in a row agree, as at start.
  void relearn_readings();
  // Real-time safe. Whether the last STATUS of a board said bus-off and no later one contradicted it yet (a
  // board that goes bus-off says so once, then falls silent).
  bool reported_bus_off(std::uint8_t board) const;
  // Real-time safe. Receives every pending frame (batches of 64) into the state; logs them if log is set.
  void drain(can::Bus& bus, CanLogRing* log);
  // Real-time safe. One frame into the state.
  void ingest(const can::Frame& frame, const can::RxMeta& meta);

  // Real-time safe accessors.
  const JointState& joint(int j) const { return joints_[j]; }
  const BoardState& board(std::uint8_t address) const { return boards_[address - 1]; }
  bool palm_valid() const { return palm_valid_; }
  int palm_implausible_streak() const { return palm_streak_; }
  const std::array<double, 3>& palm_implausible() const { return palm_implausible_; }  // the last one dropped
  const PlausibilityCounts& plausibility() const { return counts_; }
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
  // Nanoseconds until deadline_ns on the caller's monotonic clock.
  std::int64_t left_until(std::int64_t deadline_ns) const { return deadline_ns - clocks_.monotonic_ns(); }
  void ingest_position(const can::PositionFrame& p);
  void ingest_status(const can::StatusFrame& s);
  void ingest_palm(const can::PalmFrame& p);
  // The time between two readings, in seconds (at least one tick).
  double seconds_between(std::uint64_t earlier_tick) const;

  RtConfig config_{};
  Clocks clocks_{};
  std::array<JointState, can::kAllJoints> joints_{};
  // A first reading of an arm joint / the palm waits here until the next one agrees with it.
  std::array<bool, robot::kArmJoints> candidate_valid_{};
  std::array<double, robot::kArmJoints> candidate_deg_{};
  std::array<std::uint64_t, robot::kArmJoints> candidate_tick_{};
  bool palm_candidate_valid_ = false;
  std::array<double, 3> palm_candidate_{};
  std::uint64_t palm_candidate_tick_ = 0;
  std::uint64_t palm_tick_ = 0;  // the tick of the last plausible PALM
  int palm_streak_ = 0;
  std::array<double, 3> palm_implausible_{};
  // Per board: the last STATUS received (confirmed or not) and the confirmed one.
  std::array<can::StatusFrame, can::kBoards> status_raw_{};
  std::array<bool, can::kBoards> status_raw_valid_{};
  std::array<can::StatusFrame, can::kBoards> status_confirmed_{};
  PlausibilityCounts counts_{};
  bool discovery_foreign_ = false;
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
