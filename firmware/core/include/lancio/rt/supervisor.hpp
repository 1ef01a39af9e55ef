#pragma once
// Supervisor (docs/design.md "Safety"): joint soft limits, command limits, the Cartesian safety zone
// (measured and predicted), board silence, CAN error frames / bus-off / interface down, another bus master,
// board faults, tracker silence, implausible readings that persist, model deviation. The first fault latches
// with a reason code and text; the controller reacts in the same tick (zero velocity to velocity-mode joints,
// hold position) and refuses plans until reset(). Every check is real-time safe.
#include <array>
#include <cstdint>

#include "lancio/common/error.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/common/rt_config.hpp"
#include "lancio/rt/board_manager.hpp"
#include "lancio/rt/mailbox.hpp"

namespace lancio::rt {

struct Fault {
  FaultCode code = FaultCode::none;
  char reason[96] = {};
  std::uint64_t tick = 0;
};

class Supervisor {
 public:
  // Configure time.
  void configure(const RtConfig& config) {
    config_ = config;
    allowed_min_deg_ = config.soft_min_deg;
    allowed_max_deg_ = config.soft_max_deg;
  }

  bool faulted() const { return fault_.code != FaultCode::none; }
  const Fault& fault() const { return fault_; }
  std::uint64_t later_faults() const {
    return later_faults_;
  }  // violations seen after the first, while latched

  // Real-time safe. Latches `code` with a printf-style reason; the first fault wins (later ones are counted).
  // Returns true if this call latched.
  bool latch(FaultCode code, std::uint64_t tick, const char* fmt, ...) __attribute__((format(printf, 4, 5)));
  // Real-time safe. Clears the latched fault.
  void reset() { fault_ = {}; }
  // Real-time safe. Called with reset(): a joint the fault left outside its soft limits (a joint that faulted
  // at speed stops a little past its limit) but inside its stops (robot::kHardwareMin/MaxDeg, plus
  // kRecoveryToleranceDeg) may stay out there while no plan executes, as long as it moves no further out;
  // the bound follows it back in. The next plan's setup move (a position move to the setup posture, inside
  // the limits) brings it back, so a joint_limit fault does not lock the arm out. A joint outside its stops
  // stays a fault after reset: that reading is wrong, or the arm is.
  void begin_recovery(const BoardManager& boards);
  // The reading noise a recovering joint is allowed beyond where it was (deg).
  static constexpr double kRecoveryToleranceDeg = 0.5;

  // The checks: each returns true when everything is fine, else latches and returns false. Real-time safe.

  // Joint soft limits of the arm (measured), board STATUS faults (hwFault or fault bits, board-reported
  // bus-off), and board silence (no POSITION frame for config.silence_ticks ticks). While `executing` (a
  // plan's steps), the soft limits exactly; otherwise a joint being recovered (begin_recovery) is held to its
  // bound.
  bool check_boards(const BoardManager& boards, std::uint64_t tick, bool executing = true);
  // CAN error frames, receive errors (interface down / missing, bus-off), frames of another bus master
  // (foreign_master), and tx_failures consecutive ticks of frames the bus would not queue (tx_error: the last
  // send error).
  bool check_bus(const BusEvents& events, int tx_failures, Errc tx_error, std::uint64_t tick);
  // Implausible readings that persist: config.implausible_readings in a row of one arm joint's position, of
  // the palm, or of a board's STATUS frames (BoardManager drops the single ones).
  bool check_readings(const BoardManager& boards, std::uint64_t tick);
  // The measured palm inside the safety zone (when the tracker has reported); with `need_tracker`, PALM
  // frames not older than config.tracker_silence_ticks.
  bool check_measured_palm(const BoardManager& boards, bool need_tracker, std::uint64_t tick);
  // This tick's commands inside the command limits (finite, |deg/s| or |Nm| per the joint's mode).
  bool check_commands(const robot::PerArmJoint<double>& commands,
                      const robot::PerArmJoint<plan::JointMode>& modes, std::uint64_t tick);
  // A predicted palm (`what`: "plan" or "model") inside the safety zone (NaN counts as outside).
  bool check_predicted(const std::array<double, 3>& palm, const char* what, std::uint64_t tick);
  // |measured - predicted| <= config.model_deviation_m (off when that is <= 0).
  bool check_deviation(const std::array<double, 3>& measured, const std::array<double, 3>& predicted,
                       std::uint64_t tick);

  // Real-time safe. Whether p is inside the configured safety zone.
  bool in_zone(const std::array<double, 3>& p) const;

 private:
  RtConfig config_{};
  Fault fault_{};
  // Where each arm joint may be now (deg): its soft limits, or wider while it is recovered after a reset.
  robot::PerArmJoint<double> allowed_min_deg_ = robot::kSoftMinDeg, allowed_max_deg_ = robot::kSoftMaxDeg;
  std::uint64_t later_faults_ = 0;
};

}  // namespace lancio::rt
