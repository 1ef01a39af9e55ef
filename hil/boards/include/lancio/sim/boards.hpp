// lancio-sim board emulation: the eight motor boards of the arm (addresses 1..8, two axes each) as the
// MC4 (4DC) / BLL firmware behaves (reference/icub-facts.md, docs/design.md "HIL simulator").
//
// Pure logic, no sockets, no clock: feed it received frames with handle(), advance it with step() every 1 ms
// against a Plant, collect its periodic frames with emit_periodic() every control tick (10 ms). Time is
// passed in (seconds of simulated time). Joint j lives on board 1 + j/2, axis j%2; boards 1-2 are BLL (type
// 4), 3-8 4DC (type 3). Joints 0..6 are torque-driven arm joints; 7..15 are hand joints, position-controlled
// kinematically.
//
// Start-up state ("idle holding the setup posture"): every axis starts in POSITION mode (GET_CONTROL_MODE
// reports 0x01) with its setpoint at the measured position, so the arm holds the setup posture under gravity,
// as a calibrated iCub does after start-up. A real idle joint gets zero torque and the arm falls; that is
// what SET_CONTROL_MODE idle / forceIdle does here too.
//
// Allocation: construction allocates nothing big; handle(), step() and emit_periodic() append to the caller's
// std::vector (reserve it once and they do not allocate). Not thread-safe.
#pragma once

#include <array>
#include <cstdint>
#include <string_view>
#include <vector>

#include "lancio/common/frame.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/common/robot.hpp"

namespace lancio::sim {

inline constexpr int kJointCount = 16;  // 0..6 arm (torque), 7..15 hand (kinematic position)

// What the boards drive. The sim implements it on ArmWorld; tests may fake it.
class Plant {
 public:
  virtual ~Plant() = default;
  virtual double joint_position(int joint) const = 0;      // rad, joints 0..15
  virtual double joint_velocity(int joint) const = 0;      // rad/s, joints 0..15
  virtual void apply_torque(int joint, double nm) = 0;     // arm joints 0..6, held until changed
  virtual void set_hand_joint(int joint, double rad) = 0;  // hand joints 7..15 (kinematic)
};

// Why a received frame was ignored. Counted per reason; an ignored frame never changes anything.
enum class Ignore : std::uint8_t {
  bad_length,       // DLC does not match the message
  bad_address,      // destination is not a board 1..8 (or a reply not addressed to the host)
  unknown_command,  // polling / bootloader command the boards do not know
  unknown_message,  // id of an unknown class or type
  out_of_range,     // a field value that is not allowed (e.g. SET_CONTROL_MODE 0xA0 or an unknown mode byte)
  not_for_boards,   // a well-formed frame that no board consumes (replies, periodic frames, HIL frames)
  wrong_mode,  // a command that the axis's current control mode does not take (e.g. VELOCITY_MOVE in position
               // mode)
  rejected,  // refused by the firmware rules (mode change from hwFault other than forceIdle, torque on a hand
             // joint)
  muted,     // addressed to a board that fault injection made silent
  error_frame,  // a CAN error frame
  dropped,      // lost by fault injection (--drop)
  bus_off,      // received while the simulated bus is off
  count
};
inline constexpr int kIgnoreReasons = static_cast<int>(Ignore::count);
std::string_view to_string(Ignore reason);
using IgnoreCounters = std::array<std::uint64_t, kIgnoreReasons>;

struct AxisGains {
  double kp = 0;     // Nm/rad
  double kd = 0;     // Nm s/rad (on the velocity error: reference velocity - measured)
  double ki = 0;     // Nm/(rad s)
  double i_max = 0;  // Nm, bound of the integral contribution
};

struct BoardsConfig {
  // Hardware limits (rad); the soft limits (SET_MIN/MAX_POSITION) start here and are clamped inside them.
  std::array<double, kJointCount> lower_rad{};
  std::array<double, kJointCount> upper_rad{};
  std::array<double, kJointCount> max_velocity_rad_s{};  // SET_MAX_VELOCITY default
  robot::PerArmJoint<AxisGains> gains{};
  robot::PerArmJoint<double> torque_max_nm = robot::kTorqueMaxNm;  // PID saturation = TorqueMax
  // The motor's speed ceiling (PWM saturation against back-EMF). With the PWM duty at its limit the motor
  // gives at most stall * (1 - w / no_load) of torque in the direction of motion w (and at most stall * (1 +
  // w / no_load) against it), joint side: a joint asked for more speed than that line allows under its load
  // lags. TorqueMax (the current limit) still bounds both. See hil/sim/README.md "Motor speed ceiling" for
  // the figures.
  robot::PerArmJoint<double> no_load_speed_rad_s{};  // 0: no ceiling (the PID output is torque as is)
  robot::PerArmJoint<double> stall_torque_nm{};      // at the PWM limit, joint side
  double vel_timeout_s = 0.1;                        // SET_VEL_TIMEOUT default (shipped configs: 100 ms)
  std::uint32_t bcast_mask =
      can::bcast_bit(can::PeriodicType::position) | can::bcast_bit(can::PeriodicType::status) |
      can::bcast_bit(can::PeriodicType::velocity) | can::bcast_bit(can::PeriodicType::torque);
  double status_period_s = 0.1;                                    // STATUS also sent on change
  std::uint8_t fw_major_bll = 1, fw_minor_bll = 6, build_bll = 0;  // bootloader board-info reply
  std::uint8_t fw_major_4dc = 1, fw_minor_4dc = 4, build_4dc = 0;

