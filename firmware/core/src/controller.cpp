#include "lancio/rt/controller.hpp"

#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <limits>

namespace lancio::rt {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}  // namespace

Controller::Controller(can::Bus& bus, PlanStore& plans, Mailbox* mailbox, TelemetryRing* telemetry,
                       CanLogRing* can_log, const Clocks& clocks)
    : bus_(bus), plans_(plans), mailbox_(mailbox), telemetry_(telemetry), can_log_(can_log), clocks_(clocks) {
  boards_.set_clocks(clocks);
}

void Controller::configure(const RtConfig& config) {
  config_ = config;
  boards_.configure(config);
  supervisor_.configure(config);
  executor_.configure(config);
  compensator_.configure(config);
  modes_.fill(plan::JointMode::velocity);
}

Status Controller::discover(std::span<char> why) {
  state_ = State::discovering;
  const Status s = boards_.discover(bus_, why, can_log_);
  if (!s) {
    state_ = State::fault;
    (void)supervisor_.latch(boards_.foreign_master_seen() ? FaultCode::foreign_master : FaultCode::discovery,
                            tick_, "%s", why.data());
  }
  return s;
}

Status Controller::begin(std::int64_t now_ns) {
  start_ns_ = now_ns;
  tx_.clear();
  boards_.append_configuration(tx_);
  executor_.configured(tick_);
  state_ = State::configuring;
  after_reset_ = false;
  configure_tick_ = tick_;
  boards_.set_stamp_tick(tick_ + 1);
  return transmit();
}

bool Controller::boards_streaming() const {
  for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
    const BoardState& bs = boards_.board(b);
    if (!bs.position_seen || bs.last_position_tick <= configure_tick_ || !bs.status_seen) return false;
  }
  for (int j = 0; j < can::kAllJoints; ++j)
    if (boards_.joint(j).mode != can::ControlMode::position || !boards_.joint(j).position_known) return false;
  return true;
}

