#include "lancio/rt/supervisor.hpp"

#include <linux/can/error.h>

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>

namespace lancio::rt {

namespace {
// The error classes and controller bits of a CAN error frame are the kernel's (linux/can/error.h); the
// boards' STATUS can_status bits below are the iCub protocol's.
constexpr std::uint32_t kErrTxTimeout = CAN_ERR_TX_TIMEOUT, kErrCtrl = CAN_ERR_CRTL, kErrProt = CAN_ERR_PROT,
                        kErrTrx = CAN_ERR_TRX, kErrNoAck = CAN_ERR_ACK, kErrBusOff = CAN_ERR_BUSOFF,
                        kErrBusError = CAN_ERR_BUSERROR;
constexpr std::uint8_t kCtrlRxOverflow = CAN_ERR_CRTL_RX_OVERFLOW, kCtrlTxOverflow = CAN_ERR_CRTL_TX_OVERFLOW,
                       kCtrlRxWarning = CAN_ERR_CRTL_RX_WARNING, kCtrlTxWarning = CAN_ERR_CRTL_TX_WARNING,
                       kCtrlRxPassive = CAN_ERR_CRTL_RX_PASSIVE, kCtrlTxPassive = CAN_ERR_CRTL_TX_PASSIVE;
constexpr std::uint8_t kBoardCanWarning = 0x01, kBoardCanPassive = 0x02,
                       kBoardCanBusOff = 0x04;  // STATUS can_status
}  // namespace

bool Supervisor::latch(FaultCode code, std::uint64_t tick, const char* fmt, ...) {
  if (faulted()) {
    ++later_faults_;
    return false;
  }
  fault_.code = code;
  fault_.tick = tick;
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(fault_.reason, sizeof fault_.reason, fmt, args);
  va_end(args);
  return true;
}

bool Supervisor::in_zone(const std::array<double, 3>& p) const {
  // Written so that NaN is outside.
  return p[0] >= config_.zone_x_min && p[0] <= config_.zone_x_max && p[1] >= config_.zone_y_min &&
         p[1] <= config_.zone_y_max && p[2] >= config_.zone_z_min && p[2] <= config_.zone_z_max;
}

void Supervisor::begin_recovery(const BoardManager& boards) {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const auto i = static_cast<std::size_t>(j);
    allowed_min_deg_[i] = config_.soft_min_deg[i];
    allowed_max_deg_[i] = config_.soft_max_deg[i];
    const JointState& js = boards.joint(j);
    if (!js.position_known) continue;
    const double q = js.position_deg;
    if (q > config_.soft_max_deg[i] && q <= robot::kHardwareMaxDeg[i] + kRecoveryToleranceDeg)
      allowed_max_deg_[i] = q + kRecoveryToleranceDeg;
    if (q < config_.soft_min_deg[i] && q >= robot::kHardwareMinDeg[i] - kRecoveryToleranceDeg)
      allowed_min_deg_[i] = q - kRecoveryToleranceDeg;
  }
}

