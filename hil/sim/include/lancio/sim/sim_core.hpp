// lancio-sim core: ODE arm world + board emulation + frame routing + fault injection + noise profile, driven
// through any lancio::can::Bus (SocketCAN in the lancio-sim binary, an in-memory bus in tests).
// See hil/sim/README.md for the behaviour, the noise model and its calibration.
//
// Not real-time safe to construct (builds the ODE world). pump()/realtime_advance() avoid allocation in
// steady state (buffers are reserved at construction; the delay queue and the logger are the exceptions).
// Single-threaded.
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "lancio/common/bus.hpp"
#include "lancio/common/frame.hpp"
#include "lancio/sim/arm_world.hpp"
#include "lancio/sim/boards.hpp"

namespace lancio::sim {

enum class RunMode : std::uint8_t { lockstep, realtime };
enum class Profile : std::uint8_t { ideal, icub };

// The icub profile's noise (hil/sim/README.md has the calibration). ideal uses none of it.
struct NoiseModel {
  double tracker_sd_m = 0.0005;         // PALM frame, white, per axis
  double torque_sd_nm_shoulder = 0.02;  // added to the motor torque every 1 ms, joints 0..3
  double torque_sd_nm_wrist = 0.005;    // joints 4..6
  double friction_rel_sd = 0.10;        // per run: viscous and Coulomb friction x (1 + N(0, sd))
  double mass_rel_sd = 0.02;            // per run: mass_scale = 1 + N(0, sd)
  // Per run: hidden joint offset between what the encoders read and the true joint angle (the boards hold the
  // setup posture as their encoders see it; the true arm is off). Two parts per arm joint: encoder
  // calibration error N(0, sd), and backlash: the arm settles on one side of each joint's dead band (+-half
  // width, a fair coin per run). Calibrated in tests/sim/sim (IcubRepeatabilityCalibration); see
  // hil/sim/README.md.
  robot::PerArmJoint<double> initial_offset_sd_deg{0.28, 0.28, 0.28, 0.28, 0.28, 0.28, 0.28};
  robot::PerArmJoint<double> backlash_half_deg{0.85, 0.85, 0.85, 0.85, 0.85, 0.85, 0.85};
  // Hand-open -> ball-free delay: normal, clipped at the thesis's maximum; mean as the thesis measured
  // (lancio/common/robot.hpp). The spread is the sim's calibration.
  double release_mean_s = robot::kReleaseDelayMeanS, release_sd_s = 0.025, release_min_s = 0.32,
         release_max_s = robot::kReleaseDelayMaxS;
};

struct MuteSpec {
  std::uint8_t address = 1;  // board 1..8, or 14 (the tracker)
  double at_s = 0;           // simulated time
};

struct SimConfig {
  RunMode mode = RunMode::lockstep;
  Profile profile = Profile::ideal;
  std::uint64_t seed = 1;
  double drop = 0;  // probability to lose a robot frame (either direction)
  // Added latency of outgoing robot frames. Realtime: delay_ms of simulated time (1 ms steps). Lockstep:
  // delay_ticks TICKs (a frame sent during or after TICK k leaves at TICK k + delay_ticks, before that tick's
  // own state); frames sent before the first TICK (discovery replies) leave at once, since no time passes
  // before it. Each mode refuses the other's delay (std::invalid_argument at construction).
  double delay_ms = 0;
  int delay_ticks = 0;
  double corrupt = 0;  // probability to flip one data bit of an outgoing robot frame
  std::vector<MuteSpec> mutes;
  std::optional<double> bus_off_at;     // s of simulated time
  std::optional<double> duration;       // s of simulated time; finished() afterwards
  NoiseModel noise;                     // used by the icub profile
  double hand_open_threshold_deg = 30;  // see kGripFingers
  // The operator hands the ball back: once it has landed, the hand closing again (every gripping finger at or
  // above the threshold) holds a new ball in the palm, and the next hand-open throws it.
  bool reload_ball = true;
  double ideal_release_s = robot::kReleaseDelayMeanS;
  double settle_s = 1.0;  // hold the setup posture this long before time 0 (preloads the PID integrators)
  // Where the arm starts and settles: lancio-rt's setup posture (lancio-sim --config FILE reads it from
  // lancio-rt's configuration), deg.
  robot::PerArmJoint<double> setup_deg = robot::kSetupDeg;
  BoardsConfig boards = BoardsConfig::defaults();
};

struct SimStats {
  std::uint64_t ticks = 0;
  std::uint64_t frames_in = 0, frames_out = 0;
  std::uint64_t ticks_ignored = 0;   // TICK frames in realtime mode
  std::uint64_t states_skipped = 0;  // realtime: state boundaries passed in a catch-up, not sent
  std::uint64_t bad_ticks = 0;       // TICK frames with a wrong length
  std::uint64_t dropped_out = 0, corrupted_out = 0, delayed_out = 0;
  std::uint64_t suppressed_out = 0;  // not sent: muted board / bus-off
  std::uint64_t tx_overflow = 0;     // the bus would not take them
  std::uint64_t bus_errors = 0;
  std::uint64_t error_frames_refused = 0;
  std::uint64_t reloads = 0;         // balls handed back after a landing (SimConfig::reload_ball)
  std::uint64_t resets = 0;          // SIM_RESETs done (lockstep)
  std::uint64_t resets_ignored = 0;  // SIM_RESETs received in realtime mode
};

enum class Direction : std::uint8_t { received, sent };
// Called for every frame received and every frame put on the bus. sim_time_s = simulated time.
using FrameLogger =
    std::function<void(const can::Frame& frame, bool error_frame, Direction dir, double sim_time_s)>;
// Human-readable events (ball released, ball landed, board muted, bus-off).
using EventSink = std::function<void(std::string_view message)>;

// The hand counts as opened when, while the ball is held, the last POSITION_MOVE target of each gripping
// finger is below hand_open_threshold_deg: thumb (joint 9 or 10), index (11 or 12), middle (13 or 14); for
// each finger either of its two joints suffices (icub-facts numbering: 9 thumb_proximal, 10 thumb_distal, 11
// index_proximal, 12 index_distal, 13 middle_proximal, 14 middle_distal).
inline constexpr std::array<std::array<int, 2>, 3> kGripFingers = {{{9, 10}, {11, 12}, {13, 14}}};
// CAN error frame as lancio-sim sends it at bus-off: linux/can/error.h CAN_ERR_BUSOFF in the id, 8 data
// bytes.
inline constexpr std::uint32_t kCanErrBusOff = 0x00000040u;

class SimCore {
 public:
  SimCore(const SimConfig& config, can::Bus& bus);
  ~SimCore();
  SimCore(const SimCore&) = delete;
  SimCore& operator=(const SimCore&) = delete;

