#pragma once
// The real-time loop's clock (docs/design.md "Realtime mode"): absolute deadlines on CLOCK_MONOTONIC with
// clock_nanosleep (TIMER_ABSTIME), missed deadlines counted and skipped (never caught up in a burst), and the
// process set-up (mlockall, SCHED_FIFO, CPU affinity) when permitted. Header-only; used by lancio-rt's loop
// (app/src/loop.cpp, RealtimePacer) and by the wake-up latency tool (tests/bench/wakeup_latency.cpp), so both
// measure the same code.
//
//   PeriodicTimer timer(period_ns, mono_ns());
//   for (;;) {
//     const std::int64_t now = mono_ns();
//     if (const std::int64_t missed = timer.skip_missed(now)) ... count overruns ...
//     ... tick ...
//     timer.sleep_to_next([] { return stop_requested; });
//   }
#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <cerrno>
#include <cstdint>
#include <ctime>

namespace lancio::rt {

// Real-time safe. CLOCK_MONOTONIC in nanoseconds.
inline std::int64_t mono_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

// Real-time safe.
inline timespec to_timespec(std::int64_t ns) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(ns / 1000000000);
  ts.tv_nsec = static_cast<long>(ns % 1000000000);
  return ts;
}

// Absolute-deadline period. Real-time safe (no allocation, one clock_nanosleep per period).
class PeriodicTimer {
 public:
  // The first deadline is start_ns (the first tick runs at once).
  PeriodicTimer(std::int64_t period_ns, std::int64_t start_ns) : period_ns_(period_ns), next_ns_(start_ns) {}

  std::int64_t period_ns() const { return period_ns_; }
  // The deadline of the current tick (the one slept to last, or start_ns).
  std::int64_t deadline_ns() const { return next_ns_; }

  // At the start of a tick, at time now_ns: if more than one period has passed since the current deadline,
  // moves the deadline forward by the whole periods missed and returns their number (overruns); 0 otherwise.
  std::int64_t skip_missed(std::int64_t now_ns) {
    if (now_ns <= next_ns_ + period_ns_) return 0;
    const std::int64_t missed = (now_ns - next_ns_) / period_ns_;
    next_ns_ += missed * period_ns_;
    return missed;
  }

  // At the end of a tick: the next deadline is one period after the current one; sleeps until it (returns at
  // once if it has passed). A signal (EINTR) resumes the sleep unless stop() returns true.
  template <typename Stop>
  void sleep_to_next(Stop&& stop) {
    next_ns_ += period_ns_;
    const timespec ts = to_timespec(next_ns_);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR && !stop()) {
    }
  }

 private:
  std::int64_t period_ns_;
  std::int64_t next_ns_;
};

// What setup_realtime could do (each step is tried; a refusal is not an error).
struct RealtimeSetup {
  int mlock_errno = 0;  // 0: memory locked (or not asked)
  bool fifo = false;    // SCHED_FIFO at the priority asked
  bool pinned = false;  // pinned to the CPU asked (false when cpu < 0)
};

// Start-up, not real-time. For the calling thread: mlockall(MCL_CURRENT | MCL_FUTURE) if lock_memory, then
// SCHED_FIFO at priority, then the affinity to cpu if cpu >= 0.
inline RealtimeSetup setup_realtime(int priority, int cpu, bool lock_memory) {
  RealtimeSetup r;
  if (lock_memory && mlockall(MCL_CURRENT | MCL_FUTURE) != 0) r.mlock_errno = errno;
  sched_param sp{};
  sp.sched_priority = priority;
  r.fifo = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0;
  if (cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    r.pinned = pthread_setaffinity_np(pthread_self(), sizeof set, &set) == 0;
  }
  return r;
}

}  // namespace lancio::rt
