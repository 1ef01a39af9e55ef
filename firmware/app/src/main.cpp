// lancio-rt: the real-time controller (firmware/README.md). Flags + TOML config, then App: start-up
// (discover, configure, the threads: telemetry writer, CAN log writer, command server, a logger), the loop
// (rt::Loop, lancio/rt/loop.hpp: absolute deadlines or HIL lockstep), SIGINT/SIGTERM safe stop.
#include <CLI/CLI.hpp>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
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
#include "lancio/rt/command_server.hpp"
#include "lancio/rt/controller.hpp"
#include "lancio/rt/loop.hpp"
#include "lancio/rt/loop_log.hpp"
#include "lancio/rt/mailbox.hpp"
#include "lancio/rt/periodic_timer.hpp"
#include "lancio/rt/telemetry.hpp"
#include "lancio/socketcan/socketcan_bus.hpp"

namespace {

using namespace lancio;

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) {
  g_stop.store(true);
}

// Everything big lives in static storage: the loop never allocates.
rt::PlanStore g_store;
rt::Mailbox g_mailbox(&g_store);
rt::TelemetryRing g_telemetry;
rt::CanLogRing g_can_log;
rt::LoopLog g_log;  // the loop's log lines, printed by the logger thread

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

[[noreturn]] void fail(const std::string& msg) {
  throw std::runtime_error(msg);
}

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
    {"--sim-reset", "bus.sim_reset",
     [](config::RtConfigFile& t, const config::RtConfigFile& f) { t.bus.sim_reset = f.bus.sim_reset; }},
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
    std::fprintf(stderr, "lancio-rt: warning: mlockall failed (%s): page faults may delay ticks\n",
                 std::strerror(r.mlock_errno));
  if (!r.fifo)
    std::fprintf(stderr,
                 "lancio-rt: warning: SCHED_FIFO priority %d not permitted: running with normal scheduling\n",
                 o.cfg.realtime.priority);
  if (o.cfg.realtime.cpu >= 0 && !r.pinned)
    std::fprintf(stderr, "lancio-rt: warning: cannot pin the loop to CPU %d\n", o.cfg.realtime.cpu);
}

// lancio-rt from the bus to the safe stop. setup(): the bus, the writer threads, the controller, discovery,
// the command server, the --plan, the logger thread, the signals, real-time scheduling, the boards'
// configuration. loop(): rt::Loop (lancio/rt/loop.hpp) in the bus mode's pace. shutdown(): the safe stop, the
// threads, the stop line.
class App {
 public:
  explicit App(const AppOptions& o)
      : o_(o),
        config_(o.cfg.controller),
        lockstep_(o.cfg.bus.mode == "lockstep"),
        telemetry_(g_telemetry),
        can_writer_(g_can_log) {}
  ~App() {
    logger_run_.store(false);
    if (logger_.joinable()) logger_.join();
  }
  App(const App&) = delete;
  App& operator=(const App&) = delete;

