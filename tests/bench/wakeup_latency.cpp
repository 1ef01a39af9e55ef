// Wake-up latency of lancio-rt's real-time loop, to set beside cyclictest (rt-tests) run the same way.
//
// The loop is lancio-rt's: the same PeriodicTimer (absolute deadlines on CLOCK_MONOTONIC, clock_nanosleep
// with TIMER_ABSTIME, missed deadlines counted and skipped) and the same set-up
// (mlockall(MCL_CURRENT|MCL_FUTURE), SCHED_FIFO at --priority) as firmware/app/src/main.cpp, both from
// lancio/rt/periodic_timer.hpp. Each period it runs, with --work tick (default), one Controller::tick on the
// fake robot with a 1000-step plan and the NARX hidden 20 / delays 2 model (tests/bench/rt_bench_rig.hpp), as
// the loop would while streaming a plan; with
// --work none it only sleeps, as cyclictest does.
//
// Latency = the time read at the top of the loop after the wake-up - the absolute deadline slept to
// (cyclictest's definition). Prints min / avg / p50 / p99 / p99.9 / max in microseconds, the same avg and max
// truncated to whole microseconds per sample as cyclictest counts them, and the overruns.
//
//   wakeup_latency --period-us 1000 --loops 30000 --priority 80            (like cyclictest -t1 -p 80 -i 1000
//   -l 30000 -m) wakeup_latency --period-us 10000 --loops 3000 --priority 80 --work none
#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "lancio/rt/periodic_timer.hpp"
#include "rt_bench_rig.hpp"

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) {
  g_stop.store(true);
}

void usage() {
  std::fprintf(
      stderr,
      "usage: wakeup_latency [--period-us N] [--loops N] [--priority P (0: no SCHED_FIFO)] [--no-mlock]\n"
      "                      [--cpu C] [--work tick|none] [--histogram FILE]\n");
}

}  // namespace

int main(int argc, char** argv) {
  using namespace lancio;
  long period_us = 1000, loops = 30000;
  int priority = 80, cpu = -1;
  bool mlock = true, work = true;
  std::string histogram;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) {
        usage();
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--period-us")
      period_us = std::atol(next());
    else if (a == "--loops")
      loops = std::atol(next());
    else if (a == "--priority")
      priority = std::atoi(next());
    else if (a == "--cpu")
      cpu = std::atoi(next());
    else if (a == "--no-mlock")
      mlock = false;
    else if (a == "--work") {
      const std::string w = next();
      if (w != "tick" && w != "none") {
        usage();
        return 2;
      }
      work = w == "tick";
    } else if (a == "--histogram")
      histogram = next();
    else {
      usage();
      return 2;
    }
  }
  if (period_us < 100 || loops < 1) {
    usage();
    return 2;
  }

  // Configure time: the rig, the sample buffer (touched, so that mlockall has it resident).
  std::unique_ptr<bench::TickRig> rig;
  if (work) rig = std::make_unique<bench::TickRig>(bench::ModelChoice::narx);
  std::vector<std::int64_t> lat(static_cast<std::size_t>(loops), 0);

  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  // As lancio-rt's setup_realtime (priority 0 is refused for SCHED_FIFO: the loop stays SCHED_OTHER).
  const rt::RealtimeSetup rs = rt::setup_realtime(priority, cpu, mlock);
  const bool fifo = priority > 0 && rs.fifo;
  if (priority > 0 && !rs.fifo)
    std::fprintf(stderr, "wakeup_latency: SCHED_FIFO %d not permitted\n", priority);
  if (mlock && rs.mlock_errno != 0)
    std::fprintf(stderr, "wakeup_latency: mlockall: %s\n", std::strerror(rs.mlock_errno));
  if (cpu >= 0 && !rs.pinned) std::fprintf(stderr, "wakeup_latency: cannot pin to CPU %d\n", cpu);

  const std::int64_t period_ns = static_cast<std::int64_t>(period_us) * 1000;
  rt::PeriodicTimer timer(period_ns, rt::mono_ns());
  std::uint64_t overruns = 0;
  long n = 0;
  // Iteration 0 runs at once (its deadline is the start); the samples are the loops wake-ups after it.
  for (long i = 0; i <= loops && !g_stop.load(); ++i) {
    const std::int64_t now = rt::mono_ns();
    if (i > 0) lat[static_cast<std::size_t>(n++)] = now - timer.deadline_ns();
    if (const std::int64_t missed = timer.skip_missed(now); missed > 0)
      overruns += static_cast<std::uint64_t>(missed);
    if (work) {
      rig->to_next_plan_step();  // normally a no-op; restarts the plan every 1000 ticks (setup move, untimed
                                 // here)
      rig->tick();
      rig->after_tick();
    }
    if (i < loops) timer.sleep_to_next([] { return g_stop.load(); });
  }
  lat.resize(static_cast<std::size_t>(n));
  if (lat.empty()) return 1;

  if (!histogram.empty()) {
    if (std::FILE* f = std::fopen(histogram.c_str(), "w")) {
      for (std::int64_t v : lat) std::fprintf(f, "%lld\n", static_cast<long long>(v));
      std::fclose(f);
    }
  }
  double sum = 0, sum_trunc = 0;
  for (std::int64_t v : lat) {
    sum += static_cast<double>(v);
    sum_trunc += static_cast<double>(v / 1000);
  }
  std::vector<std::int64_t> s = lat;
  std::sort(s.begin(), s.end());
  auto pct = [&](double q) {
    const auto i = static_cast<std::size_t>(q * static_cast<double>(s.size() - 1) + 0.5);
    return static_cast<double>(s[std::min(i, s.size() - 1)]) * 1e-3;
  };
  const double count = static_cast<double>(s.size());
  std::printf(
      "wakeup_latency: period %ld us, %zu samples, work %s, %s, mlock %s, overruns %llu\n"
      "latency_us min %.3f avg %.3f p50 %.3f p99 %.3f p999 %.3f max %.3f\n"
      "latency_us_truncated avg %.3f max %lld\n",
      period_us, s.size(), work ? "tick(narx)" : "none", fifo ? "SCHED_FIFO" : "SCHED_OTHER",
      mlock && rs.mlock_errno == 0 ? "yes" : "no", static_cast<unsigned long long>(overruns),
      static_cast<double>(s.front()) * 1e-3, sum / count * 1e-3, pct(0.5), pct(0.99), pct(0.999),
      static_cast<double>(s.back()) * 1e-3, sum_trunc / count, static_cast<long long>(s.back() / 1000));
  return 0;
}
