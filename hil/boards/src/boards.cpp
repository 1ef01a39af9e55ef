// lancio-sim board emulation (see boards.hpp).
#include "lancio/sim/boards.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <type_traits>
#include <variant>

namespace lancio::sim {
namespace {

using can::ControlMode;
using can::Frame;

constexpr double kDeg = std::numbers::pi / 180.0;

double ticks_to_rad(std::int32_t ticks) {
  return can::ticks_to_degrees(ticks) * kDeg;
}
std::int32_t rad_to_ticks(double rad) {
  return can::degrees_to_ticks(rad / kDeg);
}
double ticks_per_s_to_rad(double t) {
  return t / can::kTicksPerDegree * kDeg;
}
double rad_to_ticks_per_s(double r) {
  return r / kDeg * can::kTicksPerDegree;
}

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

// VELOCITY frame / encoder-reply speed: raw = ticks/s / (1000 / 32).
std::int16_t velocity_feedback_raw(double rad_s) {
  return saturate<std::int16_t>(rad_to_ticks_per_s(rad_s) / can::kVelocityFeedbackScale);
}

bool is_arm(int joint) {
  return joint < robot::kArmJoints;
}

Ignore reason_of(Errc e) {
  switch (e) {
    case Errc::bad_length:
      return Ignore::bad_length;
    case Errc::bad_address:
      return Ignore::bad_address;
    case Errc::unknown_command:
      return Ignore::unknown_command;
    case Errc::out_of_range:
      return Ignore::out_of_range;
    default:
      return Ignore::unknown_message;
  }
}

// Destination board of a host command, 0 if the message is not a command for a board.
struct DestinationOf {
  template <typename M>
  std::uint8_t operator()(const M& m) const {
    if constexpr (requires { m.to.board; }) {
      return m.to.board;
    } else if constexpr (std::is_same_v<M, can::BoardInfoRequest> || std::is_same_v<M, can::PingRequest>) {
      return m.board;
    } else {
      return 0;
    }
  }
};

}  // namespace

std::string_view to_string(Ignore reason) {
  switch (reason) {
    case Ignore::bad_length:
      return "bad_length";
    case Ignore::bad_address:
      return "bad_address";
    case Ignore::unknown_command:
      return "unknown_command";
    case Ignore::unknown_message:
      return "unknown_message";
    case Ignore::out_of_range:
      return "out_of_range";
    case Ignore::not_for_boards:
      return "not_for_boards";
    case Ignore::wrong_mode:
      return "wrong_mode";
    case Ignore::rejected:
      return "rejected";
    case Ignore::muted:
      return "muted";
    case Ignore::error_frame:
      return "error_frame";
    case Ignore::dropped:
      return "dropped";
    case Ignore::bus_off:
      return "bus_off";
    case Ignore::count:
      break;
  }
  return "?";
}

double min_jerk(double s) {
  if (s <= 0) return 0;
  if (s >= 1) return 1;
  return s * s * s * (10 + s * (-15 + 6 * s));
}

namespace {
double min_jerk_rate(double s) {  // d/ds of min_jerk
  if (s <= 0 || s >= 1) return 0;
  return 30 * s * s * (1 - s) * (1 - s);
}
}  // namespace

BoardsConfig BoardsConfig::defaults() {
  BoardsConfig c;
  // The hardware limits of the arm and the hand (lancio/common/robot.hpp).
  for (int j = 0; j < kJointCount; ++j) {
    const bool arm = is_arm(j);
    const int h = j - robot::kHandFirstJoint;
    c.lower_rad[j] = (arm ? robot::kHardwareMinDeg[j] : robot::kHandMinDeg[h]) * kDeg;
    c.upper_rad[j] = (arm ? robot::kHardwareMaxDeg[j] : robot::kHandMaxDeg[h]) * kDeg;
    c.max_velocity_rad_s[j] = (is_arm(j) ? 100.0 : 300.0) * kDeg;
  }
  // Motor speed ceiling (icub-facts.md "Joint speed"): back-EMF 0.041 V s/rad, 100:1 reduction, and the
  // velocity loop's PWM limit (motorPwmLimit 10000 of fullscalePWM 32000 on a 48 V supply: 15 V) give a
  // no-load joint speed of 15 / (0.041 * 100) = 3.66 rad/s = 210 deg/s, the ~200 deg/s plateau users saw on
  // shoulder pitch. The winding resistance is not public: the stall torque at that PWM is taken as 2 x
  // TorqueMax (a few-ohm winding gives 14-20 Nm joint side), so a joint holds TorqueMax up to half the
  // no-load speed and, lifting the shoulder's ~2.4 Nm gravity load, tops out near 180 deg/s. The wrists'
  // motors have no public data: the same line is assumed (it only matters above their 100 deg/s command
  // limit).
  for (int j = 0; j < robot::kArmJoints; ++j) {
    c.no_load_speed_rad_s[j] = 15.0 / (0.041 * 100.0);
    c.stall_torque_nm[j] = 2.0 * c.torque_max_nm[j];
  }
  // PID gains tuned against lancio::sim::ArmWorld (see hil/sim/README.md): stiff enough that a velocity move
  // is tracked within a few percent, stable at the 1 ms loop with the small wrist inertias.
  c.gains = {{
      {400, 12, 2000, 4.0},
      {400, 12, 2000, 4.0},
      {250, 6, 1200, 3.0},
      {250, 6, 1200, 3.0},
      {20, 0.4, 100, 1.0},
      {20, 0.4, 100, 1.0},
      {20, 0.4, 100, 1.0},
  }};
  return c;
}

Boards::Boards(const BoardsConfig& config) : config_(config) {}

void Boards::reset(const Plant& plant, double now) {
  for (int j = 0; j < kJointCount; ++j) {
    Axis& a = axes_[j];
    a = Axis{};
    a.mode = ControlMode::position;
    a.setpoint = plant.joint_position(j);
    a.target = a.setpoint;
    a.vel_timeout = config_.vel_timeout_s;
    a.min_pos = config_.lower_rad[j];
    a.max_pos = config_.upper_rad[j];
    a.max_vel = config_.max_velocity_rad_s[j];
    a.last_vel_cmd = now;
    a.last_report_vel = plant.joint_velocity(j);
  }
  for (Board& b : boards_) {
    b = Board{};
    b.mask = config_.bcast_mask;
    b.last_report_time = now;
  }
  ignored_ = {};
  can_status_ = 0;
  position_moves_ = 0;
}

void Boards::restore_motion(const Boards& start) {
  for (int j = 0; j < kJointCount; ++j) {
    Axis& a = axes_[j];
    const Axis configured = a;
    a = start.axes_[j];
    a.vel_timeout = configured.vel_timeout;
    a.min_pos = configured.min_pos;
    a.max_pos = configured.max_pos;
    a.max_vel = configured.max_vel;
  }
  for (std::size_t i = 0; i < boards_.size(); ++i) {
    Board& b = boards_[i];
    const Board configured = b;
    b = start.boards_[i];
    b.mask = configured.mask;
    b.muted = configured.muted;
  }
}

void Boards::set_muted(std::uint8_t board, bool m) {
  if (board >= can::kFirstBoard && board <= can::kLastBoard) boards_[board - 1].muted = m;
}
bool Boards::muted(std::uint8_t board) const {
  return board >= can::kFirstBoard && board <= can::kLastBoard && boards_[board - 1].muted;
}

void Boards::inject_fault(int joint, std::uint8_t fault_bits) {
  Axis& a = axes_[joint];
  a.mode = ControlMode::hw_fault;
  a.fault = fault_bits;
  a.vel_ref = a.vel_set = 0;
  a.torque_ref = 0;
  a.traj_active = false;
  a.integral = 0;
}

std::uint64_t Boards::ignored_total() const {
  std::uint64_t n = 0;
  for (auto c : ignored_) n += c;
  return n;
}

void Boards::switch_mode(int joint, ControlMode mode, const Plant& plant) {
  Axis& a = axes_[joint];
  const bool servo_old = a.mode == ControlMode::position || a.mode == ControlMode::velocity;
  const bool servo_new = mode == ControlMode::position || mode == ControlMode::velocity;
  a.mode = mode;
  a.setpoint = std::clamp(plant.joint_position(joint), a.min_pos, a.max_pos);
  a.target = a.setpoint;
  a.vel_ref = a.vel_set = 0;
  a.torque_ref = 0;
  a.traj_active = false;
  if (!(servo_old && servo_new)) a.integral = 0;  // keep the gravity-holding integral between servo modes
}

bool Boards::handle(const Frame& frame, const Plant& plant, double now, std::vector<Frame>& out) {
  if (frame.len > 8) {
    count_ignored(Ignore::bad_length);
    return false;
  }
  if (frame.id > 0x7FF) {
    count_ignored(Ignore::unknown_message);
    return false;
  }
  const auto decoded = can::decode(frame);
  if (!decoded) {
    count_ignored(reason_of(decoded.error()));
    return false;
  }
  const std::uint8_t board = std::visit(DestinationOf{}, decoded.value());
  if (board == 0) {
    count_ignored(Ignore::not_for_boards);
    return false;
  }
  if (board < can::kFirstBoard || board > can::kLastBoard) {
    count_ignored(Ignore::bad_address);
    return false;
  }
  if (boards_[board - 1].muted) {
    count_ignored(Ignore::muted);
    return false;
  }
  return apply(decoded.value(), plant, now, out);
}

bool Boards::apply(const can::Message& msg, const Plant& plant, double now, std::vector<Frame>& out) {
  auto joint_of = [](const can::Axis& to) { return can::joint_of(to.board, to.axis); };
  auto reject = [this](Ignore r) {
    count_ignored(r);
    return false;
  };
  return std::visit(
      [&](const auto& m) -> bool {
        using M = std::decay_t<decltype(m)>;
        if constexpr (std::is_same_v<M, can::BoardInfoRequest>) {
          const bool bll = can::expected_board_type(m.board) == can::BoardType::bll;
          can::BoardInfoReply r;
          r.board = m.board;
          r.type = can::expected_board_type(m.board);
          r.fw_major = bll ? config_.fw_major_bll : config_.fw_major_4dc;
          r.fw_minor = bll ? config_.fw_minor_bll : config_.fw_minor_4dc;
          r.build = bll ? config_.build_bll : config_.build_4dc;
          out.push_back(can::encode(r));
          return true;
        } else if constexpr (std::is_same_v<M, can::PingRequest>) {
          out.push_back(can::encode(can::PingReply{m.board}));
          return true;
        } else if constexpr (std::is_same_v<M, can::GetControlMode>) {
          out.push_back(can::encode(can::ControlModeReply{m.to, axes_[joint_of(m.to)].mode}));
          return true;
        } else if constexpr (std::is_same_v<M, can::GetEncoderPosition>) {
          const int j = joint_of(m.to);
          out.push_back(can::encode(can::EncoderPositionReply{
              m.to, rad_to_ticks(plant.joint_position(j)), velocity_feedback_raw(plant.joint_velocity(j))}));
          return true;
        } else if constexpr (std::is_same_v<M, can::SetControlMode>) {
          const int j = joint_of(m.to);
          Axis& a = axes_[j];
          ControlMode wanted = m.mode;
          if (a.mode == ControlMode::hw_fault) {
            if (wanted != ControlMode::force_idle) return reject(Ignore::rejected);
            a.fault = 0;
          }
          if (wanted == ControlMode::force_idle) wanted = ControlMode::idle;  // forceIdle ends in idle
          if (wanted == ControlMode::hw_fault) return reject(Ignore::out_of_range);
          if (wanted == ControlMode::torque && !is_arm(j)) return reject(Ignore::rejected);  // kinematic hand
          if (wanted != a.mode) switch_mode(j, wanted, plant);
          return true;
        } else if constexpr (std::is_same_v<M, can::PositionMove>) {
          const int j = joint_of(m.to);
          Axis& a = axes_[j];
          if (a.mode != ControlMode::position) return reject(Ignore::wrong_mode);
          const double x1 = std::clamp(ticks_to_rad(m.position), a.min_pos, a.max_pos);
          double speed = std::abs(static_cast<double>(m.velocity)) * 0.1 * kDeg;  // 0.1 deg/s
          if (speed <= 0 || speed > a.max_vel) speed = a.max_vel;
          a.traj_x0 = a.setpoint;
          a.traj_x1 = x1;
          a.traj_t0 = now;
          a.traj_T = std::abs(x1 - a.setpoint) / speed;
          a.traj_active = a.traj_T > 0;
          if (!a.traj_active) a.setpoint = x1;
          a.target = x1;
          ++position_moves_;
          return true;
        } else if constexpr (std::is_same_v<M, can::VelocityMove>) {
          Axis& a = axes_[joint_of(m.to)];
          if (a.mode != ControlMode::velocity) return reject(Ignore::wrong_mode);
          a.vel_set =
              std::clamp(ticks_per_s_to_rad(can::velocity_move_from_raw(m.velocity)), -a.max_vel, a.max_vel);
          a.acc = std::abs(
              ticks_per_s_to_rad(can::acceleration_move_from_raw(std::max<std::int16_t>(m.acceleration, 1))));
          a.last_vel_cmd = now;
          return true;
        } else if constexpr (std::is_same_v<M, can::SetDesiredTorque>) {
          const int j = joint_of(m.to);
          if (!is_arm(j)) return reject(Ignore::rejected);
          Axis& a = axes_[j];
          a.torque_ref = std::clamp(can::torque_from_raw(j, m.torque), -config_.torque_max_nm[j],
                                    config_.torque_max_nm[j]);
          return true;
        } else if constexpr (std::is_same_v<M, can::StopTrajectory>) {
          const int j = joint_of(m.to);
          Axis& a = axes_[j];
          // Position mode: stop where the profile is now; velocity mode: ramp the reference down to zero.
          if (a.mode == ControlMode::position) {
            a.traj_active = false;
            a.vel_ref = 0;
            a.target = a.setpoint;
          } else if (a.mode == ControlMode::velocity) {
            a.vel_set = 0;
          }
          return true;
        } else if constexpr (std::is_same_v<M, can::SetMinPosition> ||
                             std::is_same_v<M, can::SetMaxPosition>) {
          const int j = joint_of(m.to);
          Axis& a = axes_[j];
          const double v = std::clamp(ticks_to_rad(m.position), config_.lower_rad[j], config_.upper_rad[j]);
          if constexpr (std::is_same_v<M, can::SetMinPosition>) {
            if (v > a.max_pos) return reject(Ignore::out_of_range);
            a.min_pos = v;
          } else {
            if (v < a.min_pos) return reject(Ignore::out_of_range);
            a.max_pos = v;
          }
          if (a.traj_active) a.traj_x1 = std::clamp(a.traj_x1, a.min_pos, a.max_pos);
          return true;
        } else if constexpr (std::is_same_v<M, can::SetMaxVelocity>) {
          Axis& a = axes_[joint_of(m.to)];
          if (m.deg_per_s <= 0) return reject(Ignore::out_of_range);
          a.max_vel = m.deg_per_s * kDeg;
          return true;
        } else if constexpr (std::is_same_v<M, can::SetBcastPolicy>) {
          boards_[m.to.board - 1].mask = m.mask;
          return true;
        } else if constexpr (std::is_same_v<M, can::SetVelTimeout>) {
          if (m.ms <= 0) return reject(Ignore::out_of_range);
          axes_[joint_of(m.to)].vel_timeout = m.ms * 1e-3;
          return true;
        } else {
          return reject(Ignore::not_for_boards);
        }
      },
      msg);
}

void Boards::step(Plant& plant, double now, double dt) {
  constexpr double kEps = 1e-9;
  for (int j = 0; j < kJointCount; ++j) {
    Axis& a = axes_[j];
    const double q = plant.joint_position(j);
    const double qd = plant.joint_velocity(j);
    bool servo = false;
    switch (a.mode) {
      case ControlMode::position: {
        servo = true;
        if (a.traj_active) {
          const double s = (now + dt - a.traj_t0) / a.traj_T;
          a.setpoint = a.traj_x0 + (a.traj_x1 - a.traj_x0) * min_jerk(s);
          a.vel_ref = (a.traj_x1 - a.traj_x0) / a.traj_T * min_jerk_rate(s);
          if (s >= 1) {
            a.traj_active = false;
            a.setpoint = a.traj_x1;
            a.vel_ref = 0;
          }
        } else {
          a.vel_ref = 0;
        }
        break;
      }
      case ControlMode::velocity: {
        servo = true;
        // Watchdog: no VELOCITY_MOVE for vel_timeout -> references zeroed, hold where the joint is.
        if ((a.vel_set != 0 || a.vel_ref != 0) && now + dt - a.last_vel_cmd >= a.vel_timeout - kEps) {
          a.vel_set = a.vel_ref = 0;
          a.setpoint = std::clamp(q, a.min_pos, a.max_pos);
        }
        const double dv = a.acc * dt;
        a.vel_ref += std::clamp(a.vel_set - a.vel_ref, -dv, dv);
        a.vel_ref = std::clamp(a.vel_ref, -a.max_vel, a.max_vel);
        // Never run the setpoint past a soft limit: brake at the acceleration limit, stop at the limit.
        const double brake = std::max(a.acc, 1e-6);
        if (a.vel_ref > 0)
          a.vel_ref = std::min(a.vel_ref, std::sqrt(2 * brake * std::max(a.max_pos - a.setpoint, 0.0)));
        if (a.vel_ref < 0)
          a.vel_ref = std::max(a.vel_ref, -std::sqrt(2 * brake * std::max(a.setpoint - a.min_pos, 0.0)));
        a.setpoint += a.vel_ref * dt;
        if (a.setpoint >= a.max_pos) {
          a.setpoint = a.max_pos;
          if (a.vel_ref > 0) a.vel_ref = 0;
        } else if (a.setpoint <= a.min_pos) {
          a.setpoint = a.min_pos;
          if (a.vel_ref < 0) a.vel_ref = 0;
        }
        break;
      }
      case ControlMode::torque:
      case ControlMode::idle:
      case ControlMode::force_idle:
      case ControlMode::hw_fault:
      default:  // report-only modes: never entered (SET_CONTROL_MODE refuses them), treated as idle
        a.setpoint = q;
        a.vel_ref = 0;
        break;
    }

    if (!is_arm(j)) {
      if (servo) plant.set_hand_joint(j, a.setpoint);
      a.torque_out = 0;
      continue;
    }
    const double tmax = config_.torque_max_nm[j];
    double u = 0;
    if (servo) {
      const AxisGains& g = config_.gains[j];
      const double e = a.setpoint - q;
      const double integral_before = a.integral;
      a.integral += e * dt;
      if (g.ki > 0) a.integral = std::clamp(a.integral, -g.i_max / g.ki, g.i_max / g.ki);
      const double raw = g.kp * e + g.kd * (a.vel_ref - qd) + g.ki * a.integral;
      u = std::clamp(raw, -tmax, tmax);
      if (u != raw && (raw > 0) == (e > 0)) a.integral = integral_before;  // anti-windup
    } else if (a.mode == ControlMode::torque) {
      u = std::clamp(a.torque_ref, -tmax, tmax);
      if ((q >= a.max_pos && u > 0) || (q <= a.min_pos && u < 0))
        u = 0;  // soft limits hold in torque mode too
    }
    u = motor_limited(u, qd, j);
    a.torque_out = u;
    plant.apply_torque(j, u);
  }
}

double Boards::motor_limited(double torque, double joint_velocity, int joint) const {
  const double w0 = config_.no_load_speed_rad_s[joint];
  if (!(w0 > 0)) return torque;
  const double stall = config_.stall_torque_nm[joint];
  // Full PWM either way: hi > lo always (by 2 x stall); beyond the no-load speed the motor can only brake.
  const double hi = stall * (1 - joint_velocity / w0);
  const double lo = -stall * (1 + joint_velocity / w0);
  return std::clamp(torque, lo, hi);
}

can::StatusFrame Boards::status_of(std::uint8_t board) const {
  can::StatusFrame s;
  s.board = board;
  for (std::uint8_t ax = 0; ax < 2; ++ax) {
    const Axis& a = axes_[can::joint_of(board, ax)];
    s.axis[ax].fault = a.fault;
    s.axis[ax].mode = a.mode;
  }
  s.can_status = can_status_;
  s.tx_errors = (can_status_ & kCanStatusBusOff) != 0 ? 255 : 0;
  return s;
}

void Boards::emit_periodic(const Plant& plant, double now, std::vector<Frame>& out) {
  for (std::uint8_t board = can::kFirstBoard; board <= can::kLastBoard; ++board) {
    Board& b = boards_[board - 1];
    const int j0 = can::joint_of(board, 0);
    const double period = now - b.last_report_time;
    double vel[2], acc[2];
    for (int ax = 0; ax < 2; ++ax) {
      Axis& a = axes_[j0 + ax];
      vel[ax] = plant.joint_velocity(j0 + ax);
      acc[ax] = period > 0 ? (vel[ax] - a.last_report_vel) / period : 0.0;
      a.last_report_vel = vel[ax];
    }
    b.last_report_time = now;
    if (b.muted) continue;
    if ((b.mask & can::bcast_bit(can::PeriodicType::position)) != 0) {
      can::PositionFrame p;
      p.board = board;
      for (int ax = 0; ax < 2; ++ax) p.position[ax] = rad_to_ticks(plant.joint_position(j0 + ax));
      out.push_back(can::encode(p));
    }
    if ((b.mask & can::bcast_bit(can::PeriodicType::velocity)) != 0) {
      can::VelocityFrame v;
      v.board = board;
      for (int ax = 0; ax < 2; ++ax) {
        v.velocity[ax] = velocity_feedback_raw(vel[ax]);
        v.acceleration[ax] = velocity_feedback_raw(acc[ax]);  // same scale, ticks/s^2
      }
      out.push_back(can::encode(v));
    }
    if ((b.mask & can::bcast_bit(can::PeriodicType::torque)) != 0) {
      can::TorqueFrame t;
      t.board = board;
      for (int ax = 0; ax < 2; ++ax) {
        const int j = j0 + ax;
        t.torque[ax] = j < 8 ? can::torque_raw(j, axes_[j].torque_out) : 0;
      }
      out.push_back(can::encode(t));
    }
    if ((b.mask & can::bcast_bit(can::PeriodicType::status)) != 0) {
      const can::StatusFrame s = status_of(board);
      if (!b.status_sent || !(s == b.last_status) ||
          now - b.last_status_time >= config_.status_period_s - 1e-9) {
        out.push_back(can::encode(s));
        b.status_sent = true;
        b.last_status = s;
        b.last_status_time = now;
      }
    }
  }
}

void Boards::emit_status(double now, std::vector<Frame>& out) {
  for (std::uint8_t board = can::kFirstBoard; board <= can::kLastBoard; ++board) {
    Board& b = boards_[board - 1];
    if (b.muted) continue;
    b.last_status = status_of(board);
    b.status_sent = true;
    b.last_status_time = now;
    out.push_back(can::encode(b.last_status));
  }
}

}  // namespace lancio::sim