bool Supervisor::check_boards(const BoardManager& boards, std::uint64_t tick, bool executing) {
  bool ok = true;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const auto i = static_cast<std::size_t>(j);
    const JointState& js = boards.joint(j);
    if (!js.position_known) continue;
    const double q = js.position_deg;
    if (executing) {  // a plan's steps: the soft limits, and any recovery is over
      allowed_min_deg_[i] = config_.soft_min_deg[i];
      allowed_max_deg_[i] = config_.soft_max_deg[i];
    } else {  // a recovering joint's bound follows it back in, never out
      allowed_max_deg_[i] =
          std::max(config_.soft_max_deg[i], std::min(allowed_max_deg_[i], q + kRecoveryToleranceDeg));
      allowed_min_deg_[i] =
          std::min(config_.soft_min_deg[i], std::max(allowed_min_deg_[i], q - kRecoveryToleranceDeg));
    }
    if (q < allowed_min_deg_[i] || q > allowed_max_deg_[i]) {
      const bool recovering =
          allowed_min_deg_[i] < config_.soft_min_deg[i] || allowed_max_deg_[i] > config_.soft_max_deg[i];
      if (recovering)
        latch(FaultCode::joint_limit, tick,
              "joint %d at %.2f deg moved further outside its soft limits [%.1f, %.1f] while recovering", j,
              q, config_.soft_min_deg[i], config_.soft_max_deg[i]);
      else
        latch(FaultCode::joint_limit, tick, "joint %d at %.2f deg, outside its soft limits [%.1f, %.1f]", j,
              q, config_.soft_min_deg[i], config_.soft_max_deg[i]);
      ok = false;
    }
  }
  for (int j = 0; j < can::kAllJoints; ++j) {
    const JointState& js = boards.joint(j);
    if (js.status_known && (js.mode == can::ControlMode::hw_fault || js.fault != 0)) {
      latch(FaultCode::board_fault, tick, "board %u axis %u (joint %d) reports %s (fault bits 0x%02x)",
            can::board_of_joint(j), can::axis_of_joint(j), j,
            js.mode == can::ControlMode::hw_fault ? "hwFault" : "a fault", js.fault);
      ok = false;
    }
  }
  for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
    const BoardState& bs = boards.board(b);
    if (bs.status_seen && (bs.can_status & kBoardCanBusOff)) {
      latch(FaultCode::bus_off, tick, "board %u reports its CAN controller bus-off", b);
      ok = false;
    } else if (bs.status_seen && (bs.can_status & kBoardCanPassive)) {
      latch(FaultCode::can_error, tick, "board %u reports its CAN controller error-passive", b);
      ok = false;
    } else if (config_.fault_on_error_warning && bs.status_seen && (bs.can_status & kBoardCanWarning)) {
      latch(FaultCode::can_error, tick, "board %u reports CAN error-warning", b);
      ok = false;
    }
    if (tick >= bs.last_position_tick &&
        tick - bs.last_position_tick >= static_cast<std::uint64_t>(config_.silence_ticks)) {
      // A board that reports bus-off in a STATUS and then falls silent confirms it by its silence.
      if (boards.reported_bus_off(b))
        latch(FaultCode::bus_off, tick,
              "board %u reported its CAN controller bus-off, then no POSITION for %llu ticks", b,
              static_cast<unsigned long long>(tick - bs.last_position_tick));
      else
        latch(FaultCode::board_silent, tick, "board %u (joints %d-%d) sent no POSITION frame for %llu ticks",
              b, can::joint_of(b, 0), can::joint_of(b, 1),
              static_cast<unsigned long long>(tick - bs.last_position_tick));
      ok = false;
    }
  }
  return ok;
}

bool Supervisor::check_bus(const BusEvents& e, int tx_failures, Errc tx_error, std::uint64_t tick) {
  bool ok = true;
  auto rx_fault = [&](Errc err, const char* where) {
    if (err == Errc::ok || err == Errc::would_block) return;
    const FaultCode code = err == Errc::bus_off ? FaultCode::bus_off
                           : err == Errc::interface_down || err == Errc::interface_missing
                               ? FaultCode::interface_down
                               : FaultCode::can_error;
    latch(code, tick, "CAN %s failed: %s", where, std::string_view(to_string(err)).data());
    ok = false;
  };
  rx_fault(e.receive_error, "receive");
  if (e.foreign_frames > 0) {
    char what[64];
    describe_master_frame(e.foreign_frame, what);
    latch(FaultCode::foreign_master, tick, "another bus master: received %s, %u such frame(s)", what,
          e.foreign_frames);
    ok = false;
  }
  if (e.error_frames > 0) {
    const std::uint32_t c = e.error_classes;
    const std::uint8_t ctrl = e.error_ctrl;
    const bool passive =
        (c & kErrCtrl) && (ctrl & (kCtrlRxPassive | kCtrlTxPassive | kCtrlRxOverflow | kCtrlTxOverflow));
    const bool warning = (c & kErrCtrl) && (ctrl & (kCtrlRxWarning | kCtrlTxWarning));
    if (c & kErrBusOff) {
      latch(FaultCode::bus_off, tick, "CAN controller bus-off (error frame)");
      ok = false;
    } else if ((c & (kErrTxTimeout | kErrProt | kErrTrx | kErrNoAck | kErrBusError)) || passive ||
               (warning && config_.fault_on_error_warning)) {
      latch(FaultCode::can_error, tick, "CAN error frame(s): %u, classes 0x%03x, controller 0x%02x",
            e.error_frames, static_cast<unsigned>(c), ctrl);
      ok = false;
    }
  }
  if (tx_failures >= config_.tx_fail_ticks) {
    if (tx_error == Errc::interface_down || tx_error == Errc::interface_missing ||
        tx_error == Errc::bus_off) {
      rx_fault(tx_error, "send");
    } else {
      latch(FaultCode::can_error, tick, "CAN send: frames not queued for %d ticks (%s)", tx_failures,
            std::string_view(to_string(tx_error)).data());
      ok = false;
    }
  }
  return ok;
}

