// lancio-rt: the real-time controller (firmware/README.md). Flags + TOML config, lifecycle (discover, configure,
// hold at setup, plans, hold, fault, reset), the loop (absolute deadlines or HIL lockstep), the threads
// (telemetry writer, CAN log writer, command server, a logger), SIGINT/SIGTERM safe stop.
#define TOML_HEADER_ONLY 1
#include <CLI/CLI.hpp>
#include <toml++/toml.h>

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
#include "lancio/rt/can_log.hpp"
#include "lancio/rt/config.hpp"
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
  std::string can = "vcan0";
  std::string mode = "realtime";
  double period_ms = 10;
  std::string socket_path;
  std::string listen;
  std::string key_path;
  std::string telemetry_path;
  std::string telemetry_csv;
  std::string log_can;
  int lockstep_timeout_ms = 1000;
  // Command server connections (CommandServerConfig).
  double first_message_timeout_s = 5, idle_timeout_s = 300;
  int max_clients = 32, reserved_clients = 8;
  int rt_priority = 80;
  int cpu = -1;
  bool lock_memory = true;
  bool no_realtime = false;
  // Dev / tests.
  std::string plan_path;
  std::string model_path;
  bool exit_after_plan = false;
  double hold_after_plan_s = 0.5;
  std::uint64_t max_ticks = 0;
  bool exit_when_ready = false;
  bool check_config = false;
};

[[noreturn]] void fail(const std::string& msg) { throw std::runtime_error(msg); }

template <std::size_t N>
void read_array(const toml::table& t, const char* key, std::array<double, N>& out, const std::string& where) {
  const toml::node* n = t.get(key);
  if (!n) return;
  const toml::array* a = n->as_array();
  if (!a || a->size() != N) fail(where + "." + key + ": expected an array of " + std::to_string(N) + " numbers");
  for (std::size_t i = 0; i < N; ++i) {
    const auto v = (*a)[i].value<double>();
    if (!v) fail(where + "." + key + "[" + std::to_string(i) + "]: not a number");
    out[i] = *v;
  }
}
template <typename T>
void read_value(const toml::table& t, const char* key, T& out, const std::string& where) {
  const toml::node* n = t.get(key);
  if (!n) return;
  const auto v = n->value<T>();
  if (!v) fail(where + "." + key + ": wrong type");
  out = *v;
}
void check_keys(const toml::table& t, const std::string& where, std::initializer_list<const char*> known) {
  for (const auto& [k, v] : t) {
    bool ok = false;
    for (const char* name : known) ok = ok || k.str() == name;
    if (!ok) fail("config: unknown key " + where + (where.empty() ? "" : ".") + std::string(k.str()));
  }
}
const toml::table* section(const toml::table& root, const char* name) {
  const toml::node* n = root.get(name);
  if (!n) return nullptr;
  if (!n->as_table()) fail(std::string("config: [") + name + "] must be a table");
  return n->as_table();
}

