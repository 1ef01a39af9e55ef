#pragma once
// lancio::hil_client — a small bus master for HIL tests, benchmarks and the demo (never used by lancio-rt).
//
// Master speaks the lancio CAN protocol (lancio/common/protocol.hpp) over any lancio::can::Bus:
// board discovery, mode and motion commands per joint (joint -> board/axis as protocol.hpp maps it), and
// the lockstep tick of lancio-sim: send TICK, collect every frame up to TICK_DONE into a TickState.
//
// Not real-time safe (allocates, throws HilError): host-side test tooling only.
#include <array>
#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "lancio/common/bus.hpp"
#include "lancio/common/protocol.hpp"

namespace lancio::hil {

// Every failure of the HIL client (timeouts, bus errors, a simulator that died) is a HilError with a
// message that says what was expected and what happened.
class HilError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Vec3 {
  double x = 0, y = 0, z = 0;
  bool operator==(const Vec3&) const = default;
};
double distance(const Vec3& a, const Vec3& b);

struct BoardInfo {
  std::uint8_t board = 0;
  can::BoardType type = can::BoardType::dc4;
  std::uint8_t fw_major = 0, fw_minor = 0, build = 0;
};

// The last known value of one joint. Values are sticky: a frame type that was not sent this tick keeps
// the previous value (STATUS, for instance, only comes on change and every 100 ms).
struct JointState {
  double position_deg = 0;                         // POSITION frames
  double velocity_deg_s = 0;                       // VELOCITY frames (raw * 1000 / 32 ticks/s)
  double torque_nm = 0;                            // TORQUE frames (joints 0..7; hand joints 8..15 stay 0)
  can::ControlMode mode = can::ControlMode::idle;  // STATUS frames
  std::uint8_t fault = 0;
};

// What the host knows after one lockstep tick.
struct TickState {
  std::uint32_t tick = 0;  // the tick number this snapshot answers (the first tick() is 0)
  double time_s = 0;       // simulated time after this tick: (tick + 1) * dt
  std::array<JointState, can::kAllJoints> joints{};
  Vec3 palm;  // tracker PALM (0x3E1), m, world frame (Y up)
  std::uint16_t palm_seq = 0;
  Vec3 truth;  // TRUTH (0x6F4): palm without sensor noise, m
  Vec3 ball;   // BALL (0x6F3), m
  can::BallState ball_state = can::BallState::held;
  // Frames received during this tick (every frame, including those the client ignores).
  int frames = 0;
  int position_frames = 0, velocity_frames = 0, torque_frames = 0, status_frames = 0;
  int palm_frames = 0, truth_frames = 0, ball_frames = 0;
  int undecodable = 0;  // frames protocol decode rejected
  double position(int joint) const { return joints.at(joint).position_deg; }
};

class Master {
 public:
  using Ms = std::chrono::milliseconds;
  static constexpr std::uint32_t kDtUs = 10000;  // the design's 10 ms control tick

  explicit Master(can::Bus& bus);

  // ---- polling -------------------------------------------------------------------------------------
  // Asks one board for its bootloader info; nullopt if it did not answer within timeout.
  std::optional<BoardInfo> board_info(std::uint8_t board, Ms timeout = Ms(200));
  // Asks boards 1..8; returns those that answered, in address order.
  std::vector<BoardInfo> discover(Ms timeout_per_board = Ms(200));
  bool ping(std::uint8_t board, Ms timeout = Ms(200));
  std::optional<can::ControlMode> get_control_mode(int joint, Ms timeout = Ms(200));
  // Encoder position (deg) and the speed field of the reply (raw, as the board sends it).
  std::optional<std::pair<double, std::int16_t>> get_encoder_position(int joint, Ms timeout = Ms(200));

  // ---- commands (per joint 0..15) -----------------------------------------------------------------
  // Commands are queued and go on the bus, in order and in one batch (sendmmsg), with the next tick(),
  // polling request or flush(): in lockstep the sim applies what it received before the TICK anyway, and
  // one system call per tick instead of one per frame matters where a syscall is slow (user-mode Linux).
  void set_mode(int joint, can::ControlMode mode);
  void velocity_move(int joint, double deg_per_s, double acc_deg_per_s2 = 1000.0);
  void position_move(int joint, double deg, double speed_deg_per_s);
  void torque(int joint, double newton_metres);  // joints 0..7
  void stop_trajectory(int joint);
  void set_vel_timeout(int joint, std::int16_t ms);
  void set_bcast_policy(std::uint8_t board, std::uint32_t mask);
  void send(const can::Message& msg);
  void send(const can::Frame& frame);  // raw frame, e.g. a deliberately malformed one
  void flush();                        // sends every queued frame now
  ~Master();                           // flushes what is still queued (errors ignored)

  // ---- lockstep -------------------------------------------------------------------------------------
  // Sends TICK [tick, dt_us] and collects every frame until TICK_DONE [tick]. Throws HilError when
  // TICK_DONE does not come within timeout (with what did arrive), or on a bus error.
  const TickState& tick(Ms timeout = Ms(2000));
  // Runs n ticks, returning a copy of each snapshot.
  std::vector<TickState> run(int n, Ms timeout = Ms(2000));
  const TickState& state() const { return state_; }
  std::uint32_t next_tick() const { return next_tick_; }
  double time_s() const { return static_cast<double>(next_tick_) * kDtUs * 1e-6; }

  // Reads and applies whatever frames are waiting (for up to quiet_for without a new frame).
  int drain(Ms quiet_for = Ms(20));
  // Frames that protocol decode rejected, since construction.
  long undecodable_total() const { return undecodable_total_; }
  // Every board info reply seen (by address), kept from discovery and any later reply.
  const std::array<std::optional<BoardInfo>, can::kBoards + 1>& boards() const { return boards_; }

 private:
  struct Expect;
  // Receives frames until `done` says so or the deadline passes; every frame is applied to state_.
  bool receive_until(const std::chrono::steady_clock::time_point& deadline, const Expect& expect);
  void apply(const can::Frame& frame, const Expect* expect, bool& matched);

  can::Bus& bus_;
  std::vector<can::Frame> pending_;
  TickState state_;
  std::uint32_t next_tick_ = 0;
  long undecodable_total_ = 0;
  std::array<std::optional<BoardInfo>, can::kBoards + 1> boards_{};
  // scratch for replies
  std::optional<can::ControlMode> last_mode_reply_;
  std::optional<std::pair<double, std::int16_t>> last_encoder_reply_;
};

// Environment defaults: $LANCIO_CAN or "vcan0".
std::string default_can_interface();

// Opens a SocketCAN bus on iface for a HIL master; throws HilError naming the interface (and the hint to run
// under hil/with-vcan) when it cannot.
std::unique_ptr<can::Bus> open_socketcan(const std::string& iface);

}  // namespace lancio::hil
