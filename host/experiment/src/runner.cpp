// Running one plan on lancio-rt: ready, upload (model inline), start, follow the telemetry, the post-plan
// window.
#include <fmt/format.h>

#include <thread>

#include "internal.hpp"

namespace lancio::experiment::detail {

namespace {

using Clock = std::chrono::steady_clock;
using command::Type;

double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}
std::string_view state_of(const command::StatusInfo& s) {
  return command::text_of(s.state_name);
}

constexpr double kStallS = 30;  // no tick for this long (wall): lancio-rt's loop is stuck
constexpr auto kPoll = std::chrono::milliseconds(50);

}  // namespace

Runner::Runner(const host::Endpoint& endpoint) : c_(endpoint) {
  const auto a = c_.request(Type::subscribe);
  if (!a.accepted()) throw StackError("lancio-rt refused the telemetry subscription: " + a.reason);
}

void Runner::drain() {
  while (auto t = c_.next_telemetry(std::chrono::milliseconds(0))) dropped_ = t->dropped;
}

command::StatusInfo Runner::make_ready(const Interrupt& interrupted) {
  const auto t0 = Clock::now();
  bool reset_sent = false;
  std::uint64_t last_tick = 0;
  auto tick_seen = Clock::now();
  for (;;) {
    drain();
    const auto s = c_.request(Type::status).status;
    const std::string_view state = state_of(s);
    if (state == "ready" || state == "holding") return s;
    if (s.tick != last_tick) last_tick = s.tick, tick_seen = Clock::now();
    if (since(tick_seen) > kStallS)
      throw StackError(fmt::format("lancio-rt's loop is not ticking (state {}, tick {})", state, s.tick));
    if (state == "stopped") throw StackError("lancio-rt is stopping");
    if (state == "fault") {
      // The previous run's fault (recorded with it): reset and go on. A fault that comes back persists.
      if (reset_sent && since(t0) > 2.0)
        throw StackError(fmt::format("lancio-rt faults again after reset: {}: {}",
                                     command::text_of(s.fault_name), command::text_of(s.fault_reason)));
      if (!reset_sent) {
        const auto r = c_.request(Type::reset);
        if (!r.accepted()) throw StackError("lancio-rt refused the reset: " + r.reason);
        reset_sent = true;
      }
    }
    // A plan running is someone else's (ours are aborted when interrupted): wait for it to end, as babble
    // does.
    if (interrupted()) throw Interrupted();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

RunOutcome Runner::run(const PlanToRun& p, CanRecorder* recorder, const Interrupt& interrupted) {
  RunOutcome out;
  Executed& ex = out.executed;
  const auto t0 = Clock::now();
  make_ready(interrupted);
  drain();
  const std::uint64_t dropped_before = dropped_;

  static const std::vector<std::uint8_t> kNoModel;
  const auto up =
      c_.upload(p.plan_bytes, p.model_bytes ? command::ModelSource::inline_bytes : command::ModelSource::none,
                p.model_bytes ? *p.model_bytes : kNoModel);
  if (!up.accepted()) {
    ex.outcome = "upload_refused";
    ex.message = fmt::format("{}: {}", command::to_string(up.code), up.reason);
    ex.wall_s = since(t0);
    return out;
  }
  const auto st = c_.request(Type::start);
  if (!st.accepted()) {
    ex.outcome = "start_refused";
    ex.message = fmt::format("{}: {}", command::to_string(st.code), st.reason);
    ex.wall_s = since(t0);
    return out;
  }
  const std::uint64_t start_tick = st.status.tick;
  out.step_ticks.assign(static_cast<std::size_t>(p.steps), 0);
  // A budget in ticks (simulated time in lockstep) for the plan to end: 30 s for the move to the setup
  // posture (its own timeout, [setup] timeout_s, is 20 s by default), then the plan's steps. Past it the plan
  // is aborted.
  const std::uint64_t budget = static_cast<std::uint64_t>(100 * 30 + p.steps);

  bool seen_running = state_of(st.status) == "running", done = false, ended = false, flying_seen = false,
       hand_open_sent = false;
  std::uint64_t end_tick = 0, last_tick = start_tick, telemetry_tick = 0;
  auto tick_seen = Clock::now();
  auto last_poll = Clock::now() - kPoll;
  command::StatusInfo s = st.status;
  auto consume = [&](const command::TelemetrySample& t) {
    dropped_ = t.dropped;
    if (t.tick <= start_tick) return;
    telemetry_tick = std::max(telemetry_tick, t.tick);
    if ((t.flags & command::telemetry_flag::commands_sent) && t.plan_step >= 0 && t.plan_step < p.steps) {
      auto& slot = out.step_ticks[static_cast<std::size_t>(t.plan_step)];
      if (slot == 0) ++ex.steps_seen;
      slot = t.tick;
    }
    if (t.flags & command::telemetry_flag::hand_open_sent) hand_open_sent = true;
    if (t.flags & command::telemetry_flag::palm_valid) out.measured[t.tick] = t.measured_palm;
    if (t.ball_state == static_cast<std::uint8_t>(can::BallState::flying)) flying_seen = true;
  };
  auto last_step_tick = [&]() -> std::uint64_t {
    const auto ticks = complete_ticks(out.step_ticks);
    return ticks.empty() ? 0 : ticks.back();
  };

  for (;;) {
    if (interrupted()) {
      (void)c_.request(Type::abort);
      out.interrupted = true;
      ex.outcome = "interrupted";
      ended = false;
      break;
    }
    if (auto t = c_.next_telemetry(std::chrono::milliseconds(10))) {
      consume(*t);
      while (auto more = c_.next_telemetry(std::chrono::milliseconds(0))) consume(*more);
    }
    if (Clock::now() - last_poll < kPoll) continue;
    last_poll = Clock::now();
    s = c_.request(Type::status).status;
    if (s.tick != last_tick) last_tick = s.tick, tick_seen = Clock::now();
    const std::string_view state = state_of(s);
    if (state == "running") seen_running = true;
    if (!done) {
      if (state == "fault") {
        done = true;
        ex.outcome = "fault";
        ex.fault = std::string(command::text_of(s.fault_name));
        ex.fault_reason = std::string(command::text_of(s.fault_reason));
        // A ball already let go still flies: a throw waits for it as after a plan that ended.
        end_tick = s.tick + (p.is_throw && hand_open_sent ? kThrowWaitTicks : 0);
      } else if (state == "stopped") {
        throw host::ConnectError("lancio-rt is stopping");
      } else if ((state == "holding" || state == "ready") &&
                 (seen_running || ex.steps_seen > 0 || s.tick >= start_tick + 50)) {
        // The plan left lancio-rt's hands; whether it ran to its end is judged once the telemetry caught up
        // (the status answers at once, the telemetry writer batches every 20 ms of wall time: several ticks
        // behind).
        done = ended = true;
        end_tick = last_step_tick() +
                   static_cast<std::uint64_t>(p.is_throw ? kThrowWaitTicks : kReachSettleTicks + 1);
      } else if (s.tick > start_tick + budget) {
        (void)c_.request(Type::abort);
        ex.outcome = "timeout";
        ex.message = fmt::format("the plan did not end within {} ticks of its start", budget);
        break;
      }
    }
    if (done) {
      // The post-plan window: ticks seen in the telemetry too, so the fallback (measured palm) is there as
      // well.
      const std::uint64_t seen = std::min(s.tick, telemetry_tick);
      if (p.is_throw && flying_seen && s.ball_known &&
          s.ball_state == static_cast<std::uint8_t>(can::BallState::landed) && seen > last_step_tick())
        break;
      if (seen >= end_tick) break;
    }
    if (since(tick_seen) > kStallS) {
      ex.outcome = "timeout";
      ex.message = fmt::format("lancio-rt's loop stopped ticking at tick {} (state {})", s.tick, state);
      ended = false;
      break;
    }
  }
  if (ended) {
    // Every step in the telemetry, or the missing ones lost by the stream (counted): the plan ran to its end.
    // Missing steps with nothing lost: lancio-rt left the plan early.
    const bool lost_records = dropped_ > dropped_before;
    ex.outcome = ex.steps_seen == p.steps || lost_records ? "done" : "ended_early";
    if (ex.steps_seen < p.steps)
      ex.message =
          lost_records
              ? fmt::format("the telemetry stream lost {} records ({} of {} steps seen)",
                            dropped_ - dropped_before, ex.steps_seen, p.steps)
              : fmt::format("lancio-rt left the plan after {} of {} steps (aborted by someone else?)",
                            ex.steps_seen, p.steps);
  }
  // Every frame of the last tick used is in the recorder's log once the next TICK went out.
  if (recorder)
    (void)recorder->wait_for_tick(std::max(end_tick, s.tick) + 1, std::chrono::milliseconds(5000));
  const auto ticks = complete_ticks(out.step_ticks);
  ex.first_step_tick = ticks.empty() ? 0 : ticks.front();
  ex.last_step_tick = ticks.empty() ? 0 : ticks.back();
  ex.telemetry_dropped = dropped_ - dropped_before;
  ex.wall_s = since(t0);
  return out;
}

}  // namespace lancio::experiment::detail