void load_config(const std::string& path, AppOptions& o, rt::RtConfig& c) {
  toml::table root;
  try {
    root = toml::parse_file(path);
  } catch (const toml::parse_error& e) {
    fail("config " + path + ": " + std::string(e.description()) + " at line " +
         std::to_string(e.source().begin.line));
  }
  check_keys(root, "", {"bus", "server", "telemetry", "realtime", "arm", "hand", "safety", "setup", "discovery"});
  if (const auto* t = section(root, "bus")) {
    check_keys(*t, "bus", {"can", "mode", "period_ms", "log_can", "lockstep_timeout_ms"});
    read_value(*t, "can", o.can, "bus");
    read_value(*t, "mode", o.mode, "bus");
    read_value(*t, "period_ms", o.period_ms, "bus");
    read_value(*t, "log_can", o.log_can, "bus");
    std::int64_t v = o.lockstep_timeout_ms;
    read_value(*t, "lockstep_timeout_ms", v, "bus");
    o.lockstep_timeout_ms = static_cast<int>(v);
  }
  if (const auto* t = section(root, "server")) {
    check_keys(*t, "server",
               {"socket", "listen", "key", "first_message_timeout_s", "idle_timeout_s", "max_clients",
                "reserved_clients"});
    read_value(*t, "socket", o.socket_path, "server");
    read_value(*t, "listen", o.listen, "server");
    read_value(*t, "key", o.key_path, "server");
    read_value(*t, "first_message_timeout_s", o.first_message_timeout_s, "server");
    read_value(*t, "idle_timeout_s", o.idle_timeout_s, "server");
    std::int64_t v = o.max_clients;
    read_value(*t, "max_clients", v, "server");
    o.max_clients = static_cast<int>(v);
    v = o.reserved_clients;
    read_value(*t, "reserved_clients", v, "server");
    o.reserved_clients = static_cast<int>(v);
  }
  if (const auto* t = section(root, "telemetry")) {
    check_keys(*t, "telemetry", {"file", "csv"});
    read_value(*t, "file", o.telemetry_path, "telemetry");
    read_value(*t, "csv", o.telemetry_csv, "telemetry");
  }
  if (const auto* t = section(root, "realtime")) {
    check_keys(*t, "realtime", {"priority", "cpu", "lock_memory"});
    std::int64_t v = o.rt_priority;
    read_value(*t, "priority", v, "realtime");
    o.rt_priority = static_cast<int>(v);
    v = o.cpu;
    read_value(*t, "cpu", v, "realtime");
    o.cpu = static_cast<int>(v);
    read_value(*t, "lock_memory", o.lock_memory, "realtime");
  }
  if (const auto* t = section(root, "arm")) {
    check_keys(*t, "arm", {"setup_deg", "setup_palm", "soft_min_deg", "soft_max_deg", "max_velocity_deg_s",
                           "max_torque_nm", "acceleration_deg_s2", "velocity_timeout_ms"});
    read_array(*t, "setup_deg", c.setup_deg, "arm");
    read_array(*t, "setup_palm", c.setup_palm, "arm");
    read_array(*t, "soft_min_deg", c.soft_min_deg, "arm");
    read_array(*t, "soft_max_deg", c.soft_max_deg, "arm");
    read_array(*t, "max_velocity_deg_s", c.max_velocity_deg_s, "arm");
    read_array(*t, "max_torque_nm", c.max_torque_nm, "arm");
    read_value(*t, "acceleration_deg_s2", c.acceleration_deg_s2, "arm");
    std::int64_t v = c.velocity_timeout_ms;
    read_value(*t, "velocity_timeout_ms", v, "arm");
    if (v < 1 || v > 32767) fail("arm.velocity_timeout_ms: must be 1..32767");
    c.velocity_timeout_ms = static_cast<std::int16_t>(v);
  }
  if (const auto* t = section(root, "hand")) {
    check_keys(*t, "hand", {"open_deg", "open_speed_deg_s", "closed_deg", "close_speed_deg_s"});
    read_array(*t, "open_deg", c.hand_open_deg, "hand");
    read_value(*t, "open_speed_deg_s", c.hand_open_speed_deg_s, "hand");
    read_array(*t, "closed_deg", c.hand_closed_deg, "hand");
    read_value(*t, "close_speed_deg_s", c.hand_close_speed_deg_s, "hand");
  }
  if (const auto* t = section(root, "safety")) {
    check_keys(*t, "safety",
               {"zone_x", "zone_y", "zone_z", "silence_ticks", "model_deviation_m", "require_tracker",
                "tracker_silence_ticks", "fault_on_error_warning", "tx_fail_ticks", "implausible_readings",
                "reading_speed_factor", "reading_slack_deg", "palm_max_speed_m_s", "palm_slack_m"});
    std::array<double, 2> z{c.zone_x_min, c.zone_x_max};
    read_array(*t, "zone_x", z, "safety");
    c.zone_x_min = z[0], c.zone_x_max = z[1];
    z = {c.zone_y_min, c.zone_y_max};
    read_array(*t, "zone_y", z, "safety");
    c.zone_y_min = z[0], c.zone_y_max = z[1];
    z = {c.zone_z_min, c.zone_z_max};
    read_array(*t, "zone_z", z, "safety");
    c.zone_z_min = z[0], c.zone_z_max = z[1];
    std::int64_t v = c.silence_ticks;
    read_value(*t, "silence_ticks", v, "safety");
    c.silence_ticks = static_cast<int>(v);
    read_value(*t, "model_deviation_m", c.model_deviation_m, "safety");
    read_value(*t, "require_tracker", c.require_tracker, "safety");
    v = c.tracker_silence_ticks;
    read_value(*t, "tracker_silence_ticks", v, "safety");
    c.tracker_silence_ticks = static_cast<int>(v);
    read_value(*t, "fault_on_error_warning", c.fault_on_error_warning, "safety");
    v = c.tx_fail_ticks;
    read_value(*t, "tx_fail_ticks", v, "safety");
    c.tx_fail_ticks = static_cast<int>(v);
    v = c.implausible_readings;
    read_value(*t, "implausible_readings", v, "safety");
    c.implausible_readings = static_cast<int>(v);
    read_value(*t, "reading_speed_factor", c.reading_speed_factor, "safety");
    read_value(*t, "reading_slack_deg", c.reading_slack_deg, "safety");
    read_value(*t, "palm_max_speed_m_s", c.palm_max_speed_m_s, "safety");
    read_value(*t, "palm_slack_m", c.palm_slack_m, "safety");
  }
  if (const auto* t = section(root, "setup")) {
    check_keys(*t, "setup", {"speed_deg_s", "tolerance_deg", "settle_ticks", "timeout_s", "configure_timeout_s"});
    read_value(*t, "speed_deg_s", c.setup_speed_deg_s, "setup");
    read_value(*t, "tolerance_deg", c.settle_tolerance_deg, "setup");
    std::int64_t v = c.settle_ticks;
    read_value(*t, "settle_ticks", v, "setup");
    c.settle_ticks = static_cast<int>(v);
    read_value(*t, "timeout_s", c.setup_timeout_s, "setup");
    read_value(*t, "configure_timeout_s", c.configure_timeout_s, "setup");
  }
  if (const auto* t = section(root, "discovery")) {
    check_keys(*t, "discovery", {"timeout_ms", "tries", "check_board_types", "listen_ms"});
    std::int64_t v = c.discovery_timeout_ms;
    read_value(*t, "timeout_ms", v, "discovery");
    c.discovery_timeout_ms = static_cast<int>(v);
    v = c.discovery_tries;
    read_value(*t, "tries", v, "discovery");
    c.discovery_tries = static_cast<int>(v);
    read_value(*t, "check_board_types", c.check_board_types, "discovery");
    v = c.foreign_master_listen_ms;
    read_value(*t, "listen_ms", v, "discovery");
    c.foreign_master_listen_ms = static_cast<int>(v);
  }
}

