#pragma once
// Controller: lancio-rt's tick (firmware/README.md "One tick"): drain, supervise, handle the mailbox,
// execute, infer, transmit, record. Time and the bus are passed in; the app owns the clocks (realtime
// deadlines or lockstep; lancio/rt/clocks.hpp): nothing here reads one. Configuration apart from workspace:
// everything is sized at construction; configure() binds, tick() never allocates or resizes.
//
//   Controller c(bus, store, &mailbox, &telemetry, &can_log, {mono_ns, realtime_ns});  // big: static or heap
//   c.configure(config);                                         // configure time
//   if (!c.discover(why)) ...                                    // start-up: boards 1..8
//   c.begin(now);                                                // sends the board configuration
//   for (;;) { (void)c.tick(now); ... }                          // the loop
#include <array>
#include <cstdint>
#include <span>

#include "lancio/common/bus.hpp"
#include "lancio/common/error.hpp"
#include "lancio/common/inference.hpp"
#include "lancio/common/robot.hpp"
#include "lancio/common/rt_config.hpp"
#include "lancio/rt/board_manager.hpp"
#include "lancio/rt/can_log.hpp"
#include "lancio/rt/clocks.hpp"
#include "lancio/rt/compensator.hpp"
#include "lancio/rt/mailbox.hpp"
#include "lancio/rt/plan_executor.hpp"
#include "lancio/rt/supervisor.hpp"
#include "lancio/rt/telemetry.hpp"

namespace lancio::rt {

class Controller {
 public:
  // mailbox, telemetry and can_log may be null (no server, no telemetry, no CAN log). clocks: the caller's
  // (the core reads no clock): discovery's deadlines, the CAN log's stamps.
  Controller(can::Bus& bus, PlanStore& plans, Mailbox* mailbox, TelemetryRing* telemetry, CanLogRing* can_log,
             const Clocks& clocks);

  // Configure time.
  void configure(const RtConfig& config);
  const RtConfig& config() const { return config_; }

  // Start-up, not real-time (waits for replies). See BoardManager::discover. State discovering during the
  // call.
  Status discover(std::span<char> why);
  // Configure time. Sends every board its configuration (limits, velocity timeout, broadcast policy, position
  // mode); state configuring until every board streams POSITION and STATUS in position mode, then the move to
  // the setup posture, then ready. Errors: the bus refused the frames.
  [[nodiscard]] Status begin(std::int64_t now_ns);

  // Real-time safe. One tick at loop time now_ns (the app's clock; only recorded). Never blocks.
  // Returns the bus send error of this tick, if any (the supervisor already acts on it).
  [[nodiscard]] Status tick(std::int64_t now_ns, bool overrun = false);

  // Real-time safe. Receives pending frames between ticks (lockstep: while waiting for TICK_DONE).
  void drain() { boards_.drain(bus_, can_log_); }
  // Real-time safe. Handles one request as the mailbox's would be, on the loop thread between ticks (the
  // app's
  // --plan path and tests). Upload expects the store's staged slot filled, prepared (prepare_upload) and
  // posted: it checks the controller's state and swaps the slot in (O(1)), or refuses with the slot's
  // refusal.
  Response handle(const Request& request);
  // Real-time safe. Latches a fault from outside the tick (the app: lockstep timeout); reacts in the next
  // tick.
  void latch_fault(FaultCode code, const char* reason);
  // Real-time safe. Safe stop (SIGINT/SIGTERM): zero velocity, hold position, state stopped. Sends at once.
  [[nodiscard]] Status safe_stop();
  // Real-time safe. Deadlines the app missed (reported in status).
  void add_overruns(std::uint64_t n) { overruns_ += n; }

  // Real-time safe accessors.
  State state() const { return state_; }
  Phase phase() const { return executor_.phase(); }
  std::uint64_t ticks() const { return tick_; }
  const Supervisor& supervisor() const { return supervisor_; }
  const BoardManager& boards() const { return boards_; }
  const PlanExecutor& executor() const { return executor_; }
  // Whether the running (or last started) plan is corrected online (Compensator): the plan may be corrected,
  // its model is in the loop and [compensation] is enabled.
  bool compensating() const { return compensating_; }
  // The correction of the last plan step sent.
  const CorrectionStep& last_correction() const { return last_correction_; }
  std::uint64_t overruns() const { return overruns_; }
  bool hand_opened() const { return hand_opened_; }
  // Ticks whose plan ended (the tick the hold went out), 0 if none since the last start.
  std::uint64_t plan_done_tick() const { return plan_done_tick_; }
  void fill_status(StatusReport& out) const;

 private:
  void respond_refused(Response& r, const char* fmt, ...) __attribute__((format(printf, 3, 4)));
  Response handle_upload(const Request& request);
  void abort_plan();  // running: hold where the arm is (state holding); otherwise nothing
  Status transmit();
  void record(std::int64_t now_ns, bool overrun, const ExecStep& step, const CorrectionStep& correction,
              bool latched_now);
  // The correction of plan step `step` (its commands in `commands`), when the plan is corrected.
  CorrectionStep compensate(int step, robot::PerArmJoint<double>& commands) const;
  bool boards_streaming() const;
  // The active plan's model in the loop (bound by prepare_upload before the plan was accepted).
  bool predictor_ready() const { return plans_.has_active() && plans_.active().has_model; }
  model::Predictor& predictor() { return plans_.active_mutable().predictor; }

  can::Bus& bus_;
  PlanStore& plans_;
  Mailbox* mailbox_;
  TelemetryRing* telemetry_;
  CanLogRing* can_log_;
  Clocks clocks_;

  RtConfig config_{};
  BoardManager boards_;
  Supervisor supervisor_;
  PlanExecutor executor_;
  Compensator compensator_;
  bool compensating_ = false;
  CorrectionStep last_correction_{};
  // The palm the correction steers the next reading to: what the deviation check compares the measured palm
  // with while the plan is corrected.
  bool next_reference_valid_ = false;
  std::array<double, 3> next_reference_{};
  TxBuffer tx_;

  State state_ = State::boot;
  bool after_reset_ = false;
  bool latched_outside_tick_ = false;  // latch_fault() since the last tick (its telemetry record says so)
  std::uint64_t tick_ = 0;
  std::uint64_t configure_tick_ = 0;
  std::int64_t start_ns_ = 0;
  std::uint64_t overruns_ = 0;
  int tx_failures_ = 0;
  Errc last_tx_error_ = Errc::ok;
  bool hand_opened_ = false;
  std::uint64_t plan_done_tick_ = 0;
  // Predictions made last tick for the palm measured this tick.
  bool model_palm_valid_ = false, plan_palm_valid_ = false;
  std::array<double, 3> model_palm_{}, plan_palm_{};
  std::array<double, 3> last_model_palm_{};  // the newest model output (status)
  robot::PerArmJoint<double> last_commands_{};
  std::uint64_t dropped_recorded_ = 0;  // implausible readings dropped as of the last telemetry record
  robot::PerArmJoint<plan::JointMode> modes_{};
};

}  // namespace lancio::rt
