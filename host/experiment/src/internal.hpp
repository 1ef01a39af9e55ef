#pragma once
// The experiment's private pieces: the stack (lancio-sim + lancio-rt started through lancio::launch, or a
// running lancio-rt), the CAN recorder thread and the plan runner. See experiment.hpp for the contract.
#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "lancio/host/client.hpp"
#include "lancio/host/experiment.hpp"

struct sigaction;

namespace lancio::socketcan {
class SocketCanBus;
}
namespace lancio::launch {
class Child;
}

namespace lancio::experiment::detail {

// A bad option (`lancio` exits with 2).
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// No controller: the endpoint does not answer and ours cannot be started or died (exit 3).
struct StackError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// SIGINT while waiting (exit 130).
struct Interrupted : std::runtime_error {
  Interrupted() : std::runtime_error("interrupted") {}
};

using Interrupt = std::function<bool()>;

// While one lives, SIGINT sets interrupted() (a second SIGINT kills the process); the old handler comes back
// after it. Nested scopes are fine (lancio throw calibrate runs experiments).
bool interrupted();
class SigintScope {
 public:
  SigintScope();
  ~SigintScope();
  SigintScope(const SigintScope&) = delete;
  SigintScope& operator=(const SigintScope&) = delete;

 private:
  std::unique_ptr<struct sigaction> old_;
};

// Step ticks with the unseen ones (0) filled in from a seen one (step k runs in tick first + k); empty if
// none seen.
std::vector<std::uint64_t> complete_ticks(const std::vector<std::uint64_t>& step_ticks);

// ---- the CAN recorder ----
// Listens on the interface (never sends) with kernel filters for TICK, TRUTH, BALL, PALM and lancio-rt's
// polling commands to boards 4..8 (the hand joints 7..15 are boards 4 axis 1 .. 8), and writes every frame it
// receives to a candump -l log from its own thread.
class CanRecorder {
 public:
  // "" if the interface can be opened for listening, else why not.
  static std::string probe(const std::string& iface);
  // Throws StackError if the interface cannot be opened, std::runtime_error if the log cannot be written.
  CanRecorder(const std::string& iface, const std::string& log_path);
  ~CanRecorder();
  CanRecorder(const CanRecorder&) = delete;
  CanRecorder& operator=(const CanRecorder&) = delete;

  // The highest TICK seen so far (0: none).
  std::uint64_t last_tick() const { return last_tick_.load(); }
  // Waits until TICK(tick) was seen (then every state frame of tick - 1 is in: lancio-rt sends TICK(t) only
  // after the simulator's TICK_DONE(t - 1), its last frame of that tick). false on timeout.
  bool wait_for_tick(std::uint64_t tick, std::chrono::milliseconds timeout) const;
  // Drains what the socket holds, stops the thread, closes the log. Idempotent.
  void stop();
  std::uint64_t frames() const { return frames_.load(); }
  std::uint64_t dropped() const { return dropped_.load(); }  // frames the kernel dropped for this socket
  std::string error() const;

 private:
  void loop();
  std::string iface_;
  std::unique_ptr<socketcan::SocketCanBus> bus_;
  std::FILE* file_ = nullptr;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> last_tick_{0}, frames_{0}, dropped_{0};
  mutable std::mutex error_mutex_;
  std::string error_;
};

// ---- the stack ----
struct StackOptions {
  host::Endpoint endpoint;  // the user's (--socket / --tcp)
  std::string can, profile, sim_path, rt_path, config, logs_dir;
  // Appended to lancio-sim's and lancio-rt's command lines as they are (`lancio stack --sim-arg / --rt-arg`).
  std::vector<std::string> sim_args, rt_args;
  std::ostream* progress = nullptr;
  Interrupt interrupted;
  // A lancio-rt that answers at endpoint is used; false: always start our own.
  bool use_running = true;
  // lancio-sim --log and lancio-rt --log-can into logs_dir (the experiments measure from them).
  bool log_can = true;
  // lancio-rt --sim-reset: lancio-sim puts the arm back at its start state before every plan.
  bool sim_reset = false;
  std::string who =
      "experiment";  // the prefix of its progress lines and of the header lines in sim.out, rt.out
};

// The stack options every job takes from its command line the same way (--socket/--tcp, --can, --profile,
// --sim, --rt, --config, --quiet); the caller sets what differs (use_running, log_can, who, interrupted).
template <typename JobArgs>
StackOptions stack_options_of(const JobArgs& a, const host::Endpoint& endpoint, std::string logs_dir,
                              std::ostream& err) {
  StackOptions so;
  so.endpoint = endpoint;
  so.can = a.can;
  so.profile = a.profile;
  so.sim_path = a.sim_path;
  so.rt_path = a.rt_path;
  so.config = a.config.empty() ? "" : std::filesystem::absolute(a.config).string();
  so.logs_dir = std::move(logs_dir);
  so.progress = a.quiet ? nullptr : &err;
  return so;
}

class Stack {
 public:
  explicit Stack(StackOptions o);
  ~Stack();
  Stack(const Stack&) = delete;
  Stack& operator=(const Stack&) = delete;