void validate_config(const AppOptions& o, const rt::RtConfig& c) {
  if (o.mode != "realtime" && o.mode != "lockstep") fail("--mode: '" + o.mode + "' is neither realtime nor lockstep");
  if (!(o.period_ms >= 1 && o.period_ms <= 100)) fail("--period-ms: must be within 1..100 ms");
  for (int j = 0; j < 7; ++j) {
    if (!(c.soft_min_deg[j] < c.soft_max_deg[j]))
      fail("arm.soft_min_deg/soft_max_deg: joint " + std::to_string(j) + " has min >= max");
    if (c.setup_deg[j] < c.soft_min_deg[j] || c.setup_deg[j] > c.soft_max_deg[j])
      fail("arm.setup_deg: joint " + std::to_string(j) + " outside its soft limits");
    if (!(c.max_velocity_deg_s[j] > 0) || !(c.max_torque_nm[j] > 0))
      fail("arm.max_velocity_deg_s / max_torque_nm: joint " + std::to_string(j) + " must be > 0");
  }
  if (!(c.zone_y_min < c.zone_y_max)) fail("safety.zone_y: min must be below max");
  if (c.silence_ticks < 1) fail("safety.silence_ticks: must be >= 1");
  if (c.implausible_readings < 1 || c.implausible_readings > 1000)
    fail("safety.implausible_readings: must be 1..1000");
  if (!(c.reading_speed_factor >= 1 && c.reading_speed_factor <= 100))
    fail("safety.reading_speed_factor: must be 1..100");
  if (!(c.reading_slack_deg >= 0 && c.reading_slack_deg <= 90))
    fail("safety.reading_slack_deg: must be 0..90");
  if (!(c.palm_max_speed_m_s > 0 && c.palm_max_speed_m_s <= 100))
    fail("safety.palm_max_speed_m_s: must be in (0, 100]");
  if (!(c.palm_slack_m >= 0 && c.palm_slack_m <= 1)) fail("safety.palm_slack_m: must be 0..1");
  if (c.foreign_master_listen_ms < 0 || c.foreign_master_listen_ms > 60000)
    fail("discovery.listen_ms: must be 0..60000");
  if (!(o.first_message_timeout_s > 0 && o.first_message_timeout_s <= 3600))
    fail("server.first_message_timeout_s: must be in (0, 3600]");
  if (!(o.idle_timeout_s >= 0 && o.idle_timeout_s <= 86400))
    fail("server.idle_timeout_s: must be 0..86400 (0: no limit)");
  if (o.max_clients < 2 || o.max_clients > 1024) fail("server.max_clients: must be 2..1024");
  if (o.reserved_clients < 1 || o.reserved_clients >= o.max_clients)
    fail("server.reserved_clients: must be 1..max_clients - 1");
  if (!(c.setup_speed_deg_s > 0)) fail("setup.speed_deg_s: must be > 0");
  if (!o.listen.empty() && o.key_path.empty()) fail("--listen needs --key FILE (TCP is signed with HMAC)");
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
  g_store.mark_posted();
}

