// lancio-rt: the real-time controller (firmware/README.md). Flags + TOML config, lifecycle (discover,
// configure, hold at setup, plans, hold, fault, reset), the loop (absolute deadlines or HIL lockstep), the
// threads (telemetry writer, CAN log writer, command server, a logger), SIGINT/SIGTERM safe stop.
#include <CLI/CLI.hpp>

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <iterator>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "lancio/common/model.hpp"
#include "lancio/common/plan.hpp"
#include "lancio/common/protocol.hpp"
#include "lancio/common/rt_config.hpp"
#include "lancio/config/rt_config_file.hpp"
#include "lancio/rt/can_log.hpp"
#include "lancio/rt/controller.hpp"
#include "lancio/rt/mailbox.hpp"
#include "lancio/rt/periodic_timer.hpp"
#include "lancio/rt/spsc_ring.hpp"
#include "lancio/rt/telemetry.hpp"
#include "lancio/socketcan/socketcan_bus.hpp"
#ifdef LANCIO_RT_HAVE_SERVER
#include "lancio/rt/command_server.hpp"
#endif

namespace {

using namespace lancio;

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop.store(true); }

// Everything big lives in static storage: the loop never allocates.
rt::PlanStore g_store;
rt::Mailbox g_mailbox(&g_store);
rt::TelemetryRing g_telemetry;
rt::CanLogRing g_can_log;

// Log lines from the loop thread (state changes, faults): formatted into a fixed ring, printed by a thread.
struct LogLine {
  char text[200];
};
rt::SpscRing<LogLine, 256> g_log;
template <typename... A>
void loop_log(const char* fmt, A... args) {
  LogLine l;
  std::snprintf(l.text, sizeof l.text, fmt, args...);
  (void)g_log.push(l);
}
void print_log() {
  LogLine l;
  while (g_log.pop(l)) std::fprintf(stderr, "lancio-rt: %s\n", l.text);
}

struct AppOptions {
  std::string config_path;
  config::RtConfigFile cfg;  // the file (or the defaults), then the flags given
  bool no_realtime = false;
  bool check_config = false;
  // Dev / tests.
  std::string plan_path;
  std::string model_path;
  bool exit_after_plan = false;
  double hold_after_plan_s = 0.5;
  std::uint64_t max_ticks = 0;
  bool exit_when_ready = false;
};

[[noreturn]] void fail(const std::string& msg) { throw std::runtime_error(msg); }

// The flags that set a key of the configuration file: given on the command line, they win over the file.
struct Override {
  const char* flag;
  const char* key;
  void (*copy)(config::RtConfigFile& to, const config::RtConfigFile& from);
};
constexpr Override kOverrides[] = {
    {"--can", "bus.can",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.bus.can = f.bus.can; }},
    {"--mode", "bus.mode",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.bus.mode = f.bus.mode; }},
    {"--period-ms", "bus.period_ms",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.bus.period_ms = f.bus.period_ms; }},
    {"--log-can", "bus.log_can",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.bus.log_can = f.bus.log_can; }},
    {"--lockstep-timeout-ms", "bus.lockstep_timeout_ms",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) {
       t.bus.lockstep_timeout_ms = f.bus.lockstep_timeout_ms;
     }},
    {"--socket", "server.socket",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.server.socket = f.server.socket; }},
    {"--listen", "server.listen",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.server.listen = f.server.listen; }},
    {"--key", "server.key",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.server.key = f.server.key; }},
    {"--telemetry", "telemetry.file",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.telemetry.file = f.telemetry.file; }},
    {"--telemetry-csv", "telemetry.csv",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.telemetry.csv = f.telemetry.csv; }},
    {"--priority", "realtime.priority",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) {
       t.realtime.priority = f.realtime.priority;
     }},
    {"--cpu", "realtime.cpu",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.realtime.cpu = f.realtime.cpu; }},
};