Status Controller::tick(std::int64_t now_ns, bool overrun) {
  ++tick_;
  tx_.clear();
  // 1. drain
  boards_.drain(bus_, can_log_);
  const BusEvents events = boards_.consume_events();
  const bool was_faulted = supervisor_.faulted();

  // 2. supervise what was measured
  (void)supervisor_.check_bus(events, tx_failures_, last_tx_error_, tick_);
  (void)supervisor_.check_readings(boards_, tick_);
  const bool supervising_boards =
      state_ != State::configuring && state_ != State::boot && state_ != State::discovering;
  const bool executing = state_ == State::running && executor_.phase() == Phase::execute;
  if (supervising_boards) (void)supervisor_.check_boards(boards_, tick_, executing);
  // The measured palm is held to the safety zone while a plan moves the arm. Not while holding or
  // configuring: an arm held just outside the zone after a zone fault must not re-latch it on every reset, or
  // it could never be brought back (the next plan's setup move, a position move to the known-safe setup
  // posture, does that).
  if (executing) (void)supervisor_.check_measured_palm(boards_, true, tick_);
  // While the plan is corrected, the measured palm is held to the reference the correction steers to (the
  // in-loop model then predicts the plan's own palm: it steps on the plan's commands).
  if (executing && compensating_ && next_reference_valid_ && boards_.palm_valid())
    (void)supervisor_.check_deviation(boards_.palm(), next_reference_, tick_);
  else if (executing && !compensating_ && model_palm_valid_ && boards_.palm_valid())
    (void)supervisor_.check_deviation(boards_.palm(), model_palm_, tick_);

  // 3. requests; an abort (its own path, never behind another request) after them, so it has the last word
  if (mailbox_ != nullptr) {
    Request req;
    if (mailbox_->poll(req)) mailbox_->respond(handle(req));
    if (mailbox_->poll_abort()) {
      abort_plan();
      StatusReport s;
      fill_status(s);
      mailbox_->respond_abort(s);
    }
  }

  // 4. execute, 5. infer (with the command and prediction checks before anything goes out)
  ExecStep step;
  CorrectionStep correction;
  std::array<double, 3> new_model_palm{kNaN, kNaN, kNaN};
  bool new_model_valid = false;
  if (!supervisor_.faulted()) {
    if (state_ == State::configuring) {
      if (executor_.phase() == Phase::none) {
        if (boards_streaming()) {
          boards_.refresh_seen(tick_);
          if (after_reset_) {
            state_ = State::holding;
          } else {
            executor_.start_setup(nullptr, boards_, tx_, tick_);
          }
        } else if (tick_ - configure_tick_ >
                   static_cast<std::uint64_t>(config_.steps_for(config_.configure_timeout_s))) {
          // Name the first board that is not streaming as expected.
          for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
            const BoardState& bs = boards_.board(b);
            const JointState& a0 = boards_.joint(can::joint_of(b, 0));
            const JointState& a1 = boards_.joint(can::joint_of(b, 1));
            if (!bs.position_seen || bs.last_position_tick <= configure_tick_) {
              (void)supervisor_.latch(FaultCode::configuration, tick_,
                                      "board %u sent no POSITION frame within %.1f s of its configuration", b,
                                      config_.configure_timeout_s);
              break;
            }
            if (!a0.position_known || !a1.position_known) {
              (void)supervisor_.latch(
                  FaultCode::configuration, tick_,
                  "board %u sent no plausible POSITION within %.1f s of its configuration", b,
                  config_.configure_timeout_s);
              break;
            }
            if (!bs.status_seen || a0.mode != can::ControlMode::position ||
                a1.mode != can::ControlMode::position) {
              (void)supervisor_.latch(
                  FaultCode::configuration, tick_,
                  "board %u did not report position mode on both axes within %.1f s (modes 0x%02x 0x%02x)", b,
                  config_.configure_timeout_s, static_cast<unsigned>(a0.mode),
                  static_cast<unsigned>(a1.mode));
              break;
            }
          }
        }
      } else {
        step = executor_.advance(boards_, tick_);
        if (step.timed_out)
          (void)supervisor_.latch(FaultCode::setup_timeout, tick_,
                                  "start-up move to the setup posture did not settle in %.1f s",
                                  config_.setup_timeout_s);
        else if (step.settled)
          state_ = State::ready;
      }
    } else if (state_ == State::running) {
      step = executor_.advance(boards_, tick_);
      if (step.timed_out) {
        (void)supervisor_.latch(FaultCode::setup_timeout, tick_,
                                "move to the setup posture did not settle in %.1f s",
                                config_.setup_timeout_s);
      } else if (step.settled && step.step == 0) {
        // The plan starts now: the in-loop model starts from the setup palm at rest.
        if (predictor_ready()) predictor().reset(config_.setup_palm, model::Command{});
        model_palm_valid_ = plan_palm_valid_ = next_reference_valid_ = false;
      }
      if (step.step >= 0 && !supervisor_.faulted()) {
        const plan::Plan& p = plans_.active().plan;
        // The corrected commands are what the supervisor checks and the boards get. While the plan is
        // corrected the in-loop model steps on the plan's own commands: it follows the plan's trajectory,
        // where the Jacobian is taken, and predicts the plan's palm; otherwise on what goes out.
        const robot::PerArmJoint<double> planned = step.commands;
        if (compensating_) correction = compensate(step.step, step.commands);
        (void)supervisor_.check_commands(step.commands, p.modes, tick_);
        (void)supervisor_.check_predicted(p.predicted_palm[step.step], "plan", tick_);
        if (predictor_ready()) {
          const model::Palm y = predictor().step(compensating_ ? planned : step.commands);
          new_model_palm = y;
          new_model_valid = true;
          last_model_palm_ = y;
          (void)supervisor_.check_predicted(y, "model", tick_);
        }
        if (!supervisor_.faulted()) {
          executor_.emit(step, tx_);
          last_commands_ = step.commands;
          last_correction_ = correction;
          if (step.hand_open) hand_opened_ = true;
        }
      } else if (step.done) {
        executor_.hold(boards_, tx_);
        state_ = State::holding;
        plan_done_tick_ = tick_;
      }
    }
  }

  if (!supervisor_.faulted() && state_ != State::boot && state_ != State::discovering &&
      state_ != State::stopped)
    executor_.resend(boards_, tx_, tick_);

  const bool latched_now = (supervisor_.faulted() && !was_faulted) || latched_outside_tick_;
  latched_outside_tick_ = false;
  if (supervisor_.faulted()) {
    if (state_ != State::stopped) state_ = State::fault;
    tx_.clear();  // nothing of this tick's plan goes out
    executor_.fault_reaction(boards_, tx_);
  }

  // 6. transmit
  const Status sent = transmit();

  // 7. record
  record(now_ns, overrun, step, correction, latched_now);
  if (step.step >= 0 && !supervisor_.faulted()) {
    model_palm_ = new_model_palm;
    model_palm_valid_ = new_model_valid;
    plan_palm_ = plans_.active().plan.predicted_palm[step.step];
    plan_palm_valid_ = true;
    next_reference_valid_ = compensating_;
    if (compensating_) next_reference_ = compensator_.reference(plans_.active().plan, step.step + 1);
  } else if (step.done || supervisor_.faulted()) {
    model_palm_valid_ = plan_palm_valid_ = next_reference_valid_ = false;
  }
  boards_.set_stamp_tick(tick_ + 1);
  return sent;
}