  // Decides without starting anything: the endpoint's lancio-rt if it answers a status request, else our own
  // (the binaries found, the CAN interface there). Throws StackError, UsageError (--sim / --rt not
  // executable).
  void prepare();
  // prepare(), then starts lancio-sim (seed) and lancio-rt if they are ours. Throws as prepare, and
  // Interrupted.
  void open(std::uint64_t seed);
  // Own stack: stops both and starts them again (the ball back in the hand). External: nothing.
  void restart(std::uint64_t seed);
  // How our children ended when stop() stopped them (-1: not ours, or not started).
  struct Stopped {
    int rt_status = -1, sim_status = -1;
    std::string rt_text, sim_text;  // "exited with status 0", ...
  };
  // lancio-rt, then lancio-sim. Idempotent (a second call returns what the first stopped: nothing).
  Stopped stop();
  bool own() const { return own_; }
  bool is_open() const { return open_; }
  const host::Endpoint& endpoint() const { return own_ ? own_endpoint_ : o_.endpoint; }
  const std::string& can() const { return o_.can; }
  // Our children's process ids (0 when not running ours).
  pid_t sim_pid() const;
  pid_t rt_pid() const;
  std::string describe() const;
  // Own stack: throws StackError naming a child that exited, with the end of its output.
  void check_alive();

 private:
  void start_own(std::uint64_t seed);
  void probe_can() const;
  void say(const std::string& line) const;
  StackOptions o_;
  bool prepared_ = false, own_ = false, open_ = false;
  int starts_ = 0;
  std::string sim_bin_, rt_bin_, socket_dir_;
  host::Endpoint own_endpoint_;
  std::unique_ptr<launch::Child> sim_, rt_;
};

// ---- running one plan ----
struct PlanToRun {
  std::vector<std::uint8_t> plan_bytes;
  const std::vector<std::uint8_t>* model_bytes = nullptr;
  int steps = 0;
  bool is_throw = false;
};

struct RunOutcome {
  Executed executed;
  std::vector<std::uint64_t> step_ticks;   // per plan step (0: not seen)
  std::map<std::uint64_t, Vec3> measured;  // telemetry: lancio-rt's measured palm at the start of tick
  bool interrupted = false;
};

// One connection to lancio-rt, subscribed to the telemetry stream, that runs plans one after the other.
class Runner {
 public:
  // Throws host::ConnectError / host::ProtocolError.
  explicit Runner(const host::Endpoint& endpoint);
  // Makes lancio-rt ready (resets a latched fault), uploads (model inline), starts, follows the telemetry
  // until the plan ended and the post-plan window passed (reach: settle_ticks; throw: the ball landed or
  // wait_ticks), then waits for the recorder to have every frame up to there. Throws host::ConnectError /
  // ProtocolError (the connection), StackError (lancio-rt stuck), Interrupted (before the plan started).
  RunOutcome run(const PlanToRun& plan, CanRecorder* recorder, const Interrupt& interrupted);
  command::StatusInfo status() { return c_.request(command::Type::status).status; }

 private:
  command::StatusInfo make_ready(const Interrupt& interrupted);
  void drain();
  host::Connection c_;
  std::uint64_t dropped_ = 0;
};

}  // namespace lancio::experiment::detail
