// lancio-sim: emulates the motor boards of the iCub-like arm on a CAN interface, with an ODE model of the
// arm, the hand and the ball. This file only parses flags, opens the socket and runs the loop; the behaviour
// is lancio::sim::SimCore (hil/sim/README.md).
#include <signal.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "lancio/common/candump_log.hpp"
#include "lancio/config/rt_config_file.hpp"
#include "lancio/sim/sim_core.hpp"
#include "lancio/socketcan/socketcan_bus.hpp"

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) {
  g_stop = 1;
}

std::int64_t realtime_ns() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

std::int64_t mono_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

}  // namespace

int main(int argc, char** argv) {
  using lancio::sim::Profile;
  using lancio::sim::RunMode;

  const char* env_can = std::getenv("LANCIO_CAN");
  std::string iface = env_can && *env_can ? env_can : "vcan0";
  std::string mode = "lockstep", profile = "ideal", log_path, config_path;
  std::uint64_t seed = 1;
  double drop = 0, delay_ms = 0, corrupt = 0;
  int delay_ticks = 0;
  std::vector<std::string> mutes;
  double bus_off_at = -1, duration = -1;
  bool quiet = false;
  bool no_reload = false;

  CLI::App app{
      "lancio-sim: HIL simulator of the iCub-like left arm. Emulates motor boards 1-8 (MC4/BLL firmware "
      "behaviour)\n"
      "and the palm tracker (address 14) on a CAN interface, with an ODE arm, a kinematic hand and a ball.\n"
      "Lockstep: lancio-rt sends TICK 0x601 [tick,dt_us]; the sim applies the commands received before it, "
      "advances\n"
      "dt, sends the boards' periodic frames, PALM 0x3E1, TRUTH 0x6F4, BALL 0x6F3 and last TICK_DONE 0x6F2.\n"
      "Realtime: follows the wall clock in 1 ms steps, state frames every 10 ms, TICKs ignored. Polling "
      "requests are always answered\n"
      "at once. Fault injection never touches class-6 HIL frames. See hil/sim/README.md.",
      "lancio-sim"};
  app.add_option("--can", iface, "CAN interface (default: $LANCIO_CAN, else vcan0)")->capture_default_str();
  app.add_option("--mode", mode,
                 "lockstep (advance on TICK frames) | realtime (1 ms steps on the wall clock)")
      ->check(CLI::IsMember({"lockstep", "realtime"}))
      ->capture_default_str();
  app.add_option(
         "--profile", profile,
         "ideal (deterministic) | icub (seeded noise: tracker 0.5 mm, torque noise, per-run friction/mass/"
         "encoder-offset variation, release delay 0.37 s, sd 0.025 s, at most 0.425 s; calibrated to the "
         "thesis "
         "repeatability)")
      ->check(CLI::IsMember({"ideal", "icub"}))
      ->capture_default_str();
  app.add_option("--seed", seed, "random seed of the icub profile and of fault injection")
      ->capture_default_str();
  app.add_option(
      "--log", log_path,
      "write every frame received and sent to FILE in candump -l format (timestamps: simulated time in "
      "lockstep, wall clock in realtime)");
  app.add_option("--drop", drop, "probability to lose each robot frame, received or sent (0..1)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  app.add_option(
         "--delay-ms", delay_ms,
         "realtime mode: extra latency of every sent robot frame, ms of simulated time (1 ms steps); in "
         "lockstep use --delay-ticks")
      ->check(CLI::Range(0.0, 10000.0))
      ->capture_default_str();
  app.add_option(
         "--delay-ticks", delay_ticks,
         "lockstep mode: every robot frame sent during or after TICK k leaves at TICK k+N (before that "
         "tick's own state), so lancio-rt sees the state N ticks late; replies before the first TICK "
         "(discovery) leave at once")
      ->check(CLI::Range(0, 1000))
      ->capture_default_str();
  app.add_option(
      "--mute-board", mutes,
      "ADDR@SECONDS: from that simulated time board ADDR (1-8, or 14 = tracker) is silent: no replies, no "
      "periodic frames, commands not received (repeatable)");
  app.add_option(
      "--bus-off-at", bus_off_at,
      "SECONDS: the boards go bus-off: a last STATUS (can_status 0x07, tx_err 255) and a CAN error frame "
      "(CAN_ERR_BUSOFF), then no robot frame is sent or received (TICK_DONE/TRUTH/BALL continue)");
  app.add_option("--corrupt", corrupt, "probability to flip one data bit of each sent robot frame (0..1)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  app.add_option("--duration", duration,
                 "exit after this many simulated seconds (default: run until SIGINT/SIGTERM)");
  app.add_flag("--no-reload-ball", no_reload,
               "one ball per run: do not hand the ball back when the hand closes again after a landing");
  app.add_option(
      "--config", config_path,
      "lancio-rt's TOML configuration (validated as lancio-rt does): the arm starts at its setup posture "
      "([arm] setup_deg); the physics stays the simulator's");
  app.add_flag("--quiet", quiet, "print only errors and the exit summary");
  CLI11_PARSE(app, argc, argv);

  lancio::sim::SimConfig config;
  config.mode = mode == "realtime" ? RunMode::realtime : RunMode::lockstep;
  config.profile = profile == "icub" ? Profile::icub : Profile::ideal;
  config.seed = seed;
  config.drop = drop;
  config.delay_ms = delay_ms;
  config.delay_ticks = delay_ticks;
  if (config.mode == RunMode::lockstep && delay_ms > 0) {
    std::fprintf(
        stderr,
        "lancio-sim: --delay-ms is a delay in time, which only passes with TICKs in lockstep: use "
        "--delay-ticks N (a frame leaves N ticks later; %g ms at 10 ms per tick is --delay-ticks %d)\n",
        delay_ms, static_cast<int>(std::ceil(delay_ms / 10.0 - 1e-9)));
    return 2;
  }
  if (config.mode == RunMode::realtime && delay_ticks > 0) {
    std::fprintf(stderr, "lancio-sim: --delay-ticks is for --mode lockstep; in realtime use --delay-ms D\n");
    return 2;
  }
  config.corrupt = corrupt;
  config.reload_ball = !no_reload;
  for (const std::string& m : mutes) {
    const auto at = m.find('@');
    char* end = nullptr;
    lancio::sim::MuteSpec spec;
    const long addr = std::strtol(m.c_str(), &end, 10);
    bool ok = at != std::string::npos && end == m.c_str() + at && ((addr >= 1 && addr <= 8) || addr == 14);
    if (ok) {
      spec.address = static_cast<std::uint8_t>(addr);
      const char* t = m.c_str() + at + 1;
      spec.at_s = std::strtod(t, &end);
      ok = end != t && *end == '\0' && spec.at_s >= 0;
    }
    if (!ok) {
      std::fprintf(stderr,
                   "lancio-sim: --mute-board '%s': expected ADDR@SECONDS, ADDR 1-8 or 14, SECONDS >= 0\n",
                   m.c_str());
      return 2;
    }
    config.mutes.push_back(spec);
  }
  if (!config_path.empty()) {
    try {
      config.setup_deg = lancio::config::load(config_path).controller.setup_deg;
    } catch (const lancio::config::ConfigError& e) {
      std::fprintf(stderr, "lancio-sim: config %s\n", e.what());
      return 2;
    }
  }
  if (bus_off_at >= 0) config.bus_off_at = bus_off_at;
  if (duration >= 0) config.duration = duration;

  std::ofstream log;
  if (!log_path.empty()) {
    log.open(log_path, std::ios::out | std::ios::trunc);
    if (!log) {
      std::fprintf(stderr, "lancio-sim: cannot write log file '%s': %s\n", log_path.c_str(),
                   std::strerror(errno));
      return 2;
    }
  }

  auto opened = lancio::socketcan::SocketCanBus::open(iface);
  if (!opened) {
    const std::string why(lancio::socketcan::SocketCanBus::last_open_error());
    std::fprintf(stderr, "lancio-sim: cannot open CAN interface '%s': %s\n", iface.c_str(),
                 why.empty() ? std::string(lancio::to_string(opened.error())).c_str() : why.c_str());
    return 1;
  }
  auto& bus = *opened.value();

  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);

  std::unique_ptr<lancio::sim::SimCore> core;
  try {
    core = std::make_unique<lancio::sim::SimCore>(config, bus);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lancio-sim: cannot build the simulation: %s\n", e.what());
    return 1;
  }
  const bool lockstep = config.mode == RunMode::lockstep;
  if (log.is_open()) {
    core->set_logger([&log, &iface, lockstep](const lancio::can::Frame& f, bool err, lancio::sim::Direction,
                                              double sim_time) {
      char line[lancio::can::kCandumpLineMax];
      const std::int64_t ts = lockstep ? static_cast<std::int64_t>(sim_time * 1e9 + 0.5) : realtime_ns();
      const auto n = lancio::can::format_candump_line(line, ts, iface, f, err);
      if (n) log.write(line, static_cast<std::streamsize>(n.value()));
    });
  }
  core->set_event_sink([quiet](std::string_view msg) {
    if (!quiet) std::printf("lancio-sim: %.*s\n", static_cast<int>(msg.size()), msg.data());
  });
  if (!quiet) {
    std::printf("lancio-sim: %s on %s, profile %s, seed %llu\n", mode.c_str(), iface.c_str(), profile.c_str(),
                static_cast<unsigned long long>(seed));
    std::fflush(stdout);
  }

  // Realtime: how late the state frames went out against their 10 ms boundaries (wall clock), and the times
  // the clock was re-based after falling more than kRebaseMs behind (that simulated time is lost).
  struct {
    unsigned long long wakeups = 0, states_late = 0, rebases = 0;
    std::int64_t max_late_ns = 0, lost_ms = 0;
  } clock_stats;
  if (lockstep) {
    while (!g_stop && !core->finished()) core->pump(50'000'000);  // 50 ms: re-check the signal flag
  } else {
    // Sleeps until a frame comes or the next thing to send is due, then brings the world up to now: about two
    // wake-ups per 10 ms instead of one per 1 ms step (a system call costs ~0.15 ms in user-mode Linux, where
    // a 1 ms loop fell behind by tens of ms under load).
    constexpr std::int64_t kRebaseMs = 1000;  // a debugger or a suspended VM: skip, do not simulate the gap
    const std::int64_t start = mono_ns();
    auto wall_of = [&](std::int64_t sim_ms) { return start + (sim_ms + clock_stats.lost_ms) * 1'000'000; };
    while (!g_stop && !core->finished()) {
      const std::int64_t now = mono_ns();
      std::int64_t due = (now - start) / 1'000'000 - clock_stats.lost_ms;
      if (due - core->time_ms() > kRebaseMs) {
        ++clock_stats.rebases;
        clock_stats.lost_ms += due - core->time_ms();
        due = core->time_ms();
      }
      const std::int64_t first_due =
          (core->time_ms() / 10 + 1) * 10;  // the oldest state boundary not sent yet
      if (due >= first_due) {
        const std::int64_t late = now - wall_of(first_due);
        clock_stats.max_late_ns = std::max(clock_stats.max_late_ns, late);
        if (late > 5'000'000) ++clock_stats.states_late;
      }
      ++clock_stats.wakeups;
      core->realtime_advance(due);
      const std::int64_t wait = wall_of(core->next_wakeup_ms()) - now;
      if (wait > 0) (void)bus.wait_readable(wait);
    }
  }

  if (log.is_open()) log.flush();
  std::printf("%s", core->summary().c_str());
  if (!lockstep)
    std::printf(
        " clock={wakeups=%llu,states_late_5ms=%llu,max_late_ms=%.1f,states_skipped=%llu,rebases=%llu,lost_ms="
        "%lld}",
        clock_stats.wakeups, clock_stats.states_late, static_cast<double>(clock_stats.max_late_ns) * 1e-6,
        static_cast<unsigned long long>(core->stats().states_skipped), clock_stats.rebases,
        static_cast<long long>(clock_stats.lost_ms));
  std::printf("\n");
  std::fflush(stdout);
  return 0;
}