// The file (if any), the flags given over it, then the one validation (lancio/config/rt_config_file.hpp). A
// refusal names the file and the key, or the flag that set the value.
void configure(const CLI::App& app, const config::RtConfigFile& flags, AppOptions& o) {
  if (!o.config_path.empty()) o.cfg = config::read_file(o.config_path);
  for (const Override& ov : kOverrides)
    if (app.get_option(ov.flag)->count() > 0) ov.copy(o.cfg, flags);
  o.cfg.sync_tick();
  try {
    config::validate(o.cfg);
  } catch (const config::ConfigError& e) {
    // Name the flag when it set the value, or when there is no file to name.
    for (const Override& ov : kOverrides)
      if (e.key() == ov.key && (app.get_option(ov.flag)->count() > 0 || o.config_path.empty()))
        throw config::ConfigError("", std::string(ov.flag) + " (" + ov.key + ")", e.reason());
    throw config::ConfigError(o.config_path, e.key(), e.reason());
  }
  if (o.cfg.server.listen.rfind("tcp:", 0) == 0) o.cfg.server.listen = o.cfg.server.listen.substr(4);
  if (o.exit_after_plan && o.plan_path.empty()) fail("--exit-after-plan needs --plan FILE");
}

std::vector<std::uint8_t> read_file(const std::string& path, const char* what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(std::string(what) + " " + path + ": cannot open: " + std::strerror(errno));
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// --plan / --model: fills the store's staged slot (the same path the command server takes).
void stage_plan(const AppOptions& o) {
  rt::LoadedPlan* slot = g_store.acquire_staged();
  if (!slot) fail("internal: staged plan slot busy");
  const auto bytes = read_file(o.plan_path, "plan");
  plan::PlanError pe;
  if (!plan::parse(bytes, slot->plan, pe)) {
    g_store.release_staged();
    fail("plan " + o.plan_path + ": " + std::string(pe.field) + ": " + std::string(pe.reason));
  }
  slot->plan_fingerprint = rt::plan_fingerprint(bytes);
  slot->has_model = false;
  if (!o.model_path.empty()) {
    const auto mbytes = read_file(o.model_path, "model");
    model::ModelError me;
    if (!model::parse(mbytes, slot->model, me)) {
      g_store.release_staged();
      fail("model " + o.model_path + ": " + std::string(me.field) + ": " + std::string(me.reason));
    }
    slot->has_model = true;
  }
  rt::prepare_upload(*slot, o.cfg.controller.plan_limits());  // a refusal is the upload's answer in the loop
  g_store.mark_posted();
}

// mlockall, SCHED_FIFO, affinity (lancio/rt/periodic_timer.hpp), with a warning for each step refused.
void setup_realtime(const AppOptions& o) {
  if (o.no_realtime) return;
  const rt::RealtimeSetup r =
      rt::setup_realtime(o.cfg.realtime.priority, o.cfg.realtime.cpu, o.cfg.realtime.lock_memory);
  if (r.mlock_errno != 0)
    std::fprintf(stderr, "lancio-rt: warning: mlockall failed (%s): page faults may delay ticks\n", std::strerror(r.mlock_errno));
  if (!r.fifo)
    std::fprintf(stderr,
                 "lancio-rt: warning: SCHED_FIFO priority %d not permitted: running with normal scheduling\n",
                 o.cfg.realtime.priority);
  if (o.cfg.realtime.cpu >= 0 && !r.pinned)
    std::fprintf(stderr, "lancio-rt: warning: cannot pin the loop to CPU %d\n", o.cfg.realtime.cpu);
}

using rt::mono_ns;

// Lockstep: TICK for the tick just run, then receive until its TICK_DONE (bounded). Real-time safe.
// Returns ok, timeout (no TICK_DONE in time), or the bus error that kept the TICK from going out.
Errc lockstep_exchange(can::Bus& bus, rt::Controller& c, std::uint32_t tick, std::uint32_t dt_us, int timeout_ms,
                       rt::CanLogRing* log) {
  const can::Frame f = can::encode(can::TickFrame{tick, dt_us});
  const auto sent = bus.send(std::span<const can::Frame>(&f, 1));
  if (log && sent.ok() && sent.value() == 1) (void)log->push({rt::realtime_now_ns(), f, true, false});
  if (!sent.ok() || sent.value() != 1) {
    // No TICK went out (interface down, queue full), so no TICK_DONE will come: wait one period before the
    // next tick instead of spinning (the loop would otherwise tick as fast as the CPU allows).
    const timespec period{0, static_cast<long>(dt_us) * 1000};
    (void)clock_nanosleep(CLOCK_MONOTONIC, 0, &period, nullptr);
    return sent.ok() ? Errc::would_block : sent.error();
  }
  const std::int64_t deadline = mono_ns() + static_cast<std::int64_t>(timeout_ms) * 1000000;
  for (;;) {
    c.drain();
    if (c.boards().tick_done_seen(tick)) return Errc::ok;
    const std::int64_t left = deadline - mono_ns();
    if (left <= 0 || g_stop.load()) return Errc::timeout;
    (void)bus.wait_readable(left);
  }
}

int run(const AppOptions& o) {
  const rt::RtConfig& config = o.cfg.controller;
  const bool lockstep = o.cfg.bus.mode == "lockstep";
  socketcan::Options bus_opts;
  auto opened = socketcan::SocketCanBus::open(o.cfg.bus.can, bus_opts);
  if (!opened) {
    std::fprintf(stderr, "lancio-rt: %s\n", std::string(socketcan::SocketCanBus::last_open_error()).c_str());
    return 1;
  }
  can::Bus& bus = *opened.value();

  rt::TelemetryWriter telemetry(g_telemetry);
  telemetry.start({o.cfg.telemetry.file, o.cfg.telemetry.csv, 20});
  rt::CanLogWriter can_writer(g_can_log);
  rt::CanLogRing* can_log = nullptr;
  if (!o.cfg.bus.log_can.empty()) {
    can_writer.start(o.cfg.bus.log_can, o.cfg.bus.can);
    can_log = &g_can_log;
  }

  auto controller = std::make_unique<rt::Controller>(bus, g_store, &g_mailbox, &g_telemetry, can_log);
  controller->configure(config);
  char why[512];
  std::fprintf(stderr, "lancio-rt: discovering boards 1-8 on %s (%s mode)\n", o.cfg.bus.can.c_str(),
               o.cfg.bus.mode.c_str());
  if (!controller->discover(why)) {
    std::fprintf(stderr, "lancio-rt: discovery failed on %s: %s\n", o.cfg.bus.can.c_str(), why);
    telemetry.stop();
    can_writer.stop();
    return 1;
  }
  for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
    const auto& info = controller->boards().board(b).info;
    std::fprintf(stderr, "lancio-rt: board %u: type %u fw %u.%u build %u\n", b, static_cast<unsigned>(info.type),
                 info.fw_major, info.fw_minor, info.build);
  }

#ifdef LANCIO_RT_HAVE_SERVER
  std::unique_ptr<rt::CommandServer> server;
  if (!o.cfg.server.socket.empty() || !o.cfg.server.listen.empty()) {
    rt::CommandServerConfig sc;
    sc.unix_path = o.cfg.server.socket;
    sc.tcp_listen = o.cfg.server.listen;
    sc.key_path = o.cfg.server.key;
    sc.limits = config.plan_limits();
    sc.first_message_timeout = std::chrono::milliseconds(static_cast<long>(o.cfg.server.first_message_timeout_s * 1000));
    sc.idle_timeout = std::chrono::milliseconds(static_cast<long>(o.cfg.server.idle_timeout_s * 1000));
    sc.max_clients = o.cfg.server.max_clients;
    sc.reserved_clients = o.cfg.server.reserved_clients;
    // The server forgets sequences when it restarts. Hosts sign with wall-clock nanoseconds, so starting from our
    // own wall clock refuses any signed message recorded before this start (a host whose clock is behind is told
    // so by the "replayed sequence" reason: keep both clocks on NTP).
    if (!o.cfg.server.key.empty()) sc.initial_sequence = static_cast<std::uint64_t>(rt::realtime_now_ns());
    // In lockstep under user-mode Linux a loop answer may take longer than on a robot.
    if (lockstep) sc.loop_timeout = std::chrono::milliseconds(10000);
    server = std::make_unique<rt::CommandServer>(sc, g_mailbox, g_store);
    server->start();
    telemetry.set_subscriber([s = server.get()](std::span<const rt::TelemetryRecord> r) { return s->publish(r); });
    std::fprintf(stderr, "lancio-rt: command server on %s%s%s\n", o.cfg.server.socket.c_str(),
                 o.cfg.server.socket.empty() || o.cfg.server.listen.empty() ? "" : " and ",
                 o.cfg.server.listen.c_str());
  }
#else
  if (!o.cfg.server.socket.empty() || !o.cfg.server.listen.empty())
    std::fprintf(stderr, "lancio-rt: warning: built without the command server (firmware/server): --socket/--listen ignored\n");
#endif

  bool plan_staged = false;
  if (!o.plan_path.empty()) {
    stage_plan(o);
    plan_staged = true;
  }

  // Log lines of the loop are printed by this thread (no stdio on the loop thread).
  std::atomic<bool> logger_run{true};
  std::thread logger([&] {
    while (logger_run.load()) {
      print_log();
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  setup_realtime(o);

  const std::int64_t period_ns = static_cast<std::int64_t>(config.dt_us) * 1000;
  rt::PeriodicTimer timer(period_ns, mono_ns());  // absolute deadlines (realtime mode)
  const std::int64_t t0 = timer.deadline_ns();
  if (!controller->begin(0)) {
    std::fprintf(stderr, "lancio-rt: could not send the board configuration on %s\n", o.cfg.bus.can.c_str());
  }
  if (lockstep)
    (void)lockstep_exchange(bus, *controller, 0, config.dt_us, o.cfg.bus.lockstep_timeout_ms, can_log);

  rt::State last_state = controller->state();
  rt::FaultCode last_fault = rt::FaultCode::none;
  bool plan_started = false;
  int exit_code = 0;
  std::uint64_t ready_ticks = 0;
  for (;;) {
    if (g_stop.load()) break;
    bool overrun = false;
    std::int64_t now;
    if (lockstep) {
      now = static_cast<std::int64_t>(controller->ticks()) * period_ns;
    } else {
      now = mono_ns();
      if (const std::int64_t missed = timer.skip_missed(now); missed > 0) {  // count and skip, never burst
        controller->add_overruns(static_cast<std::uint64_t>(missed));
        overrun = true;
      }
      now -= t0;
    }
    (void)controller->tick(now, overrun);

    const rt::State st = controller->state();
    if (st != last_state) {
      loop_log("tick %llu: %s -> %s", static_cast<unsigned long long>(controller->ticks()),
               std::string(rt::to_string(last_state)).c_str(), std::string(rt::to_string(st)).c_str());
      last_state = st;
    }
    if (controller->supervisor().fault().code != last_fault) {
      last_fault = controller->supervisor().fault().code;
      if (last_fault != rt::FaultCode::none)
        loop_log("FAULT %s: %s", std::string(rt::to_string(last_fault)).c_str(), controller->supervisor().fault().reason);
    }
    if (o.exit_when_ready && st == rt::State::ready && ++ready_ticks > 20) break;
    if (plan_staged && !plan_started && st == rt::State::ready) {
      const rt::Response up = controller->handle({rt::RequestType::upload, 1});
      if (!up.accepted) {
        loop_log("%s", up.reason);
        exit_code = 2;
        break;
      }
      const rt::Response go = controller->handle({rt::RequestType::start, 2});
      if (!go.accepted) {
        loop_log("%s", go.reason);
        exit_code = 2;
        break;
      }
      plan_started = true;
      loop_log("plan started: %d steps, release step %d, hand-open at step %d", g_store.active().plan.steps,
               g_store.active().plan.release_step, controller->executor().hand_open_step());
    }
    if (o.exit_after_plan && plan_started) {
      if (st == rt::State::fault) {
        exit_code = 3;
        break;
      }
      if (st == rt::State::holding && controller->plan_done_tick() != 0 &&
          controller->ticks() - controller->plan_done_tick() >= static_cast<std::uint64_t>(config.steps_for(o.hold_after_plan_s)))
        break;
    }
    if (o.max_ticks != 0 && controller->ticks() >= o.max_ticks) break;

    if (lockstep) {
      const Errc ls = lockstep_exchange(bus, *controller, static_cast<std::uint32_t>(controller->ticks()),
                                        config.dt_us, o.cfg.bus.lockstep_timeout_ms, can_log);
      if (ls != Errc::ok && !g_stop.load()) {
        char reason[96];
        const auto tick = static_cast<unsigned long long>(controller->ticks());
        if (ls == Errc::timeout) {
          std::snprintf(reason, sizeof reason, "no TICK_DONE for tick %llu within %d ms", tick,
                        o.cfg.bus.lockstep_timeout_ms);
          controller->latch_fault(rt::FaultCode::lockstep_timeout, reason);
        } else {
          // The TICK itself could not be sent: say why (an interface down is that fault, not a timeout).
          std::snprintf(reason, sizeof reason, "TICK for tick %llu not sent: %s", tick, std::string(to_string(ls)).c_str());
          controller->latch_fault(ls == Errc::interface_down || ls == Errc::interface_missing ? rt::FaultCode::interface_down
                                  : ls == Errc::bus_off                                     ? rt::FaultCode::bus_off
                                                                                            : rt::FaultCode::lockstep_timeout,
                                  reason);
        }
      }
    } else {
      timer.sleep_to_next([] { return g_stop.load(); });
    }
  }

  // Safe stop: zero velocities, hold; in lockstep one more TICK so the simulator applies it.
  (void)controller->safe_stop();
  if (lockstep)
    (void)lockstep_exchange(bus, *controller, static_cast<std::uint32_t>(controller->ticks() + 1),
                            config.dt_us, o.cfg.bus.lockstep_timeout_ms, can_log);
  logger_run.store(false);
  logger.join();
  print_log();
#ifdef LANCIO_RT_HAVE_SERVER
  if (server) {
    telemetry.clear_subscriber();
    server->stop();
  }
#endif
  telemetry.stop();
  can_writer.stop();
  rt::StatusReport s;
  controller->fill_status(s);
  std::fprintf(stderr,
               "lancio-rt: stopped after %llu ticks: state %s, fault %s%s%s, overruns %llu, telemetry %llu written / "
               "%llu dropped, CAN log drops %llu; implausible readings dropped: %llu joint, %llu palm, %llu status; "
               "foreign master frames %llu; resent commands %llu\n",
               static_cast<unsigned long long>(s.tick), std::string(rt::to_string(controller->state())).c_str(),
               std::string(rt::to_string(s.fault)).c_str(), s.fault_reason[0] ? ": " : "", s.fault_reason,
               static_cast<unsigned long long>(s.overruns), static_cast<unsigned long long>(telemetry.written()),
               static_cast<unsigned long long>(s.telemetry_drops), static_cast<unsigned long long>(s.can_log_drops),
               static_cast<unsigned long long>(s.implausible_joint), static_cast<unsigned long long>(s.implausible_palm),
               static_cast<unsigned long long>(s.unconfirmed_status), static_cast<unsigned long long>(s.foreign_frames),
               static_cast<unsigned long long>(s.resent_commands));
  return exit_code;
}

}  // namespace

int main(int argc, char** argv) {
  AppOptions o;
  config::RtConfigFile flags;  // the values of the flags given (the defaults otherwise)
  CLI::App app{"lancio-rt: the real-time controller of the lancio arm (bus master on SocketCAN)"};
  app.set_version_flag("--version", "lancio-rt " LANCIO_VERSION);  // the project's (or the package's) version
  app.add_option("--config", o.config_path, "TOML configuration file (flags override it)");
  app.add_option("--can", flags.bus.can, "CAN interface")->capture_default_str();
  app.add_option("--mode", flags.bus.mode,
                 "realtime (absolute deadlines) | lockstep (HIL: TICK / TICK_DONE with lancio-sim)")
      ->capture_default_str();
  app.add_option("--period-ms", flags.bus.period_ms, "control period, whole ms (plans must use the same dt)")
      ->capture_default_str();
  app.add_option("--socket", flags.server.socket, "UNIX socket of the command server (mode 0660)");
  app.add_option("--listen", flags.server.listen, "TCP listen address tcp:HOST:PORT (needs --key)");
  app.add_option("--key", flags.server.key, "HMAC key file for TCP (32 raw bytes or 64 hex chars)");
  app.add_option("--telemetry", flags.telemetry.file,
                 "binary telemetry file (convert with lancio-rt-telemetry)");
  app.add_option("--telemetry-csv", flags.telemetry.csv, "telemetry as CSV, written live");
  app.add_option("--log-can", flags.bus.log_can, "log every frame sent and received in candump -l format");
  app.add_option("--lockstep-timeout-ms", flags.bus.lockstep_timeout_ms,
                 "lockstep: wait this long for TICK_DONE")
      ->capture_default_str();
  app.add_option("--priority", flags.realtime.priority, "SCHED_FIFO priority of the loop")
      ->capture_default_str();
  app.add_option("--cpu", flags.realtime.cpu, "pin the loop to this CPU (-1: no affinity)")
      ->capture_default_str();
  app.add_flag("--no-realtime", o.no_realtime, "do not try SCHED_FIFO / mlockall / affinity");
  app.add_flag("--check-config", o.check_config,
               "load and validate --config and the flags, print the result, exit (0 = valid); touches no bus");
  auto* dev = "Development / tests";
  app.add_option("--plan", o.plan_path, "run this plan file once ready (as an upload + start would)")->group(dev);
  app.add_option("--model", o.model_path, "the model file of --plan (in-loop prediction)")->group(dev);
  app.add_flag("--exit-after-plan", o.exit_after_plan, "exit once the --plan ran and held (exit 3 on a fault)")->group(dev);
  app.add_option("--hold-after-plan-s", o.hold_after_plan_s, "hold this long after the plan before exiting")->group(dev);
  app.add_option("--max-ticks", o.max_ticks, "exit after this many ticks")->group(dev);
  app.add_flag("--exit-when-ready", o.exit_when_ready, "exit once holding at the setup posture")->group(dev);
  CLI11_PARSE(app, argc, argv);

  try {
    configure(app, flags, o);
    if (o.check_config) {
      const config::RtConfigFile& c = o.cfg;
      std::printf(
          "lancio-rt: configuration %s is valid: can %s, %s mode, period %g ms, socket '%s'%s%s, telemetry "
          "'%s'\n",
          o.config_path.empty() ? "(defaults + flags)" : o.config_path.c_str(), c.bus.can.c_str(),
          c.bus.mode.c_str(), c.bus.period_ms, c.server.socket.c_str(),
          c.server.listen.empty() ? "" : ", listen ", c.server.listen.c_str(), c.telemetry.file.c_str());
      return 0;
    }
    return run(o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lancio-rt: %s\n", e.what());
    return 1;
  }
}