  static BoardsConfig defaults();  // iCub left-arm limits (Genova02), tuned gains for lancio's ArmWorld
};

// STATUS can_status bits (lancio's definition; the byte is the board's CAN controller state).
inline constexpr std::uint8_t kCanStatusWarning = 0x01;  // error counters above 96
inline constexpr std::uint8_t kCanStatusPassive = 0x02;  // error passive
inline constexpr std::uint8_t kCanStatusBusOff = 0x04;   // bus-off

class Boards {
 public:
  explicit Boards(const BoardsConfig& config = BoardsConfig::defaults());

  // Puts every axis in position mode holding the plant's current position, all references zero, default
  // limits, policies and timeouts, all boards unmuted, counters zero. now = simulated time.
  void reset(const Plant& plant, double now);

  // Puts every axis's and board's motion state (mode, fault, setpoint, references, trajectory, integral, the
  // STATUS and report schedule) back to `start`'s, a copy of these boards taken earlier; keeps what the bus
  // master configured (soft limits, max velocity, velocity timeout, broadcast policy), the mutes, the CAN
  // status and the counters. The simulator's SIM_RESET.
  void restore_motion(const Boards& start);

  // Handles one received frame: class 0 (polling) and class 7 (bootloader) frames addressed to boards 1..8
  // from the host. Polling replies (GET_CONTROL_MODE, GET_ENCODER_POSITION, board info, ping) are appended to
  // out at once. Anything else is counted in ignored() and changes nothing. Returns true if the frame was
  // used.
  bool handle(const can::Frame& frame, const Plant& plant, double now, std::vector<can::Frame>& out);

  // Advances every axis by dt (1 ms): trajectories, velocity ramps, watchdog, PID, torque; writes the plant.
  void step(Plant& plant, double now, double dt);

  // Appends the periodic frames of every unmuted board for this control tick: POSITION, VELOCITY, TORQUE when
  // enabled by the broadcast mask, STATUS when enabled and changed or status_period_s since the last one.
  void emit_periodic(const Plant& plant, double now, std::vector<can::Frame>& out);
  // Appends a STATUS frame of every unmuted board now (whatever the mask and schedule), e.g. at bus-off.
  void emit_status(double now, std::vector<can::Frame>& out);

