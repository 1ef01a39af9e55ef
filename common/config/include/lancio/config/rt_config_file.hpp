#pragma once
// lancio-rt's configuration file (TOML, firmware/app/lancio-rt.example.toml): one loader and one validation,
// read by lancio-rt and by every host binary that needs the arm (the planner's --config, babbling, the
// experiments, lancio-sim), so what the controller enforces and what the host plans against cannot drift
// apart.
//
// Every key is optional; a missing key keeps its default (lancio/common/robot.hpp for the arm, RtConfig for
// the rest). The loader refuses, naming the key and the reason: a file it cannot read or parse, unknown
// tables and keys, wrong types, arrays of the wrong length and non-finite numbers. The validation then
// refuses values the controller cannot use: out-of-range numbers (ports, SCHED_FIFO priorities, CPUs of this
// machine, interface names longer than the kernel's IFNAMSIZ, speeds beyond what the protocol encodes or a
// motor can do), a tick that is not a whole number of milliseconds, min >= max, soft limits outside the
// hardware limits, a setup posture outside the soft limits, a setup palm outside the safety zone, and a key
// file that is missing, unreadable or not a key. Checks about this machine (CPUs, the key file) are made
// against the machine that reads the file. Start-up only: allocates and throws.
#include <stdexcept>
#include <string>

#include "lancio/common/rt_config.hpp"

namespace lancio::config {

struct Bus {
  std::string can = "vcan0";      // SocketCAN interface
  std::string mode = "realtime";  // realtime | lockstep
  double period_ms = 10;          // control tick: a whole number of milliseconds (the boards run 1 ms loops)
  std::string log_can;            // candump -l log of every frame ("" = off)
  int lockstep_timeout_ms = 1000;
  // Lockstep only (refused in realtime): before every plan, lancio-sim puts the arm back at its start state
  // (RtConfig::sim_reset). For reproducible HIL runs (`lancio babble --stacks`); never on a robot.
  bool sim_reset = false;
};

struct Server {
  std::string socket;  // UNIX socket of the command server ("" = none)
  std::string listen;  // "tcp:HOST:PORT" or "HOST:PORT" ("" = no TCP; needs key)
  std::string key;     // HMAC key file (32 raw bytes or 64 hex characters)
  // Connections (CommandServerConfig): a client must send its first complete (TCP: signed) message within
  // first_message_timeout_s and then one at least every idle_timeout_s (0: no limit); at most max_clients at
  // once, reserved_clients of them never taken by unauthenticated TCP clients.
  double first_message_timeout_s = 5, idle_timeout_s = 300;
  int max_clients = 32, reserved_clients = 8;
};

struct Telemetry {
  std::string file;  // binary telemetry ("" = off)
  std::string csv;   // CSV, written live ("" = off)
};

struct Realtime {
  int priority = 80;  // SCHED_FIFO priority of the loop
  int cpu = -1;       // pin the loop to this CPU (-1 = no)
  bool lock_memory = true;
};

// The whole file. controller.dt_us follows bus.period_ms and controller.sim_reset bus.sim_reset (sync_tick).
struct RtConfigFile {
  Bus bus;
  Server server;
  Telemetry telemetry;
  Realtime realtime;
  rt::RtConfig controller;  // [arm] [hand] [safety] [setup] [discovery]

  // controller.dt_us from bus.period_ms and controller.sim_reset from bus.sim_reset (after they changed, e.g.
  // by a flag). validate() checks both agree.
  void sync_tick();
};

// A configuration refused: the file ("" for values that came from elsewhere, e.g. flags), the key
// ("bus.period_ms", "arm.max_velocity_deg_s[2]", "" for the file as a whole) and the reason. what() = "FILE:
// KEY: REASON".
class ConfigError : public std::runtime_error {
 public:
  ConfigError(std::string file, std::string key, std::string reason);
  const std::string& file() const { return file_; }
  const std::string& key() const { return key_; }
  const std::string& reason() const { return reason_; }

 private:
  std::string file_, key_, reason_;
};

// Parses the file into the defaults: syntax, unknown keys, types, array lengths, finite numbers. Throws
// ConfigError.
RtConfigFile read_file(const std::string& path);

// Checks the values (see the top of this file). Throws ConfigError with an empty file name.
void validate(const RtConfigFile& config);

// read_file + validate; every error names the file. What lancio-rt --check-config and the host's --config
// use.
RtConfigFile load(const std::string& path);

// The most a velocity limit may be: what VELOCITY_MOVE (and SET_MAX_VELOCITY) can encode and the motors can
// do.
double max_velocity_ceiling_deg_s();

}  // namespace lancio::config