  // Lockstep main loop body (also fine in tests): waits up to timeout_ns for frames and handles every frame
  // that is waiting, in arrival order; a TICK advances the world and sends that tick's state and TICK_DONE.
  void pump(std::int64_t timeout_ns);
  // Realtime main loop body, called by the caller's clock whenever it wakes (a frame came, or
  // next_wakeup_ms() was reached): advances the world in 1 ms steps to due_ms of simulated time, sending the
  // state frames at the 10 ms boundaries it reaches, except that a catch-up over several boundaries sends
  // only the last one (no burst of stale states; the others are counted in SimStats::states_skipped); then
  // handles every frame waiting (TICKs are counted and ignored), acting from due_ms on, and flushes.
  void realtime_advance(std::int64_t due_ms);
  // Realtime: the simulated ms at which realtime_advance() has something to send without a frame coming in
  // (the next 10 ms state boundary, or an earlier delayed frame).
  std::int64_t next_wakeup_ms() const;
  // Handles one received frame as if it came from the bus (and flushes what it produced).
  void receive(const can::Frame& frame, bool error_frame = false);
  // SIM_RESET (lockstep; a received SIM_RESET frame does this): the arm, the boards' motion state (not what
  // the master configured), the hand and the ball as they were at time 0, the noise streams reseeded from
  // the seed and variant, and the clock of the world and the boards back to 0; from here on the same frames
  // give the same results as after time 0. time(), the logs, the counters and the fault injection go on.
  void reset_to_start(std::uint32_t variant);

