#pragma once
// lancio-rt's loop (firmware/README.md "One tick"): what runs every tick once the controller is configured
// and the threads are up. The loop itself is short: ask the pacer for the tick's time, tick the controller,
// log a state or fault change, then let the pacer wait for the next tick. The pacer is the mode: absolute
// deadlines (RealtimePacer) or HIL lockstep (LockstepPacer); the tests drive the same loop with their own.
// The development flags (--plan, --exit-after-plan, --max-ticks, --exit-when-ready) live in DevRun, checked
// after each tick, outside the loop's own work.
//
//   LoopLog log;                          // printed by a logger thread
//   RealtimePacer pacer(period_ns, stop);  // or LockstepPacer
//   Loop loop(controller, log, pacer, stop);
//   controller.begin(0); pacer.begin(controller);
//   const int exit_code = loop.run();
#include <atomic>
#include <cstdint>

#include "lancio/common/bus.hpp"
#include "lancio/common/error.hpp"
#include "lancio/rt/can_log.hpp"
#include "lancio/rt/controller.hpp"
#include "lancio/rt/loop_log.hpp"
#include "lancio/rt/mailbox.hpp"
#include "lancio/rt/periodic_timer.hpp"

namespace lancio::rt {

// The time of one tick as the pacer gives it to the controller.
struct TickTime {
  std::int64_t now_ns = 0;  // loop time since the start (realtime: CLOCK_MONOTONIC; lockstep: ticks x period)
  bool overrun = false;     // deadlines were missed (and skipped) before this tick
};

// When a tick runs and what happens between two ticks.
class Pacer {
 public:
  virtual ~Pacer() = default;
  // Real-time safe. Before the first tick, after Controller::begin (lockstep: the TICK of tick 0).
  virtual void begin(Controller& c) = 0;
  // Real-time safe. The time of the tick about to run; missed deadlines are counted into c's overruns.
  virtual TickTime next_tick(Controller& c) = 0;
  // Real-time safe. After a tick: wait for the next one (sleep to the deadline, or TICK and TICK_DONE).
  virtual void after_tick(Controller& c) = 0;
  // Real-time safe. After the safe stop: lockstep sends one more TICK so that the simulator applies it.
  virtual void after_stop(Controller& c) = 0;
};

// Realtime mode: absolute deadlines on CLOCK_MONOTONIC (PeriodicTimer); missed deadlines counted and skipped,
// never caught up in a burst.
class RealtimePacer final : public Pacer {
 public:
  // The first tick runs at once; loop time 0 is now.
  RealtimePacer(std::int64_t period_ns, const std::atomic<bool>& stop)
      : timer_(period_ns, mono_ns()), t0_(timer_.deadline_ns()), stop_(stop) {}
  // Real-time safe (nothing to do: the first deadline is now).
  void begin(Controller&) override {}
  // Real-time safe: one clock read.
  TickTime next_tick(Controller& c) override;
  // Real-time safe: one clock_nanosleep to the next deadline.
  void after_tick(Controller&) override {
    timer_.sleep_to_next([this] { return stop_.load(); });
  }
  // Real-time safe (nothing to do: the safe stop went out at once).
  void after_stop(Controller&) override {}

 private:
  PeriodicTimer timer_;
  std::int64_t t0_;
  const std::atomic<bool>& stop_;
};

// HIL lockstep with lancio-sim: after each tick a TICK frame, then frames are received until its TICK_DONE
// (bounded by timeout_ms; no TICK_DONE in time latches lockstep_timeout, a TICK that cannot go out the fault
// of its bus error). Loop time is ticks x period.
class LockstepPacer final : public Pacer {
 public:
  // can_log may be null (no --log-can).
  LockstepPacer(can::Bus& bus, std::uint32_t dt_us, int timeout_ms, CanLogRing* can_log,
                const std::atomic<bool>& stop)
      : bus_(bus), dt_us_(dt_us), timeout_ms_(timeout_ms), can_log_(can_log), stop_(stop) {}
  // Real-time safe.
  void begin(Controller& c) override { (void)exchange(c, 0); }
  // Real-time safe.
  TickTime next_tick(Controller& c) override {
    return {static_cast<std::int64_t>(c.ticks()) * static_cast<std::int64_t>(dt_us_) * 1000, false};
  }
  // Real-time safe.
  void after_tick(Controller& c) override;
  // Real-time safe.
  void after_stop(Controller& c) override { (void)exchange(c, static_cast<std::uint32_t>(c.ticks() + 1)); }

 private:
  // Real-time safe. TICK for `tick`, then receive until its TICK_DONE (bounded). Returns ok, timeout, or the
  // bus error that kept the TICK from going out.
  Errc exchange(Controller& c, std::uint32_t tick);

  can::Bus& bus_;
  std::uint32_t dt_us_;
  int timeout_ms_;
  CanLogRing* can_log_;
  const std::atomic<bool>& stop_;
};

// The development / test flags: run a staged plan (--plan) once ready, exit after it (--exit-after-plan, exit
// 3 on a fault, 2 when it is refused), after a number of ticks (--max-ticks), or once ready
// (--exit-when-ready).
struct DevRunOptions {
  bool plan_staged = false;  // --plan filled and posted the store's staged slot
  bool exit_after_plan = false;
  std::uint64_t hold_after_plan_ticks = 50;
  std::uint64_t max_ticks = 0;  // 0: no limit
  bool exit_when_ready = false;
};

class DevRun {
 public:
  DevRun(const DevRunOptions& options, const PlanStore& store) : options_(options), store_(store) {}
  // Real-time safe. After each tick: starts the staged plan when ready; the exit code when the loop must
  // stop, -1 to go on.
  int after_tick(Controller& c, LoopLog& log);

 private:
  DevRunOptions options_;
  const PlanStore& store_;
  bool plan_started_ = false;
  std::uint64_t ready_ticks_ = 0;
};

class Loop {
 public:
  // dev may be null (the product: no development flags).
  Loop(Controller& c, LoopLog& log, Pacer& pacer, const std::atomic<bool>& stop, DevRun* dev = nullptr)
      : c_(c), log_(log), pacer_(pacer), stop_(stop), dev_(dev), last_state_(c.state()) {}

  // Real-time safe. Ticks until stop is set (exit code 0) or DevRun says to exit (its code).
  int run();
  // Real-time safe. One tick's work: the controller's tick, then a log line for a state change and one for a
  // newly latched fault.
  void tick(const TickTime& t);

 private:
  Controller& c_;
  LoopLog& log_;
  Pacer& pacer_;
  const std::atomic<bool>& stop_;
  DevRun* dev_;
  State last_state_;
  FaultCode last_fault_ = FaultCode::none;
};

}  // namespace lancio::rt