  // Fault injection: a muted board neither receives nor sends (its controller keeps running; its velocity
  // watchdog stops velocity moves). can_status is reported in STATUS.
  void set_muted(std::uint8_t board, bool muted);
  bool muted(std::uint8_t board) const;
  void set_can_status(std::uint8_t status) { can_status_ = status; }

  // Fault injection / tests: puts an axis into hwFault (zero torque; only forceIdle leaves it).
  void inject_fault(int joint, std::uint8_t fault_bits = 0x01);

  // Inspection.
  can::ControlMode mode(int joint) const { return axes_[joint].mode; }
  double setpoint(int joint) const { return axes_[joint].setpoint; }           // rad
  double velocity_reference(int joint) const { return axes_[joint].vel_ref; }  // rad/s
  double torque_output(int joint) const { return axes_[joint].torque_out; }  // Nm, last applied (arm joints)
  double position_target(int joint) const { return axes_[joint].target; }    // rad, last POSITION_MOVE target
  double min_position(int joint) const { return axes_[joint].min_pos; }
  double max_position(int joint) const { return axes_[joint].max_pos; }
  bool trajectory_active(int joint) const { return axes_[joint].traj_active; }
  std::uint32_t bcast_mask(std::uint8_t board) const { return boards_[board - 1].mask; }
  const IgnoreCounters& ignored() const { return ignored_; }
  std::uint64_t ignored_total() const;
  void count_ignored(Ignore reason) { ++ignored_[static_cast<int>(reason)]; }
  std::uint64_t position_moves() const { return position_moves_; }  // accepted POSITION_MOVE commands
  const BoardsConfig& config() const { return config_; }

 private:
  struct Axis {
    can::ControlMode mode = can::ControlMode::position;
    std::uint8_t fault = 0;
    double setpoint = 0;  // rad
    double vel_ref = 0;   // rad/s, ramped reference (velocity mode) or trajectory velocity (position mode)
    double vel_set = 0;   // rad/s, VELOCITY_MOVE target
    double acc = 0;       // rad/s^2, VELOCITY_MOVE acceleration limit
    double last_vel_cmd = 0;  // s, time of the last VELOCITY_MOVE
    double vel_timeout = 0.1;
    double min_pos = 0, max_pos = 0;  // rad, soft limits
    double max_vel = 0;               // rad/s
    bool traj_active = false;
    double traj_x0 = 0, traj_x1 = 0, traj_t0 = 0, traj_T = 0;
    double target = 0;      // rad, last POSITION_MOVE target
    double torque_ref = 0;  // Nm, SET_DESIRED_TORQUE
    double torque_out = 0;  // Nm, last applied
    double integral = 0;    // rad s
    double last_report_vel =
        0;  // rad/s, velocity in the previous VELOCITY frame (for the acceleration field)
  };
  struct Board {
    std::uint32_t mask = 0;
    bool muted = false;
    bool status_sent = false;
    can::StatusFrame last_status{};
    double last_status_time = 0;
    double last_report_time = 0;
  };

  void switch_mode(int joint, can::ControlMode mode, const Plant& plant);
  bool apply(const can::Message& msg, const Plant& plant, double now, std::vector<can::Frame>& out);
  can::StatusFrame status_of(std::uint8_t board) const;
  // The torque the motor can give for the demand `torque` at joint_velocity (rad/s): the speed ceiling above.
  double motor_limited(double torque, double joint_velocity, int joint) const;

  BoardsConfig config_;
  std::array<Axis, kJointCount> axes_{};
  std::array<Board, can::kBoards> boards_{};
  IgnoreCounters ignored_{};
  std::uint8_t can_status_ = 0;
  std::uint64_t position_moves_ = 0;
};

// Minimum-jerk position at normalised time s in [0, 1]: 10 s^3 - 15 s^4 + 6 s^5 (0 before, 1 after).
double min_jerk(double s);

}  // namespace lancio::sim