  // Start-up, not real-time. false: lancio-rt cannot run (said why on stderr; what was started is stopped).
  // Throws std::runtime_error for a --plan or --model it cannot read.
  bool setup() {
    if (!open_bus()) return false;
    telemetry_.start({o_.cfg.telemetry.file, o_.cfg.telemetry.csv, 20});
    if (!o_.cfg.bus.log_can.empty()) {
      can_writer_.start(o_.cfg.bus.log_can, o_.cfg.bus.can);
      can_log_ = &g_can_log;
    }
    controller_ = std::make_unique<rt::Controller>(*bus_, g_store, &g_mailbox, &g_telemetry, can_log_,
                                                   rt::Clocks{&rt::mono_ns, &rt::realtime_now_ns});
    controller_->configure(config_);
    if (!discover()) {
      telemetry_.stop();
      can_writer_.stop();
      return false;
    }
    start_server();
    if (!o_.plan_path.empty()) stage_plan(o_);
    // Log lines of the loop are printed by this thread (no stdio on the loop thread).
    logger_ = std::thread([this] {
      while (logger_run_.load()) {
        g_log.write_pending(stderr);
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    });
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    setup_realtime(o_);
    if (lockstep_)
      pacer_ = std::make_unique<rt::LockstepPacer>(*bus_, config_.dt_us, o_.cfg.bus.lockstep_timeout_ms,
                                                   can_log_, g_stop);
    else
      pacer_ = std::make_unique<rt::RealtimePacer>(static_cast<std::int64_t>(config_.dt_us) * 1000, g_stop);
    if (!controller_->begin(0))
      std::fprintf(stderr, "lancio-rt: could not send the board configuration on %s\n",
                   o_.cfg.bus.can.c_str());
    pacer_->begin(*controller_);
    return true;
  }

  // The loop, until SIGINT/SIGTERM or a development flag ends it: the exit code.
  int loop() {
    rt::DevRunOptions d;
    d.plan_staged = !o_.plan_path.empty();
    d.exit_after_plan = o_.exit_after_plan;
    d.hold_after_plan_ticks = static_cast<std::uint64_t>(config_.steps_for(o_.hold_after_plan_s));
    d.max_ticks = o_.max_ticks;
    d.exit_when_ready = o_.exit_when_ready;
    rt::DevRun dev(d, g_store);
    const bool any_dev = d.plan_staged || d.exit_after_plan || d.max_ticks != 0 || d.exit_when_ready;
    rt::Loop loop(*controller_, g_log, *pacer_, g_stop, any_dev ? &dev : nullptr);
    return loop.run();
  }

  // Safe stop (zero velocities, hold; in lockstep one more TICK so that the simulator applies it), then the
  // threads, then the stop line.
  void shutdown() {
    (void)controller_->safe_stop();
    pacer_->after_stop(*controller_);
    logger_run_.store(false);
    logger_.join();
    g_log.write_pending(stderr);
    if (server_) {
      telemetry_.clear_subscriber();
      server_->stop();
    }
    telemetry_.stop();
    can_writer_.stop();
    print_stop_line();
  }

 private:
  bool open_bus() {
    auto opened = socketcan::SocketCanBus::open(o_.cfg.bus.can, socketcan::Options{});
    if (!opened) {
      std::fprintf(stderr, "lancio-rt: %s\n",
                   std::string(socketcan::SocketCanBus::last_open_error()).c_str());
      return false;
    }
    bus_ = std::move(opened.value());
    return true;
  }

  bool discover() {
    char why[512];
    std::fprintf(stderr, "lancio-rt: discovering boards 1-8 on %s (%s mode)\n", o_.cfg.bus.can.c_str(),
                 o_.cfg.bus.mode.c_str());
    if (!controller_->discover(why)) {
      std::fprintf(stderr, "lancio-rt: discovery failed on %s: %s\n", o_.cfg.bus.can.c_str(), why);
      return false;
    }
    for (std::uint8_t b = can::kFirstBoard; b <= can::kLastBoard; ++b) {
      const auto& info = controller_->boards().board(b).info;
      std::fprintf(stderr, "lancio-rt: board %u: type %u fw %u.%u build %u\n", b,
                   static_cast<unsigned>(info.type), info.fw_major, info.fw_minor, info.build);
    }
    return true;
  }

  void start_server() {
    const bool wanted = !o_.cfg.server.socket.empty() || !o_.cfg.server.listen.empty();
    if (!wanted) return;
    rt::CommandServerConfig sc;
    sc.unix_path = o_.cfg.server.socket;
    sc.tcp_listen = o_.cfg.server.listen;
    sc.key_path = o_.cfg.server.key;
    sc.limits = config_.plan_limits();
    sc.first_message_timeout =
        std::chrono::milliseconds(static_cast<long>(o_.cfg.server.first_message_timeout_s * 1000));
    sc.idle_timeout = std::chrono::milliseconds(static_cast<long>(o_.cfg.server.idle_timeout_s * 1000));
    sc.max_clients = o_.cfg.server.max_clients;
    sc.reserved_clients = o_.cfg.server.reserved_clients;
    // The server forgets sequences when it restarts. Hosts sign with wall-clock nanoseconds, so starting from
    // our own wall clock refuses any signed message recorded before this start (a host whose clock is behind
    // is told so by the "replayed sequence" reason: keep both clocks on NTP).
    if (!o_.cfg.server.key.empty()) sc.initial_sequence = static_cast<std::uint64_t>(rt::realtime_now_ns());
    // In lockstep under user-mode Linux a loop answer may take longer than on a robot.
    if (lockstep_) sc.loop_timeout = std::chrono::milliseconds(10000);
    server_ = std::make_unique<rt::CommandServer>(sc, g_mailbox, g_store);
    server_->start();
    telemetry_.set_subscriber(
        [s = server_.get()](std::span<const rt::TelemetryRecord> r) { return s->publish(r); });
    std::fprintf(stderr, "lancio-rt: command server on %s%s%s\n", o_.cfg.server.socket.c_str(),
                 o_.cfg.server.socket.empty() || o_.cfg.server.listen.empty() ? "" : " and ",
                 o_.cfg.server.listen.c_str());
  }

  void print_stop_line() {
    rt::StatusReport s;
    controller_->fill_status(s);
    std::fprintf(
        stderr,
        "lancio-rt: stopped after %llu ticks: state %s, fault %s%s%s, overruns %llu, telemetry %llu written "
        "/ %llu dropped, CAN log drops %llu; implausible readings dropped: %llu joint, %llu palm, %llu "
        "status; foreign master frames %llu; resent commands %llu\n",
        static_cast<unsigned long long>(s.tick), std::string(rt::to_string(controller_->state())).c_str(),
        std::string(rt::to_string(s.fault)).c_str(), s.fault_reason[0] ? ": " : "", s.fault_reason,
        static_cast<unsigned long long>(s.overruns), static_cast<unsigned long long>(telemetry_.written()),
        static_cast<unsigned long long>(s.telemetry_drops), static_cast<unsigned long long>(s.can_log_drops),
        static_cast<unsigned long long>(s.implausible_joint),
        static_cast<unsigned long long>(s.implausible_palm),
        static_cast<unsigned long long>(s.unconfirmed_status),
        static_cast<unsigned long long>(s.foreign_frames),
        static_cast<unsigned long long>(s.resent_commands));
  }

  const AppOptions& o_;
  const rt::RtConfig& config_;
  const bool lockstep_;
  std::unique_ptr<socketcan::SocketCanBus> bus_;
  rt::TelemetryWriter telemetry_;
  rt::CanLogWriter can_writer_;
  rt::CanLogRing* can_log_ = nullptr;  // &g_can_log with --log-can
  std::unique_ptr<rt::Controller> controller_;
  std::unique_ptr<rt::CommandServer> server_;
  std::atomic<bool> logger_run_{true};
  std::thread logger_;
  std::unique_ptr<rt::Pacer> pacer_;
};

int run(const AppOptions& o) {
  App app(o);
  if (!app.setup()) return 1;
  const int exit_code = app.loop();
  app.shutdown();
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
  app.add_flag(
      "--sim-reset", flags.bus.sim_reset,
      "lockstep only: lancio-sim puts the arm back at its start state before every plan (SIM_RESET), "
      "so a plan's run depends on the plan alone (reproducible HIL babbling)");
  app.add_option("--priority", flags.realtime.priority, "SCHED_FIFO priority of the loop")
      ->capture_default_str();
  app.add_option("--cpu", flags.realtime.cpu, "pin the loop to this CPU (-1: no affinity)")
      ->capture_default_str();
  app.add_flag("--no-realtime", o.no_realtime, "do not try SCHED_FIFO / mlockall / affinity");
  app.add_flag(
      "--check-config", o.check_config,
      "load and validate --config and the flags, print the result, exit (0 = valid); touches no bus");
  auto* dev = "Development / tests";
  app.add_option("--plan", o.plan_path, "run this plan file once ready (as an upload + start would)")
      ->group(dev);
  app.add_option("--model", o.model_path, "the model file of --plan (in-loop prediction)")->group(dev);
  app.add_flag("--exit-after-plan", o.exit_after_plan,
               "exit once the --plan ran and held (exit 3 on a fault)")
      ->group(dev);
  app.add_option("--hold-after-plan-s", o.hold_after_plan_s, "hold this long after the plan before exiting")
      ->group(dev);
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
