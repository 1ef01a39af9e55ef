#pragma once
// lancio-rt configuration files that must be refused (with the key named) and ones that must be accepted: the
// table tests/common/rt_config_file_test.cpp checks the loader against, and
// tests/planner/config_parity_test.cpp feeds to both lancio-rt --check-config and the planner. "@DIR@" stands
// for a directory holding the key files that ConfigDir makes: key32 (a good key, 0600), key31 (one byte
// short), key_world (a good key readable by all).
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

namespace lancio::test {

struct RefusedConfig {
  const char* name;
  const char* text;
  const char* key;  // the key the refusal names ("" = the file itself: syntax)
};

// First the files --check-config once called valid though lancio-rt could not run with them (key file, port,
// interface name, priority, CPU, speeds, period, setup palm), then the other classes of mistakes.
inline const std::vector<RefusedConfig>& refused_configs() {
  static const std::vector<RefusedConfig> cases = {
      {"key_missing", "[server]\nlisten = \"tcp:127.0.0.1:7447\"\nkey = \"/nonexistent/lancio-rt.key\"\n",
       "server.key"},
      {"key_wrong_size", "[server]\nlisten = \"tcp:127.0.0.1:7447\"\nkey = \"@DIR@/key31\"\n", "server.key"},
      {"key_readable_by_all", "[server]\nlisten = \"tcp:127.0.0.1:7447\"\nkey = \"@DIR@/key_world\"\n",
       "server.key"},
      {"key_is_a_directory", "[server]\nkey = \"@DIR@\"\n", "server.key"},
      {"tcp_without_key", "[server]\nlisten = \"tcp:127.0.0.1:7447\"\n", "server.key"},
      {"port_99999", "[server]\nlisten = \"tcp:127.0.0.1:99999\"\nkey = \"@DIR@/key32\"\n", "server.listen"},
      {"port_0", "[server]\nlisten = \"tcp:127.0.0.1:0\"\nkey = \"@DIR@/key32\"\n", "server.listen"},
      {"interface_36_chars", "[bus]\ncan = \"abcdefghijabcdefghijabcdefghijabcdef\"\n", "bus.can"},
      {"interface_empty", "[bus]\ncan = \"\"\n", "bus.can"},
      {"priority_1000", "[realtime]\npriority = 1000\n", "realtime.priority"},
      {"priority_minus_5", "[realtime]\npriority = -5\n", "realtime.priority"},
      {"cpu_9999", "[realtime]\ncpu = 9999\n", "realtime.cpu"},
      {"cpu_minus_2", "[realtime]\ncpu = -2\n", "realtime.cpu"},
      {"velocity_1e9", "[arm]\nmax_velocity_deg_s = [1e9, 200, 200, 200, 100, 100, 100]\n",
       "arm.max_velocity_deg_s[0]"},
      {"velocity_above_no_load", "[arm]\nmax_velocity_deg_s = [200, 200, 200, 200, 100, 700, 100]\n",
       "arm.max_velocity_deg_s[5]"},
      {"velocity_zero", "[arm]\nmax_velocity_deg_s = [200, 200, 0, 200, 100, 100, 100]\n",
       "arm.max_velocity_deg_s[2]"},
      {"period_10_0001", "[bus]\nperiod_ms = 10.0001\n", "bus.period_ms"},
      {"period_half_ms", "[bus]\nperiod_ms = 0.5\n", "bus.period_ms"},
      {"period_200", "[bus]\nperiod_ms = 200\n", "bus.period_ms"},
      {"setup_palm_y_5", "[arm]\nsetup_palm = [0.1141, 5, 0.2639]\n", "arm.setup_palm"},
      {"setup_palm_outside_x_zone", "[safety]\nzone_x = [0.2, 0.5]\n", "arm.setup_palm"},
      {"unknown_key", "[arm]\nsetup_degrees = [-30, 30, 20, 50, 0, 0, 0]\n", "arm.setup_degrees"},
      {"unknown_table", "[robot]\ncan = \"can0\"\n", "robot"},
      {"table_not_a_table", "bus = 3\n", "bus"},
      {"type_string_for_array", "[arm]\nsetup_deg = \"up\"\n", "arm.setup_deg"},
      {"type_float_for_integer", "[safety]\nsilence_ticks = 3.5\n", "safety.silence_ticks"},
      {"type_string_for_integer", "[discovery]\ntries = \"3\"\n", "discovery.tries"},
      {"type_number_for_string", "[bus]\nmode = 1\n", "bus.mode"},
      {"type_number_for_bool", "[realtime]\nlock_memory = 1\n", "realtime.lock_memory"},
      {"array_of_six", "[arm]\nmax_velocity_deg_s = [200, 200, 200, 200, 100, 100]\n",
       "arm.max_velocity_deg_s"},
      {"array_element_not_a_number", "[arm]\nmax_torque_nm = [8, 8, 8, \"8\", 2, 2, 2]\n",
       "arm.max_torque_nm[3]"},
      {"mode_unknown", "[bus]\nmode = \"fast\"\n", "bus.mode"},
      {"soft_min_equals_max", "[arm]\nsoft_min_deg = [-93.5, 158, -30, 17, -58, -78, -18]\n",
       "arm.soft_min_deg[1]"},
      {"zone_min_above_max", "[safety]\nzone_y = [0.80, 0.47]\n", "safety.zone_y"},
      {"setup_outside_soft_limits", "[arm]\nsetup_deg = [-30, 30, 20, 105, 0, 0, 0]\n", "arm.setup_deg[3]"},
      {"soft_max_beyond_hardware", "[arm]\nsoft_max_deg = [10, 158, 78, 104, 58, 23, 23]\n",
       "arm.soft_max_deg[0]"},
      {"soft_min_beyond_hardware", "[arm]\nsoft_min_deg = [-93.5, 11, -30, 17, -58, -78, -21]\n",
       "arm.soft_min_deg[6]"},
      {"nan_in_setup", "[arm]\nsetup_deg = [-30, 30, 20, 50, 0, 0, nan]\n", "arm.setup_deg[6]"},
      {"inf_in_zone", "[safety]\nzone_x = [-inf, inf]\n", "safety.zone_x[0]"},
      {"inf_torque", "[arm]\nmax_torque_nm = [inf, 8, 8, 8, 2, 2, 2]\n", "arm.max_torque_nm[0]"},
      {"nan_model_deviation", "[safety]\nmodel_deviation_m = nan\n", "safety.model_deviation_m"},
      {"torque_beyond_torque_max", "[arm]\nmax_torque_nm = [8, 8, 8, 8, 3, 2, 2]\n", "arm.max_torque_nm[4]"},
      {"velocity_timeout_40000", "[arm]\nvelocity_timeout_ms = 40000\n", "arm.velocity_timeout_ms"},
      {"velocity_timeout_0", "[arm]\nvelocity_timeout_ms = 0\n", "arm.velocity_timeout_ms"},
      {"acceleration_1e9", "[arm]\nacceleration_deg_s2 = 1e9\n", "arm.acceleration_deg_s2"},
      {"hand_open_beyond_limit", "[hand]\nopen_deg = [70, 10, 10, 10, 10, 10, 10, 10, 10]\n",
       "hand.open_deg[0]"},
      {"silence_ticks_0", "[safety]\nsilence_ticks = 0\n", "safety.silence_ticks"},
      {"setup_speed_0", "[setup]\nspeed_deg_s = 0\n", "setup.speed_deg_s"},
      {"lockstep_timeout_0", "[bus]\nlockstep_timeout_ms = 0\n", "bus.lockstep_timeout_ms"},
      {"sim_reset_in_realtime", "[bus]\nmode = \"realtime\"\nsim_reset = true\n", "bus.sim_reset"},
      {"sim_reset_not_bool", "[bus]\nmode = \"lockstep\"\nsim_reset = 1\n", "bus.sim_reset"},
      {"discovery_tries_0", "[discovery]\ntries = 0\n", "discovery.tries"},
      {"socket_path_too_long",
       "[server]\nsocket = "
       "\"/run/lancio/"
       "000000000011111111112222222222333333333344444444445555555555666666666677777777778888888888999"
       "99999990000000000.sock\"\n",
       "server.socket"},
      {"compensation_gain_0", "[compensation]\ngain_per_s = 0\n", "compensation.gain_per_s"},
      {"compensation_gain_above_half_per_tick", "[compensation]\ngain_per_s = 60\n",
       "compensation.gain_per_s"},
      {"compensation_beyond_velocity_limit",
       "[compensation]\nmax_correction_deg_s = [20, 20, 20, 20, 150, 20, 20]\n",
       "compensation.max_correction_deg_s[4]"},
      {"compensation_max_0", "[compensation]\nmax_correction_deg_s = [20, 0, 20, 20, 20, 20, 20]\n",
       "compensation.max_correction_deg_s[1]"},
      {"compensation_deadband_negative", "[compensation]\ndeadband_mm = -1\n", "compensation.deadband_mm"},
      {"compensation_damping_0", "[compensation]\ndamping_mm_per_deg = 0\n",
       "compensation.damping_mm_per_deg"},
      {"compensation_jacobian_steps_0", "[compensation]\njacobian_steps = 0\n",
       "compensation.jacobian_steps"},
      {"compensation_jacobian_steps_51", "[compensation]\njacobian_steps = 51\n",
       "compensation.jacobian_steps"},
      {"compensation_target_shift_negative", "[compensation]\ntarget_shift_max_mm = -5\n",
       "compensation.target_shift_max_mm"},
      {"compensation_target_shift_huge", "[compensation]\ntarget_shift_max_mm = 500\n",
       "compensation.target_shift_max_mm"},
      {"compensation_joint_margin_negative", "[compensation]\njoint_margin_deg = -1\n",
       "compensation.joint_margin_deg"},
      {"compensation_unknown_key", "[compensation]\ngain = 5\n", "compensation.gain"},
      {"compensation_enabled_not_bool", "[compensation]\nenabled = \"yes\"\n", "compensation.enabled"},
      {"syntax_error", "[arm\nmax_velocity_deg_s = [\n", ""},
  };
  return cases;
}

struct AcceptedConfig {
  const char* name;
  const char* text;
};

inline const std::vector<AcceptedConfig>& accepted_configs() {
  static const std::vector<AcceptedConfig> cases = {
      {"empty", ""},
      {"slower_arm_smaller_zone",
       "[arm]\nmax_velocity_deg_s = [50, 60, 70, 80, 90, 100, 100]\nsetup_palm = [0.1, 0.55, 0.25]\n"
       "[safety]\nzone_y = [0.5, 0.75]\nzone_x = [-0.5, 0.5]\n"},
      {"whole_period_as_float", "[bus]\nperiod_ms = 5.0\n"},
      {"tcp_with_key", "[server]\nlisten = \"tcp:127.0.0.1:7447\"\nkey = \"@DIR@/key32\"\n"},
      {"priority_bounds_cpu_0", "[realtime]\npriority = 99\ncpu = 0\n"},
      {"priority_1", "[realtime]\npriority = 1\n"},
      {"fastest_arm", "[arm]\nmax_velocity_deg_s = [670, 670, 670, 670, 670, 670, 670]\n"},
      {"lockstep_15_char_interface", "[bus]\ncan = \"vcan01234567890\"\nmode = \"lockstep\"\n"},
      {"compensation_tuned",
       "[compensation]\nenabled = false\ngain_per_s = 50\ndeadband_mm = 0\n"
       "max_correction_deg_s = [200, 200, 200, 200, 100, 100, 100]\njacobian_steps = 50\n"},
  };
  return cases;
}

// A temporary directory with the key files the cases name, removed at the end.
class ConfigDir {
 public:
  explicit ConfigDir(const std::string& tag)
      : dir_(std::filesystem::temp_directory_path() /
             ("lancio-config-" + tag + "-" + std::to_string(::getpid()))) {
    std::filesystem::create_directories(dir_);
    key("key32", std::string(32, 'k'), 0600);
    key("key31", std::string(31, 'k'), 0600);
    key("key_world", std::string(32, 'w'), 0644);
  }
  ~ConfigDir() {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  ConfigDir(const ConfigDir&) = delete;
  ConfigDir& operator=(const ConfigDir&) = delete;

  const std::filesystem::path& path() const { return dir_; }

  // Writes the case's text (with @DIR@ replaced) to NAME.toml in the directory; returns its path.
  std::string write(const std::string& name, std::string text) const {
    for (std::size_t at; (at = text.find("@DIR@")) != std::string::npos;) text.replace(at, 5, dir_.string());
    const auto p = dir_ / (name + ".toml");
    std::ofstream(p) << text;
    return p.string();
  }

 private:
  void key(const char* name, const std::string& bytes, mode_t mode) const {
    const auto p = dir_ / name;
    std::ofstream(p, std::ios::binary) << bytes;
    ::chmod(p.c_str(), mode);
  }

  std::filesystem::path dir_;
};

}  // namespace lancio::test