  void set_logger(FrameLogger logger) { logger_ = std::move(logger); }
  void set_event_sink(EventSink sink) { events_ = std::move(sink); }

  bool finished() const;  // --duration reached
  double time() const;    // s of simulated time since the start (0 before the first TICK)
  double world_time() const { return static_cast<double>(world_ms_) * 1e-3; }  // s since time 0 or SIM_RESET
  std::int64_t time_ms() const { return ms_; }
  const SimStats& stats() const { return stats_; }
  const IgnoreCounters& ignored() const { return boards_.ignored(); }
  std::string summary() const;  // the one-line exit summary

  ArmWorld& world() { return *world_; }
  const ArmWorld& world() const { return *world_; }
  Boards& boards() { return boards_; }
  const SimConfig& config() const { return config_; }
  bool bus_off() const { return bus_off_; }
  std::optional<double> release_time() const { return release_time_; }  // s, when the ball was freed
  std::optional<double> open_command_time() const {
    return open_time_;
  }  // s, when the hand-open command came
  std::optional<Eigen::Vector3d> landing_point() const;
  Eigen::Vector3d measured_palm() const { return last_palm_; }  // last PALM value sent (with noise)

 private:
  class ArmPlant;
  struct Delayed {
    std::int64_t due;  // realtime: simulated ms; lockstep: TICK number
    can::Frame frame;
  };

  void handle(const can::Frame& frame, bool error_frame);
  void on_tick(const can::Frame& frame);
  void on_sim_reset(const can::Frame& frame);
  void advance_ms(int n);
  void release_delayed(
      std::int64_t now);  // sends the delayed frames due at or before now (ms or TICK number)
  void send_state();
  void emit(const can::Frame& frame);      // robot frame: fault injection, then out
  void emit_hil(const can::Frame& frame);  // class-6 frame: never faulted
  void put(const can::Frame& frame, bool error_frame = false);
  void flush();
  void apply_timed_events();
  void check_hand_open();
  void check_reload();
  bool fingers_closed() const;
  void event(const std::string& message);

  SimConfig config_;
  can::Bus& bus_;
  std::unique_ptr<ArmWorld> world_;
  std::unique_ptr<ArmPlant> plant_;
  Boards boards_;
  SimStats stats_;
  FrameLogger logger_;
  EventSink events_;

  std::mt19937_64 fault_rng_, release_rng_, tracker_rng_;
  std::int64_t ms_ = 0;
  std::int64_t world_ms_ = 0;  // ms since time 0 or the last SIM_RESET: the world's and the boards' clock
  ArmWorld::RestartPoint start_world_;  // time 0
  std::unique_ptr<Boards> start_boards_;
  std::int64_t ticks_seen_ = 0;  // lockstep: TICKs handled, the current one included
  std::uint16_t palm_seq_ = 0;
  Eigen::Vector3d last_palm_ = Eigen::Vector3d::Zero();
  bool tracker_muted_ = false;
  bool bus_off_ = false;
  std::vector<bool> mute_applied_;
  std::uint64_t seen_position_moves_ = 0;
  std::optional<double> open_time_, release_time_;
  std::optional<std::int64_t> release_due_ms_;
  bool landing_reported_ = false;

  std::vector<can::Frame> replies_;  // scratch for boards output
  std::vector<can::Frame> tx_;       // frames waiting to be sent (with their error-frame flags)
  std::vector<bool> tx_err_;
  std::deque<Delayed> delayed_;
  std::array<can::Frame, 64> rx_{};
  std::array<can::RxMeta, 64> rx_meta_{};
};

std::string_view to_string(RunMode m);
std::string_view to_string(Profile p);

}  // namespace lancio::sim