bool Supervisor::check_readings(const BoardManager& boards, std::uint64_t tick) {
  const int n = config_.implausible_readings;
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const JointState& js = boards.joint(j);
    if (js.implausible_streak < n) continue;
    latch(FaultCode::implausible_reading, tick,
          "joint %d: %d implausible positions in a row (%.1f deg, last plausible %.1f)", j,
          js.implausible_streak, js.implausible_deg, js.position_deg);
    return false;
  }
  if (boards.palm_implausible_streak() >= n) {
    const auto& p = boards.palm_implausible();
    latch(FaultCode::implausible_reading, tick, "PALM: %d implausible jumps in a row (to %.3f, %.3f, %.3f m)",
          boards.palm_implausible_streak(), p[0], p[1], p[2]);
    return false;
  }
  for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
    const int streak = boards.board(b).status_streak;
    if (streak < n) continue;
    latch(FaultCode::implausible_reading, tick,
          "board %u: %d STATUS frames in a row contradicted by the next", b, streak);
    return false;
  }
  return true;
}

bool Supervisor::check_measured_palm(const BoardManager& boards, bool need_tracker, std::uint64_t tick) {
  if (boards.palm_valid() && !in_zone(boards.palm())) {
    const auto& p = boards.palm();
    latch(FaultCode::safety_zone_measured, tick,
          "measured palm (%.4f, %.4f, %.4f) m outside the safety zone (Y %.2f..%.2f)", p[0], p[1], p[2],
          config_.zone_y_min, config_.zone_y_max);
    return false;
  }
  if (need_tracker && config_.require_tracker) {
    const std::uint64_t age = tick >= boards.last_palm_tick() ? tick - boards.last_palm_tick() : 0;
    if (!boards.palm_valid() || age >= static_cast<std::uint64_t>(config_.tracker_silence_ticks)) {
      latch(FaultCode::tracker_silent, tick, "no PALM frame from the tracker for %llu ticks",
            static_cast<unsigned long long>(age));
      return false;
    }
  }
  return true;
}

bool Supervisor::check_commands(const robot::PerArmJoint<double>& commands,
                                const robot::PerArmJoint<plan::JointMode>& modes, std::uint64_t tick) {
  for (int j = 0; j < robot::kArmJoints; ++j) {
    const bool torque = modes[j] == plan::JointMode::torque;
    const double bound = torque ? config_.max_torque_nm[j] : config_.max_velocity_deg_s[j];
    if (!(std::fabs(commands[j]) <= bound)) {
      latch(FaultCode::command_limit, tick, "joint %d command %.3f %s beyond the limit %.3f", j, commands[j],
            torque ? "Nm" : "deg/s", bound);
      return false;
    }
  }
  return true;
}

bool Supervisor::check_predicted(const std::array<double, 3>& p, const char* what, std::uint64_t tick) {
  if (in_zone(p)) return true;
  latch(FaultCode::safety_zone_predicted, tick,
        "%s-predicted palm (%.4f, %.4f, %.4f) m outside the safety zone", what, p[0], p[1], p[2]);
  return false;
}

bool Supervisor::check_deviation(const std::array<double, 3>& m, const std::array<double, 3>& p,
                                 std::uint64_t tick) {
  if (config_.model_deviation_m <= 0) return true;
  const double d = std::sqrt((m[0] - p[0]) * (m[0] - p[0]) + (m[1] - p[1]) * (m[1] - p[1]) +
                             (m[2] - p[2]) * (m[2] - p[2]));
  if (d <= config_.model_deviation_m) return true;
  latch(FaultCode::model_deviation, tick, "|measured - predicted palm| = %.4f m beyond %.4f m", d,
        config_.model_deviation_m);
  return false;
}

}  // namespace lancio::rt