CorrectionStep Controller::compensate(int step, robot::PerArmJoint<double>& commands) const {
  // The palm the tracker measured now is the one the reference is for (the end of the previous step). A stale
  // reading (the tracker missed ticks) corrects nothing: the supervisor faults if the silence lasts.
  const plan::Plan& p = plans_.active().plan;
  const std::uint64_t age = tick_ >= boards_.last_palm_tick() ? tick_ - boards_.last_palm_tick() : 0;
  if (!boards_.palm_valid() || age > 2) {
    CorrectionStep none;
    none.active = true;
    none.reference = compensator_.reference(p, step);
    for (double& e : none.error_m) e = kNaN;
    return none;
  }
  robot::PerArmJoint<double> joints;
  for (int j = 0; j < robot::kArmJoints; ++j)
    joints[j] = boards_.joint(j).position_known ? boards_.joint(j).position_deg : kNaN;
  return compensator_.correct(p, step, plans_.active().predictor, boards_.palm(), joints, commands);
}

Status Controller::transmit() {
  if (tx_.size == 0) {
    tx_failures_ = 0;
    return {};
  }
  std::size_t done = 0;
  Errc err = Errc::ok;
  for (int attempt = 0; attempt < 2 && done < tx_.size; ++attempt) {  // one retry of what did not fit
    const auto r = bus_.send(std::span<const can::Frame>(tx_.frames.data() + done, tx_.size - done));
    if (!r.ok()) {
      err = r.error();
      break;
    }
    done += r.value();
  }
  if (can_log_ != nullptr) {
    const std::int64_t ts = clocks_.wall_ns();
    for (std::size_t i = 0; i < done; ++i) (void)can_log_->push({ts, tx_.frames[i], true, false});
  }
  // Sent (or given up on): a later transmit() in the same tick must not send these frames again (a request
  // handled mid-tick transmits its frames at once, then the tick transmits its own).
  const bool short_of = done < tx_.size || tx_.overflow > 0;
  tx_.clear();
  if (short_of) {
    ++tx_failures_;
    last_tx_error_ = err == Errc::ok ? Errc::would_block : err;
    // Interface gone: no point waiting for more ticks.
    if (err == Errc::interface_down || err == Errc::interface_missing || err == Errc::bus_off)
      tx_failures_ = config_.tx_fail_ticks;
    return last_tx_error_;
  }
  tx_failures_ = 0;
  return {};
}

