#include "lancio/rt/loop.hpp"

#include <cstdio>
#include <ctime>
#include <string_view>

#include "lancio/common/protocol.hpp"

namespace lancio::rt {

namespace {
// printf's "%.*s" arguments of a name (no std::string: the names of some faults are longer than its
// short-string buffer, and building one would allocate on the loop thread).
int len(std::string_view s) {
  return static_cast<int>(s.size());
}
}  // namespace

int Loop::run() {
  for (;;) {
    if (stop_.load()) return 0;
    tick(pacer_.next_tick(c_));
    if (dev_ != nullptr)
      if (const int exit_code = dev_->after_tick(c_, log_); exit_code >= 0) return exit_code;
    pacer_.after_tick(c_);
  }
}

void Loop::tick(const TickTime& t) {
  (void)c_.tick(t.now_ns, t.overrun);
  const State state = c_.state();
  if (state != last_state_) {
    const std::string_view from = to_string(last_state_), to = to_string(state);
    log_.print("tick %llu: %.*s -> %.*s", static_cast<unsigned long long>(c_.ticks()), len(from), from.data(),
               len(to), to.data());
    last_state_ = state;
  }
  const Fault& fault = c_.supervisor().fault();
  if (fault.code != last_fault_) {
    last_fault_ = fault.code;
    const std::string_view name = to_string(fault.code);
    if (fault.code != FaultCode::none) log_.print("FAULT %.*s: %s", len(name), name.data(), fault.reason);
  }
}

TickTime RealtimePacer::next_tick(Controller& c) {
  TickTime t;
  const std::int64_t now = mono_ns();
  if (const std::int64_t missed = timer_.skip_missed(now); missed > 0) {
    c.add_overruns(static_cast<std::uint64_t>(missed));
    t.overrun = true;
  }
  t.now_ns = now - t0_;
  return t;
}

Errc LockstepPacer::exchange(Controller& c, std::uint32_t tick) {
  const can::Frame f = can::encode(can::TickFrame{tick, dt_us_});
  const auto sent = bus_.send(std::span<const can::Frame>(&f, 1));
  if (can_log_ != nullptr && sent.ok() && sent.value() == 1)
    (void)can_log_->push({realtime_now_ns(), f, true, false});
  if (!sent.ok() || sent.value() != 1) {
    // No TICK went out (interface down, queue full), so no TICK_DONE will come: wait one period before the
    // next tick instead of spinning (the loop would otherwise tick as fast as the CPU allows).
    const timespec period{0, static_cast<long>(dt_us_) * 1000};
    (void)clock_nanosleep(CLOCK_MONOTONIC, 0, &period, nullptr);
    return sent.ok() ? Errc::would_block : sent.error();
  }
  const std::int64_t deadline = mono_ns() + static_cast<std::int64_t>(timeout_ms_) * 1000000;
  for (;;) {
    c.drain();
    if (c.boards().tick_done_seen(tick)) return Errc::ok;
    const std::int64_t left = deadline - mono_ns();
    if (left <= 0 || stop_.load()) return Errc::timeout;
    (void)bus_.wait_readable(left);
  }
}

void LockstepPacer::after_tick(Controller& c) {
  const Errc ls = exchange(c, static_cast<std::uint32_t>(c.ticks()));
  if (ls == Errc::ok || stop_.load()) return;
  char reason[96];
  const auto tick = static_cast<unsigned long long>(c.ticks());
  if (ls == Errc::timeout) {
    std::snprintf(reason, sizeof reason, "no TICK_DONE for tick %llu within %d ms", tick, timeout_ms_);
    c.latch_fault(FaultCode::lockstep_timeout, reason);
    return;
  }
  // The TICK itself could not be sent: say why (an interface down is that fault, not a timeout).
  const std::string_view why = to_string(ls);
  std::snprintf(reason, sizeof reason, "TICK for tick %llu not sent: %.*s", tick, len(why), why.data());
  c.latch_fault(ls == Errc::interface_down || ls == Errc::interface_missing ? FaultCode::interface_down
                : ls == Errc::bus_off                                       ? FaultCode::bus_off
                                                                            : FaultCode::lockstep_timeout,
                reason);
}

int DevRun::after_tick(Controller& c, LoopLog& log) {
  const State state = c.state();
  if (options_.exit_when_ready && state == State::ready && ++ready_ticks_ > 20) return 0;
  if (options_.plan_staged && !plan_started_ && state == State::ready) {
    const Response up = c.handle({RequestType::upload, 1});
    if (!up.accepted) {
      log.print("%s", up.reason);
      return 2;
    }
    const Response go = c.handle({RequestType::start, 2});
    if (!go.accepted) {
      log.print("%s", go.reason);
      return 2;
    }
    plan_started_ = true;
    log.print("plan started: %d steps, release step %d, hand-open at step %d", store_.active().plan.steps,
              store_.active().plan.release_step, c.executor().hand_open_step());
  }
  if (options_.exit_after_plan && plan_started_) {
    if (state == State::fault) return 3;
    if (state == State::holding && c.plan_done_tick() != 0 &&
        c.ticks() - c.plan_done_tick() >= options_.hold_after_plan_ticks)
      return 0;
  }
  if (options_.max_ticks != 0 && c.ticks() >= options_.max_ticks) return 0;
  return -1;
}

}  // namespace lancio::rt