// mlockall, SCHED_FIFO, affinity (lancio/rt/periodic_timer.hpp), with a warning for each step refused.
void setup_realtime(const AppOptions& o) {
  if (o.no_realtime) return;
  const rt::RealtimeSetup r = rt::setup_realtime(o.rt_priority, o.cpu, o.lock_memory);
  if (r.mlock_errno != 0)
    std::fprintf(stderr, "lancio-rt: warning: mlockall failed (%s): page faults may delay ticks\n", std::strerror(r.mlock_errno));
  if (!r.fifo)
    std::fprintf(stderr, "lancio-rt: warning: SCHED_FIFO priority %d not permitted: running with normal scheduling\n",
                 o.rt_priority);
  if (o.cpu >= 0 && !r.pinned) std::fprintf(stderr, "lancio-rt: warning: cannot pin the loop to CPU %d\n", o.cpu);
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

int run(const AppOptions& o, rt::RtConfig config) {
  const bool lockstep = o.mode == "lockstep";
  socketcan::Options bus_opts;
  auto opened = socketcan::SocketCanBus::open(o.can, bus_opts);
  if (!opened) {
    std::fprintf(stderr, "lancio-rt: %s\n", std::string(socketcan::SocketCanBus::last_open_error()).c_str());
    return 1;
  }
  can::Bus& bus = *opened.value();

  rt::TelemetryWriter telemetry(g_telemetry);
  telemetry.start({o.telemetry_path, o.telemetry_csv, 20});
  rt::CanLogWriter can_writer(g_can_log);
  rt::CanLogRing* can_log = nullptr;
  if (!o.log_can.empty()) {
    can_writer.start(o.log_can, o.can);
    can_log = &g_can_log;
  }

  auto controller = std::make_unique<rt::Controller>(bus, g_store, &g_mailbox, &g_telemetry, can_log);
  controller->configure(config);
  char why[512];
  std::fprintf(stderr, "lancio-rt: discovering boards 1-8 on %s (%s mode)\n", o.can.c_str(), o.mode.c_str());
  if (!controller->discover(why)) {
    std::fprintf(stderr, "lancio-rt: discovery failed on %s: %s\n", o.can.c_str(), why);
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
  if (!o.socket_path.empty() || !o.listen.empty()) {
    rt::CommandServerConfig sc;
    sc.unix_path = o.socket_path;
    sc.tcp_listen = o.listen;
    sc.key_path = o.key_path;
    sc.limits = config.plan_limits();
    sc.first_message_timeout = std::chrono::milliseconds(static_cast<long>(o.first_message_timeout_s * 1000));
    sc.idle_timeout = std::chrono::milliseconds(static_cast<long>(o.idle_timeout_s * 1000));
    sc.max_clients = o.max_clients;
    sc.reserved_clients = o.reserved_clients;
    // The server forgets sequences when it restarts. Hosts sign with wall-clock nanoseconds, so starting from our
    // own wall clock refuses any signed message recorded before this start (a host whose clock is behind is told
    // so by the "replayed sequence" reason: keep both clocks on NTP).
    if (!o.key_path.empty()) sc.initial_sequence = static_cast<std::uint64_t>(rt::realtime_now_ns());
    // In lockstep under user-mode Linux a loop answer may take longer than on a robot.
    if (lockstep) sc.loop_timeout = std::chrono::milliseconds(10000);
    server = std::make_unique<rt::CommandServer>(sc, g_mailbox, g_store);
    server->start();
    telemetry.set_subscriber([s = server.get()](std::span<const rt::TelemetryRecord> r) { return s->publish(r); });
    std::fprintf(stderr, "lancio-rt: command server on %s%s%s\n", o.socket_path.c_str(),
                 o.socket_path.empty() || o.listen.empty() ? "" : " and ", o.listen.c_str());
  }
#else
  if (!o.socket_path.empty() || !o.listen.empty())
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
    std::fprintf(stderr, "lancio-rt: could not send the board configuration on %s\n", o.can.c_str());
  }
  if (lockstep) (void)lockstep_exchange(bus, *controller, 0, config.dt_us, o.lockstep_timeout_ms, can_log);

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
      const Errc ls = lockstep_exchange(bus, *controller, static_cast<std::uint32_t>(controller->ticks()), config.dt_us,
                                        o.lockstep_timeout_ms, can_log);
      if (ls != Errc::ok && !g_stop.load()) {
        char reason[96];
        const auto tick = static_cast<unsigned long long>(controller->ticks());
        if (ls == Errc::timeout) {
          std::snprintf(reason, sizeof reason, "no TICK_DONE for tick %llu within %d ms", tick, o.lockstep_timeout_ms);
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
    (void)lockstep_exchange(bus, *controller, static_cast<std::uint32_t>(controller->ticks() + 1), config.dt_us,
                            o.lockstep_timeout_ms, can_log);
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
  std::fprintf(
      stderr,
      "lancio-rt: stopped after %llu ticks: state %s, fault %s%s%s, overruns %llu, telemetry %llu written / "
      "%llu "
      "dropped, CAN log drops %llu; implausible readings dropped: %llu joint, %llu palm, %llu status; "
      "foreign "
      "master frames %llu; resent commands %llu\n",
      static_cast<unsigned long long>(s.tick), std::string(rt::to_string(controller->state())).c_str(),
      std::string(rt::to_string(s.fault)).c_str(), s.fault_reason[0] ? ": " : "", s.fault_reason,
      static_cast<unsigned long long>(s.overruns), static_cast<unsigned long long>(telemetry.written()),
      static_cast<unsigned long long>(s.telemetry_drops), static_cast<unsigned long long>(s.can_log_drops),
      static_cast<unsigned long long>(s.implausible_joint),
      static_cast<unsigned long long>(s.implausible_palm),
      static_cast<unsigned long long>(s.unconfirmed_status),
      static_cast<unsigned long long>(s.foreign_frames), static_cast<unsigned long long>(s.resent_commands));
  return exit_code;
}

}  // namespace

int main(int argc, char** argv) {
  AppOptions o;
  rt::RtConfig config;
  CLI::App app{"lancio-rt: the real-time controller of the lancio arm (bus master on SocketCAN)"};
  app.add_option("--config", o.config_path, "TOML configuration file (flags override it)");
  app.add_option("--can", o.can, "CAN interface")->capture_default_str();
  app.add_option("--mode", o.mode, "realtime (absolute deadlines) | lockstep (HIL: TICK / TICK_DONE with lancio-sim)")
      ->capture_default_str();
  app.add_option("--period-ms", o.period_ms, "control period in ms (plans must use the same dt)")->capture_default_str();
  app.add_option("--socket", o.socket_path, "UNIX socket of the command server (mode 0660)");
  app.add_option("--listen", o.listen, "TCP listen address tcp:HOST:PORT (needs --key)");
  app.add_option("--key", o.key_path, "HMAC key file for TCP (32 raw bytes or 64 hex chars)");
  app.add_option("--telemetry", o.telemetry_path, "binary telemetry file (convert with lancio-rt-telemetry)");
  app.add_option("--telemetry-csv", o.telemetry_csv, "telemetry as CSV, written live");
  app.add_option("--log-can", o.log_can, "log every frame sent and received in candump -l format");
  app.add_option("--lockstep-timeout-ms", o.lockstep_timeout_ms, "lockstep: wait this long for TICK_DONE")->capture_default_str();
  app.add_option("--priority", o.rt_priority, "SCHED_FIFO priority of the loop")->capture_default_str();
  app.add_option("--cpu", o.cpu, "pin the loop to this CPU (-1: no affinity)")->capture_default_str();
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
    // The config file first, then the flags given on the command line win.
    if (!o.config_path.empty()) {
      AppOptions from_file = o;
      load_config(o.config_path, from_file, config);
      AppOptions flags = o;
      o = from_file;
      for (const auto* opt : app.get_options()) {
        if (opt->count() == 0) continue;
        const std::string& n = opt->get_name();
        if (n == "--can") o.can = flags.can;
        else if (n == "--mode") o.mode = flags.mode;
        else if (n == "--period-ms") o.period_ms = flags.period_ms;
        else if (n == "--socket") o.socket_path = flags.socket_path;
        else if (n == "--listen") o.listen = flags.listen;
        else if (n == "--key") o.key_path = flags.key_path;
        else if (n == "--telemetry") o.telemetry_path = flags.telemetry_path;
        else if (n == "--telemetry-csv") o.telemetry_csv = flags.telemetry_csv;
        else if (n == "--log-can") o.log_can = flags.log_can;
        else if (n == "--lockstep-timeout-ms") o.lockstep_timeout_ms = flags.lockstep_timeout_ms;
        else if (n == "--priority") o.rt_priority = flags.rt_priority;
        else if (n == "--cpu") o.cpu = flags.cpu;
      }
      o.plan_path = flags.plan_path;
      o.model_path = flags.model_path;
      o.exit_after_plan = flags.exit_after_plan;
      o.hold_after_plan_s = flags.hold_after_plan_s;
      o.max_ticks = flags.max_ticks;
      o.exit_when_ready = flags.exit_when_ready;
      o.no_realtime = flags.no_realtime;
      o.check_config = flags.check_config;
    }
    if (o.listen.rfind("tcp:", 0) == 0) o.listen = o.listen.substr(4);
    config.dt_us = static_cast<std::uint32_t>(o.period_ms * 1000 + 0.5);
    validate_config(o, config);
    if (o.check_config) {
      std::printf("lancio-rt: configuration %s is valid: can %s, %s mode, period %g ms, socket '%s'%s%s, telemetry '%s'\n",
                  o.config_path.empty() ? "(defaults + flags)" : o.config_path.c_str(), o.can.c_str(), o.mode.c_str(),
                  o.period_ms, o.socket_path.c_str(), o.listen.empty() ? "" : ", listen ", o.listen.c_str(),
                  o.telemetry_path.c_str());
      return 0;
    }
    return run(o, config);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lancio-rt: %s\n", e.what());
    return 1;
  }
}