void Controller::record(std::int64_t now_ns, bool overrun, const ExecStep& step,
                        const CorrectionStep& correction, bool latched_now) {
  if (telemetry_ == nullptr) return;
  TelemetryRecord r;
  r.tick = tick_;
  r.time_ns = now_ns - start_ns_;
  r.state = static_cast<std::uint8_t>(state_);
  r.phase = static_cast<std::uint8_t>(executor_.phase());
  r.fault = static_cast<std::uint16_t>(supervisor_.fault().code);
  const bool sent = step.step >= 0 && !supervisor_.faulted();
  r.plan_step = sent ? step.step : -1;
  std::uint32_t f = 0;
  if (sent && step.hand_open) f |= telemetry_flags::hand_open_sent;
  if (hand_opened_) f |= telemetry_flags::hand_opened;
  if (boards_.palm_valid()) f |= telemetry_flags::palm_valid;
  if (model_palm_valid_) f |= telemetry_flags::predicted_valid;
  if (plan_palm_valid_) f |= telemetry_flags::plan_palm_valid;
  if (boards_.ball_known()) f |= telemetry_flags::ball_known;
  if (overrun) f |= telemetry_flags::overrun;
  if (latched_now) f |= telemetry_flags::fault_latched;
  if (sent) f |= telemetry_flags::commands_sent;
  if (sent && correction.active) f |= telemetry_flags::corrected;
  if (sent && correction.limited) f |= telemetry_flags::correction_limited;
  const PlausibilityCounts& pc = boards_.plausibility();
  const std::uint64_t dropped = pc.implausible_joint + pc.implausible_palm + pc.unconfirmed_status;
  if (dropped != dropped_recorded_) f |= telemetry_flags::reading_dropped;
  dropped_recorded_ = dropped;
  r.flags = f;
  r.ball_state = static_cast<std::uint8_t>(boards_.ball_state());
  for (int j = 0; j < robot::kArmJoints; ++j) {
    r.commands[j] = sent ? step.commands[j] : 0.0;
    r.correction[j] = sent && correction.active ? correction.delta_deg_s[j] : kNaN;
    r.joint_deg[j] = boards_.joint(j).position_known ? boards_.joint(j).position_deg : kNaN;
  }
  for (int a = 0; a < 3; ++a) r.reference[a] = sent && correction.active ? correction.reference[a] : kNaN;

  for (int a = 0; a < 3; ++a) {
    r.measured_palm[a] = boards_.palm_valid() ? boards_.palm()[a] : kNaN;
    r.predicted_palm[a] = model_palm_valid_ ? model_palm_[a] : kNaN;
    r.plan_palm[a] = plan_palm_valid_ ? plan_palm_[a] : kNaN;
    r.ball[a] = boards_.ball_known() ? boards_.ball()[a] : kNaN;
  }
  (void)telemetry_->push(r);
}

void Controller::respond_refused(Response& r, const char* fmt, ...) {
  r.accepted = false;
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(r.reason, sizeof r.reason, fmt, args);
  va_end(args);
}

Response Controller::handle_upload(const Request& request) {
  Response r;
  r.id = request.id;
  if (!plans_.staged_posted()) {
    respond_refused(r, "upload: no plan staged (the server must fill the staged slot first)");
    return r;
  }
  const LoadedPlan& staged = plans_.staged();
  if (supervisor_.faulted()) {
    respond_refused(r, "plan refused, reset first: fault latched (%s: %s)",
                    std::string_view(to_string(supervisor_.fault().code)).data(), supervisor_.fault().reason);
  } else if (state_ != State::ready && state_ != State::holding) {
    respond_refused(r, "plan refused: controller is %s (plans are accepted when ready or holding)",
                    std::string_view(to_string(state_)).data());
  } else if (!staged.prepared) {
    respond_refused(r,
                    "upload: the staged plan was not prepared (prepare_upload) by whoever filled the slot");
  } else if (staged.refusal[0] != '\0') {
    respond_refused(r, "%s", staged.refusal);
  } else {
    plans_.accept_staged();  // O(1): the prepared slot (plan, model, bound predictor) becomes the active one
    r.accepted = true;
    fill_status(r.status);
    return r;
  }
  plans_.reject_staged();
  fill_status(r.status);
  return r;
}

