// lancio-rt's configuration file: the TOML loader and the validation (rt_config_file.hpp).
#define TOML_HEADER_ONLY 1
#include "lancio/config/rt_config_file.hpp"

#include <net/if.h>  // IFNAMSIZ
#include <sched.h>
#include <sys/un.h>  // sockaddr_un
#include <unistd.h>

#include <toml++/toml.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <sstream>
#include <string_view>

#include "lancio/common/command.hpp"
#include "lancio/common/protocol.hpp"

namespace lancio::config {
namespace {

// Numbers as a person wrote them: 10.0001, 1e+09, 80.
std::string num(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

std::string indexed(const std::string& key, std::size_t i) {
  return key + "[" + std::to_string(i) + "]";
}

[[noreturn]] void refuse(const std::string& key, const std::string& reason) {
  throw ConfigError("", key, reason);
}

// ---- reading: TOML -> values (types and shapes only)
// ---------------------------------------------------------------
class Table {
 public:
  Table(const toml::table& t, std::string name) : t_(t), name_(std::move(name)) {}

  void only(std::initializer_list<std::string_view> known) const {
    for (const auto& [k, v] : t_) {
      if (std::find(known.begin(), known.end(), k.str()) == known.end()) {
        std::string list;
        for (std::string_view n : known) list += (list.empty() ? "" : ", ") + std::string(n);
        refuse(key(k.str()), "unknown key (known in [" + name_ + "]: " + list + ")");
      }
    }
  }

  void read(const char* k, std::string& out) const {
    if (const toml::node* n = t_.get(k)) {
      const auto v = n->value_exact<std::string>();
      if (!v) refuse(key(k), "expected a string");
      out = *v;
    }
  }
  void read(const char* k, bool& out) const {
    if (const toml::node* n = t_.get(k)) {
      const auto v = n->value_exact<bool>();
      if (!v) refuse(key(k), "expected true or false");
      out = *v;
    }
  }
  void read(const char* k, double& out) const {
    if (const toml::node* n = t_.get(k)) out = number(*n, key(k));
  }
  // Integers: TOML integers only (3, not 3.0), within the field's type.
  template <typename Int>
  void read_int(const char* k, Int& out) const {
    if (const toml::node* n = t_.get(k)) {
      const auto v = n->value_exact<std::int64_t>();
      if (!v) refuse(key(k), "expected an integer");
      if (*v < std::numeric_limits<Int>::min() || *v > std::numeric_limits<Int>::max())
        refuse(key(k), std::to_string(*v) + " is out of range (" +
                           std::to_string(std::numeric_limits<Int>::min()) + ".." +
                           std::to_string(std::numeric_limits<Int>::max()) + ")");
      out = static_cast<Int>(*v);
    }
  }
  template <std::size_t N>
  void read(const char* k, std::array<double, N>& out) const {
    const toml::node* n = t_.get(k);
    if (!n) return;
    const toml::array* a = n->as_array();
    if (!a || a->size() != N) refuse(key(k), "expected an array of " + std::to_string(N) + " numbers");
    std::array<double, N> v{};
    for (std::size_t i = 0; i < N; ++i) v[i] = number((*a)[i], indexed(key(k), i));
    out = v;
  }
  // [min, max] pairs (safety zones).
  void read_range(const char* k, double& lo, double& hi) const {
    std::array<double, 2> v{lo, hi};
    read(k, v);
    lo = v[0], hi = v[1];
  }

  std::string key(std::string_view k) const { return name_ + "." + std::string(k); }

 private:
  static double number(const toml::node& n, const std::string& key) {
    double v;
    if (const auto i = n.value_exact<std::int64_t>())
      v = static_cast<double>(*i);
    else if (const auto d = n.value_exact<double>())
      v = *d;
    else
      refuse(key, "expected a number");
    if (!std::isfinite(v)) refuse(key, "not a finite number (leave the key out for its default)");
    return v;
  }

  const toml::table& t_;
  std::string name_;
};

void read_tables(const toml::table& root, RtConfigFile& c) {
  static constexpr std::array<std::string_view, 10> kTables = {
      "bus",  "server", "telemetry", "realtime",  "arm",
      "hand", "safety", "setup",     "discovery", "compensation"};
  for (const auto& [k, v] : root) {
    if (std::find(kTables.begin(), kTables.end(), k.str()) == kTables.end())
      refuse(std::string(k.str()),
             "unknown table or key (the tables: bus, server, telemetry, realtime, arm, hand, "
             "safety, setup, discovery, compensation)");
    if (!v.is_table()) refuse(std::string(k.str()), "must be a table ([" + std::string(k.str()) + "])");
  }
  auto table = [&](const char* name) -> const toml::table* { return root.get_as<toml::table>(name); };
  rt::RtConfig& r = c.controller;
  if (const auto* t = table("bus")) {
    const Table b(*t, "bus");
    b.only({"can", "mode", "period_ms", "log_can", "lockstep_timeout_ms", "sim_reset"});
    b.read("can", c.bus.can);
    b.read("mode", c.bus.mode);
    b.read("period_ms", c.bus.period_ms);
    b.read("log_can", c.bus.log_can);
    b.read_int("lockstep_timeout_ms", c.bus.lockstep_timeout_ms);
    b.read("sim_reset", c.bus.sim_reset);
  }
  if (const auto* t = table("server")) {
    const Table s(*t, "server");
    s.only({"socket", "listen", "key", "first_message_timeout_s", "idle_timeout_s", "max_clients",
            "reserved_clients"});
    s.read("socket", c.server.socket);
    s.read("listen", c.server.listen);
    s.read("key", c.server.key);
    s.read("first_message_timeout_s", c.server.first_message_timeout_s);
    s.read("idle_timeout_s", c.server.idle_timeout_s);
    s.read_int("max_clients", c.server.max_clients);
    s.read_int("reserved_clients", c.server.reserved_clients);
  }
  if (const auto* t = table("telemetry")) {
    const Table s(*t, "telemetry");
    s.only({"file", "csv"});
    s.read("file", c.telemetry.file);
    s.read("csv", c.telemetry.csv);
  }
  if (const auto* t = table("realtime")) {
    const Table s(*t, "realtime");
    s.only({"priority", "cpu", "lock_memory"});
    s.read_int("priority", c.realtime.priority);
    s.read_int("cpu", c.realtime.cpu);
    s.read("lock_memory", c.realtime.lock_memory);
  }
  if (const auto* t = table("arm")) {
    const Table a(*t, "arm");
    a.only({"setup_deg", "setup_palm", "soft_min_deg", "soft_max_deg", "max_velocity_deg_s", "max_torque_nm",
            "acceleration_deg_s2", "velocity_timeout_ms"});
    a.read("setup_deg", r.setup_deg);
    a.read("setup_palm", r.setup_palm);
    a.read("soft_min_deg", r.soft_min_deg);
    a.read("soft_max_deg", r.soft_max_deg);
    a.read("max_velocity_deg_s", r.max_velocity_deg_s);
    a.read("max_torque_nm", r.max_torque_nm);
    a.read("acceleration_deg_s2", r.acceleration_deg_s2);
    a.read_int("velocity_timeout_ms", r.velocity_timeout_ms);
  }
  if (const auto* t = table("hand")) {
    const Table h(*t, "hand");
    h.only({"open_deg", "open_speed_deg_s", "closed_deg", "close_speed_deg_s", "release_delay_mean_s",
            "release_delay_sd_s", "release_delay_min_s", "release_delay_max_s"});
    h.read("open_deg", r.hand_open_deg);
    h.read("open_speed_deg_s", r.hand_open_speed_deg_s);
    h.read("closed_deg", r.hand_closed_deg);
    h.read("close_speed_deg_s", r.hand_close_speed_deg_s);
    h.read("release_delay_mean_s", r.release_delay_mean_s);
    h.read("release_delay_sd_s", r.release_delay_sd_s);
    h.read("release_delay_min_s", r.release_delay_min_s);
    h.read("release_delay_max_s", r.release_delay_max_s);
  }
  if (const auto* t = table("safety")) {
    const Table s(*t, "safety");
    s.only({"zone_x", "zone_y", "zone_z", "silence_ticks", "model_deviation_m", "require_tracker",
            "tracker_silence_ticks", "fault_on_error_warning", "tx_fail_ticks", "implausible_readings",
            "reading_speed_factor", "reading_slack_deg", "palm_max_speed_m_s", "palm_slack_m"});
    s.read_range("zone_x", r.zone_x_min, r.zone_x_max);
    s.read_range("zone_y", r.zone_y_min, r.zone_y_max);
    s.read_range("zone_z", r.zone_z_min, r.zone_z_max);
    s.read_int("silence_ticks", r.silence_ticks);
    s.read("model_deviation_m", r.model_deviation_m);
    s.read("require_tracker", r.require_tracker);
    s.read_int("tracker_silence_ticks", r.tracker_silence_ticks);
    s.read("fault_on_error_warning", r.fault_on_error_warning);
    s.read_int("tx_fail_ticks", r.tx_fail_ticks);
    s.read_int("implausible_readings", r.implausible_readings);
    s.read("reading_speed_factor", r.reading_speed_factor);
    s.read("reading_slack_deg", r.reading_slack_deg);
    s.read("palm_max_speed_m_s", r.palm_max_speed_m_s);
    s.read("palm_slack_m", r.palm_slack_m);
  }
  if (const auto* t = table("setup")) {
    const Table s(*t, "setup");
    s.only({"speed_deg_s", "tolerance_deg", "settle_ticks", "timeout_s", "configure_timeout_s"});
    s.read("speed_deg_s", r.setup_speed_deg_s);
    s.read("tolerance_deg", r.settle_tolerance_deg);
    s.read_int("settle_ticks", r.settle_ticks);
    s.read("timeout_s", r.setup_timeout_s);
    s.read("configure_timeout_s", r.configure_timeout_s);
  }
  if (const auto* t = table("discovery")) {
    const Table s(*t, "discovery");
    s.only({"timeout_ms", "tries", "check_board_types", "listen_ms"});
    s.read_int("timeout_ms", r.discovery_timeout_ms);
    s.read_int("tries", r.discovery_tries);
    s.read("check_board_types", r.check_board_types);
    s.read_int("listen_ms", r.foreign_master_listen_ms);
  }
  if (const auto* t = table("compensation")) {
    const Table s(*t, "compensation");
    s.only({"enabled", "gain_per_s", "max_correction_deg_s", "deadband_mm", "damping_mm_per_deg",
            "jacobian_steps", "target_shift_max_mm", "joint_margin_deg"});
    rt::CompensationConfig& k = r.compensation;
    s.read("enabled", k.enabled);
    s.read("gain_per_s", k.gain_per_s);
    s.read("max_correction_deg_s", k.max_correction_deg_s);
    double deadband_mm = k.deadband_m * 1e3, damping_mm = k.damping_m_per_deg * 1e3,
           shift_mm = k.target_shift_max_m * 1e3;
    s.read("deadband_mm", deadband_mm);
    s.read("damping_mm_per_deg", damping_mm);
    s.read("target_shift_max_mm", shift_mm);
    k.deadband_m = deadband_mm * 1e-3;
    k.damping_m_per_deg = damping_mm * 1e-3;
    k.target_shift_max_m = shift_mm * 1e-3;
    s.read_int("jacobian_steps", k.jacobian_steps);
    s.read("joint_margin_deg", k.joint_margin_deg);
  }
  c.sync_tick();
}

// ---- validation: values -> accepted or refused
// ---------------------------------------------------------------------- What the protocol can carry
// (protocol.hpp): VELOCITY_MOVE's i16 at shift 8, POSITION_MOVE's i16 in 0.1 deg/s.
double velocity_move_max_deg_s() {
  return can::velocity_move_from_raw(32767) / can::kTicksPerDegree;
}
double acceleration_move_max_deg_s2() {
  return can::acceleration_move_from_raw(32767) / can::kTicksPerDegree;
}
double position_move_speed_max_deg_s() {
  return can::position_move_speed_from_raw(32767);
}

void positive(const std::string& key, double v, const char* unit) {
  if (!(v > 0)) refuse(key, num(v) + (*unit ? " " : "") + unit + ": must be > 0");
}
void at_least(const std::string& key, long long v, long long lo) {
  if (v < lo) refuse(key, std::to_string(v) + ": must be >= " + std::to_string(lo));
}
void range(const std::string& key, double lo, double hi) {
  if (!(lo < hi)) refuse(key, "[" + num(lo) + ", " + num(hi) + "]: min must be below max");
}

void check_bus(const Bus& b, const rt::RtConfig& r) {
  if (b.can.empty()) refuse("bus.can", "empty: the SocketCAN interface (can0 on a robot)");
  if (b.can.size() >= IFNAMSIZ)
    refuse("bus.can", "'" + b.can + "' has " + std::to_string(b.can.size()) +
                          " characters: interface names have at most " + std::to_string(IFNAMSIZ - 1) +
                          " (IFNAMSIZ)");
  if (b.mode != "realtime" && b.mode != "lockstep")
    refuse("bus.mode", "'" + b.mode + "' is neither realtime nor lockstep");
  if (!(b.period_ms >= 1 && b.period_ms <= 100))
    refuse("bus.period_ms", num(b.period_ms) + " ms: must be within 1..100 ms");
  if (b.period_ms != std::floor(b.period_ms))
    refuse("bus.period_ms", num(b.period_ms) +
                                " ms: must be a whole number of milliseconds (the boards and the "
                                "simulator run 1 ms loops)");
  if (r.dt_us != static_cast<std::uint32_t>(b.period_ms) * 1000)
    refuse("bus.period_ms", "the controller's tick (" + std::to_string(r.dt_us) + " us) does not match it");
  if (b.lockstep_timeout_ms < 1 || b.lockstep_timeout_ms > 600000)
    refuse("bus.lockstep_timeout_ms",
           std::to_string(b.lockstep_timeout_ms) + ": must be within 1..600000 ms");
  if (b.sim_reset && b.mode != "lockstep")
    refuse("bus.sim_reset",
           "needs bus.mode = \"lockstep\": it asks lancio-sim to put the arm back, which no robot can do");
  if (r.sim_reset != b.sim_reset) refuse("bus.sim_reset", "the controller's setting does not match it");
}

// "tcp:HOST:PORT", "HOST:PORT", "[V6]:PORT", "PORT" (the command server's forms); the port 1..65535.
void check_listen(const std::string& listen) {
  const std::string spec = listen.rfind("tcp:", 0) == 0 ? listen.substr(4) : listen;
  std::string port = spec;
  if (!spec.empty() && spec.front() == '[') {
    const auto close = spec.find("]:");
    if (close == std::string::npos) refuse("server.listen", "'" + listen + "': expected [IPv6]:PORT");
    port = spec.substr(close + 2);
  } else if (const auto colon = spec.rfind(':'); colon != std::string::npos) {
    port = spec.substr(colon + 1);
  }
  const bool digits = !port.empty() && port.size() <= 5 &&
                      std::all_of(port.begin(), port.end(), [](char ch) { return ch >= '0' && ch <= '9'; });
  if (!digits || std::stoul(port) < 1 || std::stoul(port) > 65535)
    refuse("server.listen", "'" + listen + "': the port must be a number in 1..65535 (tcp:HOST:PORT)");
}

void check_server(const Server& s) {
  if (s.socket.size() >= sizeof(sockaddr_un{}.sun_path))
    refuse("server.socket", "the path has " + std::to_string(s.socket.size()) +
                                " characters: a UNIX socket path has at most " +
                                std::to_string(sizeof(sockaddr_un{}.sun_path) - 1));
  if (!s.listen.empty()) {
    check_listen(s.listen);
    if (s.key.empty())
      refuse("server.key", "TCP (server.listen) needs a key file: every message is signed (HMAC)");
  }
  if (!s.key.empty()) {
    command::Key key{};
    if (const std::string why = command::read_key_file(s.key, key); !why.empty())
      refuse("server.key", "key file " + s.key + ": " + why);
  }
  if (!(s.first_message_timeout_s > 0 && s.first_message_timeout_s <= 3600))
    refuse("server.first_message_timeout_s", num(s.first_message_timeout_s) + " s: must be within (0, 3600]");
  if (!(s.idle_timeout_s >= 0 && s.idle_timeout_s <= 86400))
    refuse("server.idle_timeout_s", num(s.idle_timeout_s) + " s: must be within 0..86400 (0: no limit)");
  if (s.max_clients < 2 || s.max_clients > 1024)
    refuse("server.max_clients", std::to_string(s.max_clients) + ": must be within 2..1024");
  if (s.reserved_clients < 1 || s.reserved_clients >= s.max_clients)
    refuse("server.reserved_clients", std::to_string(s.reserved_clients) +
                                          ": must be within 1..max_clients - 1 (" +
                                          std::to_string(s.max_clients - 1) + ")");
}

void check_realtime(const Realtime& rt) {
  const int lo = sched_get_priority_min(SCHED_FIFO), hi = sched_get_priority_max(SCHED_FIFO);
  if (rt.priority < lo || rt.priority > hi)
    refuse("realtime.priority", std::to_string(rt.priority) + ": SCHED_FIFO priorities are " +
                                    std::to_string(lo) + ".." + std::to_string(hi));
  const long cpus = sysconf(_SC_NPROCESSORS_CONF);
  if (rt.cpu < -1 || (rt.cpu >= 0 && (rt.cpu >= cpus || rt.cpu >= CPU_SETSIZE)))
    refuse("realtime.cpu", std::to_string(rt.cpu) + ": this machine has CPUs 0.." + std::to_string(cpus - 1) +
                               " (-1: no affinity)");
}

void check_arm(const rt::RtConfig& r) {
  const double v_max = max_velocity_ceiling_deg_s();
  for (std::size_t j = 0; j < robot::kArmJoints; ++j) {
    const std::string joint =
        " (joint " + std::to_string(j) + ", " + std::string(robot::kArmJointNames[j]) + ")";
    if (!(r.soft_min_deg[j] < r.soft_max_deg[j]))
      refuse(indexed("arm.soft_min_deg", j), num(r.soft_min_deg[j]) + " is not below arm.soft_max_deg[" +
                                                 std::to_string(j) + "] = " + num(r.soft_max_deg[j]) + joint);
    if (r.soft_min_deg[j] < robot::kHardwareMinDeg[j])
      refuse(indexed("arm.soft_min_deg", j), num(r.soft_min_deg[j]) + " deg is beyond the hardware limit " +
                                                 num(robot::kHardwareMinDeg[j]) + " deg" + joint);
    if (r.soft_max_deg[j] > robot::kHardwareMaxDeg[j])
      refuse(indexed("arm.soft_max_deg", j), num(r.soft_max_deg[j]) + " deg is beyond the hardware limit " +
                                                 num(robot::kHardwareMaxDeg[j]) + " deg" + joint);
    if (r.setup_deg[j] < r.soft_min_deg[j] || r.setup_deg[j] > r.soft_max_deg[j])
      refuse(indexed("arm.setup_deg", j), num(r.setup_deg[j]) + " deg is outside the soft limits [" +
                                              num(r.soft_min_deg[j]) + ", " + num(r.soft_max_deg[j]) + "]" +
                                              joint);
    if (!(r.max_velocity_deg_s[j] > 0) || r.max_velocity_deg_s[j] > v_max)
      refuse(indexed("arm.max_velocity_deg_s", j),
             num(r.max_velocity_deg_s[j]) + " deg/s: must be within (0, " + num(std::round(v_max)) +
                 "] deg/s (the motor's no-load speed; VELOCITY_MOVE encodes at most " +
                 num(std::round(velocity_move_max_deg_s())) + " deg/s)" + joint);
    if (!(r.max_torque_nm[j] > 0) || r.max_torque_nm[j] > can::kTorqueMaxNm[j])
      refuse(indexed("arm.max_torque_nm", j), num(r.max_torque_nm[j]) + " Nm: must be within (0, " +
                                                  num(can::kTorqueMaxNm[j]) + "] Nm (the board's TorqueMax)" +
                                                  joint);
  }
  if (!(r.acceleration_deg_s2 > 0) || r.acceleration_deg_s2 > acceleration_move_max_deg_s2())
    refuse("arm.acceleration_deg_s2", num(r.acceleration_deg_s2) + " deg/s^2: must be within (0, " +
                                          num(std::floor(acceleration_move_max_deg_s2())) +
                                          "] (VELOCITY_MOVE's field)");
  if (r.velocity_timeout_ms < 1)
    refuse("arm.velocity_timeout_ms",
           std::to_string(r.velocity_timeout_ms) + " ms: must be within 1..32767 ms");
  if (!robot::Zone{r.zone_x_min, r.zone_x_max, r.zone_y_min, r.zone_y_max, r.zone_z_min, r.zone_z_max}
           .contains(r.setup_palm))
    refuse("arm.setup_palm", "(" + num(r.setup_palm[0]) + ", " + num(r.setup_palm[1]) + ", " +
                                 num(r.setup_palm[2]) +
                                 ") m is outside the safety zone (safety.zone_x, zone_y, zone_z)");
}

void check_hand(const rt::RtConfig& r) {
  for (std::size_t h = 0; h < robot::kHandJoints; ++h)
    if (r.hand_open_deg[h] < robot::kHandMinDeg[h] || r.hand_open_deg[h] > robot::kHandMaxDeg[h])
      refuse(indexed("hand.open_deg", h),
             num(r.hand_open_deg[h]) + " deg is outside joint " + std::to_string(robot::kHandFirstJoint + h) +
                 "'s limits [" + num(robot::kHandMinDeg[h]) + ", " + num(robot::kHandMaxDeg[h]) + "]");
  if (!(r.hand_open_speed_deg_s > 0) || r.hand_open_speed_deg_s > position_move_speed_max_deg_s())
    refuse("hand.open_speed_deg_s", num(r.hand_open_speed_deg_s) + " deg/s: must be within (0, " +
                                        num(position_move_speed_max_deg_s()) +
                                        "] (POSITION_MOVE's speed field)");
  for (std::size_t h = 0; h < robot::kHandJoints; ++h)
    if (r.hand_closed_deg[h] < robot::kHandMinDeg[h] || r.hand_closed_deg[h] > robot::kHandMaxDeg[h])
      refuse(indexed("hand.closed_deg", h), num(r.hand_closed_deg[h]) + " deg is outside joint " +
                                                std::to_string(robot::kHandFirstJoint + h) + "'s limits [" +
                                                num(robot::kHandMinDeg[h]) + ", " +
                                                num(robot::kHandMaxDeg[h]) + "]");
  if (!(r.hand_close_speed_deg_s > 0) || r.hand_close_speed_deg_s > position_move_speed_max_deg_s())
    refuse("hand.close_speed_deg_s", num(r.hand_close_speed_deg_s) + " deg/s: must be within (0, " +
                                         num(position_move_speed_max_deg_s()) +
                                         "] (POSITION_MOVE's speed field)");
  if (!(r.release_delay_min_s > 0 && r.release_delay_min_s <= r.release_delay_mean_s &&
        r.release_delay_mean_s <= r.release_delay_max_s && r.release_delay_max_s < 10))
    refuse("hand.release_delay_mean_s",
           "the release delay must satisfy 0 < min <= mean <= max < 10 s (min " + num(r.release_delay_min_s) +
               ", mean " + num(r.release_delay_mean_s) + ", max " + num(r.release_delay_max_s) + ")");
  if (!(r.release_delay_sd_s >= 0 && r.release_delay_sd_s < 10))
    refuse("hand.release_delay_sd_s", num(r.release_delay_sd_s) + " s: must be within [0, 10)");
}

void check_safety(const rt::RtConfig& r) {
  range("safety.zone_x", r.zone_x_min, r.zone_x_max);
  range("safety.zone_y", r.zone_y_min, r.zone_y_max);
  range("safety.zone_z", r.zone_z_min, r.zone_z_max);
  at_least("safety.silence_ticks", r.silence_ticks, 1);
  at_least("safety.tracker_silence_ticks", r.tracker_silence_ticks, 1);
  at_least("safety.tx_fail_ticks", r.tx_fail_ticks, 1);
  if (r.implausible_readings < 1 || r.implausible_readings > 1000)
    refuse("safety.implausible_readings",
           std::to_string(r.implausible_readings) + ": must be within 1..1000");
  if (!(r.reading_speed_factor >= 1 && r.reading_speed_factor <= 100))
    refuse("safety.reading_speed_factor", num(r.reading_speed_factor) + ": must be within 1..100");
  if (!(r.reading_slack_deg >= 0 && r.reading_slack_deg <= 90))
    refuse("safety.reading_slack_deg", num(r.reading_slack_deg) + " deg: must be within 0..90");
  if (!(r.palm_max_speed_m_s > 0 && r.palm_max_speed_m_s <= 100))
    refuse("safety.palm_max_speed_m_s", num(r.palm_max_speed_m_s) + " m/s: must be within (0, 100]");
  if (!(r.palm_slack_m >= 0 && r.palm_slack_m <= 1))
    refuse("safety.palm_slack_m", num(r.palm_slack_m) + " m: must be within 0..1");
  if (r.foreign_master_listen_ms < 0 || r.foreign_master_listen_ms > 60000)
    refuse("discovery.listen_ms",
           std::to_string(r.foreign_master_listen_ms) + " ms: must be within 0..60000");
}

void check_setup(const rt::RtConfig& r) {
  if (!(r.setup_speed_deg_s > 0) || r.setup_speed_deg_s > position_move_speed_max_deg_s())
    refuse("setup.speed_deg_s", num(r.setup_speed_deg_s) + " deg/s: must be within (0, " +
                                    num(position_move_speed_max_deg_s()) + "] (POSITION_MOVE's speed field)");
  positive("setup.tolerance_deg", r.settle_tolerance_deg, "deg");
  at_least("setup.settle_ticks", r.settle_ticks, 1);
  positive("setup.timeout_s", r.setup_timeout_s, "s");
  positive("setup.configure_timeout_s", r.configure_timeout_s, "s");
  at_least("discovery.timeout_ms", r.discovery_timeout_ms, 1);
  at_least("discovery.tries", r.discovery_tries, 1);
}

void check_compensation(const rt::RtConfig& r) {
  const rt::CompensationConfig& k = r.compensation;
  // The error shrinks by gain x dt per tick: at 1 / dt it would be corrected in one tick, beyond that
  // overshoot.
  const double max_gain = 0.5e6 / r.dt_us;
  if (!(k.gain_per_s > 0 && k.gain_per_s <= max_gain))
    refuse("compensation.gain_per_s", num(k.gain_per_s) + " 1/s: must be within (0, " + num(max_gain) +
                                          "] (half the error per tick at most)");
  for (std::size_t j = 0; j < robot::kArmJoints; ++j)
    if (!(k.max_correction_deg_s[j] > 0 && k.max_correction_deg_s[j] <= r.max_velocity_deg_s[j]))
      refuse(indexed("compensation.max_correction_deg_s", j),
             num(k.max_correction_deg_s[j]) + " deg/s: must be within (0, arm.max_velocity_deg_s[" +
                 std::to_string(j) + "] = " + num(r.max_velocity_deg_s[j]) + "] (joint " + std::to_string(j) +
                 ", " + std::string(robot::kArmJointNames[j]) + ")");
  if (!(k.deadband_m >= 0 && k.deadband_m <= 0.05))
    refuse("compensation.deadband_mm", num(k.deadband_m * 1e3) + " mm: must be within 0..50 mm");
  if (!(k.damping_m_per_deg > 0 && k.damping_m_per_deg <= 0.1))
    refuse("compensation.damping_mm_per_deg",
           num(k.damping_m_per_deg * 1e3) + " mm/deg: must be within (0, 100]");
  if (!(k.target_shift_max_m >= 0 && k.target_shift_max_m <= 0.2))
    refuse("compensation.target_shift_max_mm",
           num(k.target_shift_max_m * 1e3) + " mm: must be within 0..200 mm (0: no shift)");
  if (!(k.joint_margin_deg >= 0 && k.joint_margin_deg <= 30))
    refuse("compensation.joint_margin_deg", num(k.joint_margin_deg) + " deg: must be within 0..30 deg");
  if (k.jacobian_steps < 1 || k.jacobian_steps > rt::kMaxJacobianSteps)
    refuse("compensation.jacobian_steps", std::to_string(k.jacobian_steps) + ": must be within 1.." +
                                              std::to_string(rt::kMaxJacobianSteps) +
                                              " (each step costs 8 model steps per tick)");
}

}  // namespace

ConfigError::ConfigError(std::string file, std::string key, std::string reason)
    : std::runtime_error((file.empty() ? "" : file + ": ") + (key.empty() ? "" : key + ": ") + reason),
      file_(std::move(file)),
      key_(std::move(key)),
      reason_(std::move(reason)) {}

void RtConfigFile::sync_tick() {
  // Rounded: validate() refuses a period that is not a whole number of milliseconds, or outside 1..100 ms
  // (where the tick is left as it was).
  if (bus.period_ms >= 1 && bus.period_ms <= 100)
    controller.dt_us = static_cast<std::uint32_t>(std::lround(bus.period_ms * 1000));
  controller.sim_reset = bus.sim_reset;
}

double max_velocity_ceiling_deg_s() {
  return std::min(robot::kNoLoadSpeedDegS, velocity_move_max_deg_s());
}

RtConfigFile read_file(const std::string& path) {
  {
    std::ifstream probe(path);
    if (!probe) throw ConfigError(path, "", std::string("cannot open: ") + std::strerror(errno));
  }
  toml::table root;
  try {
    root = toml::parse_file(path);
  } catch (const toml::parse_error& e) {
    throw ConfigError(path, "",
                      std::string(e.description()) + " (line " + std::to_string(e.source().begin.line) + ")");
  }
  RtConfigFile c;
  try {
    read_tables(root, c);
  } catch (const ConfigError& e) {
    throw ConfigError(path, e.key(), e.reason());
  }
  return c;
}

void validate(const RtConfigFile& c) {
  check_bus(c.bus, c.controller);
  check_server(c.server);
  check_realtime(c.realtime);
  check_safety(c.controller);  // before the arm: the setup palm is checked against the zone
  check_arm(c.controller);
  check_hand(c.controller);
  check_setup(c.controller);
  check_compensation(c.controller);  // after the arm: the correction stays within its velocity limits
}

RtConfigFile load(const std::string& path) {
  RtConfigFile c = read_file(path);
  try {
    validate(c);
  } catch (const ConfigError& e) {
    throw ConfigError(path, e.key(), e.reason());
  }
  return c;
}

}  // namespace lancio::config