Response Controller::handle(const Request& request) {
  if (request.type == RequestType::upload) return handle_upload(request);
  Response r;
  r.id = request.id;
  r.accepted = true;
  switch (request.type) {
    case RequestType::upload:
      break;
    case RequestType::status:
      break;
    case RequestType::start:
      if (supervisor_.faulted())
        respond_refused(r, "start refused, reset first: fault latched (%s: %s)",
                        std::string_view(to_string(supervisor_.fault().code)).data(),
                        supervisor_.fault().reason);
      else if (!plans_.has_active())
        respond_refused(r, "start refused: no plan uploaded");
      else if (state_ != State::ready && state_ != State::holding)
        respond_refused(r, "start refused: controller is %s", std::string_view(to_string(state_)).data());
      else {
        tx_.clear();
        if (config_.sim_reset) {
          // HIL: the simulator first puts the arm back at its start state (the readings jump there), its
          // noise reseeded from the plan, so the run depends on the plan alone.
          const std::uint64_t fp = plans_.active().plan_fingerprint;
          tx_.push(can::SimResetFrame{static_cast<std::uint32_t>(fp ^ (fp >> 32))});
          boards_.relearn_readings();
        }
        executor_.start_setup(
            &plans_.active().plan, boards_, tx_, tick_,
            config_.sim_reset ? PlanExecutor::SetupFrom::reset_start : PlanExecutor::SetupFrom::measured);
        (void)transmit();
        state_ = State::running;
        compensating_ =
            predictor_ready() && config_.compensation.enabled && plans_.active().plan.may_correct();
        last_correction_ = {};
        next_reference_valid_ = false;
        hand_opened_ = false;
        plan_done_tick_ = 0;
        model_palm_valid_ = plan_palm_valid_ = false;
      }
      break;
    case RequestType::abort:
      abort_plan();
      break;
    case RequestType::reset:
      if (supervisor_.faulted() && state_ != State::stopped) {
        supervisor_.reset();
        supervisor_.begin_recovery(boards_);
        tx_.clear();
        boards_.append_configuration(tx_);
        (void)transmit();
        (void)boards_.consume_events();
        boards_.relearn_readings();
        executor_.configured(tick_);
        tx_failures_ = 0;
        state_ = State::configuring;
        after_reset_ = true;
        configure_tick_ = tick_;
        model_palm_valid_ = plan_palm_valid_ = false;
      }
      break;
  }
  fill_status(r.status);
  return r;
}

void Controller::abort_plan() {
  if (state_ != State::running) return;
  tx_.clear();
  executor_.hold(boards_, tx_);
  (void)transmit();
  state_ = State::holding;
}

void Controller::latch_fault(FaultCode code, const char* reason) {
  // The state says so at once: a status request answered before the next tick must not report a running plan
  // beside a latched fault. The fault reaction goes out in that next tick.
  if (supervisor_.latch(code, tick_, "%s", reason)) {
    latched_outside_tick_ = true;
    if (state_ != State::stopped) state_ = State::fault;
  }
}

Status Controller::safe_stop() {
  tx_.clear();
  executor_.hold(boards_, tx_);
  state_ = State::stopped;
  return transmit();
}

void Controller::fill_status(StatusReport& s) const {
  s.state = state_;
  s.phase = executor_.phase();
  s.tick = tick_;
  s.has_plan = plans_.has_active();
  s.plan_steps = s.has_plan ? plans_.active().plan.steps : 0;
  s.plan_step = state_ == State::running ? executor_.current_step() : -1;
  s.fault = supervisor_.fault().code;
  copy_text(s.fault_reason, supervisor_.fault().reason);
  s.plan_fingerprint = s.has_plan ? plans_.active().plan_fingerprint : 0;
  s.model_fingerprint = s.has_plan ? plans_.active().plan.model_fingerprint : 0;
  s.overruns = overruns_;
  s.telemetry_drops = telemetry_ ? telemetry_->dropped() : 0;
  s.can_log_drops = can_log_ ? can_log_->dropped() : 0;
  s.palm_valid = boards_.palm_valid();
  for (int a = 0; a < 3; ++a) {
    s.measured_palm[a] = boards_.palm()[a];
    s.predicted_palm[a] = last_model_palm_[a];
    s.ball[a] = boards_.ball()[a];
  }
  s.predicted_valid = predictor_ready() && state_ == State::running;
  s.ball_known = boards_.ball_known();
  s.ball_state = static_cast<std::uint8_t>(boards_.ball_state());
  const PlausibilityCounts& pc = boards_.plausibility();
  s.implausible_joint = pc.implausible_joint;
  s.implausible_palm = pc.implausible_palm;
  s.unconfirmed_status = pc.unconfirmed_status;
  s.foreign_frames = pc.foreign_frames;
  s.resent_commands = executor_.resent();
}

}  // namespace lancio::rt
