#pragma once
// Starting lancio-sim and lancio-rt as child processes, finding their binaries and waiting until they are
// ready: the one launcher under `lancio stack`, the experiments' own stack (host/experiment), the HIL
// client's lancio-sim (hil/client) and the stacks of `lancio babble --stacks` (host/babble). Host and test
// tooling only: it forks, allocates and throws; lancio-rt never links it.
#include <sys/types.h>

#include <chrono>
#include <csignal>
#include <cstdint>
#include <functional>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace lancio::launch {

// A child that cannot be started, died, or was not ready in time; the message names the program and, for one
// that ran, how it ended and the end of its output.
struct Error : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// A program the user named (--sim, --rt) is not an executable file: a usage error.
struct BadProgram : Error {
  using Error::Error;
};
// The caller's interrupt check said stop while waiting.
struct Interrupted : Error {
  Interrupted() : Error("interrupted") {}
};

// ---- child processes ----
struct ChildOptions {
  std::string name{};               // "lancio-sim": in messages
  std::vector<std::string> argv{};  // argv[0] is a path, run as it is (no $PATH search: find_program() or
                                    // command_path() first)
  std::string output_path{};        // stderr, and stdout unless stdout_path, are appended to this file
  std::string stdout_path{};        // when given: stdout goes here instead (truncated), e.g. a --json summary
  std::vector<std::pair<std::string, std::string>> set_env{};  // set in its environment
  std::vector<std::string> unset_env{};                        // removed from its environment
  int nice = 0;                                                // added to the parent's niceness (nice(2))
  int stop_signal = SIGTERM;                                   // what stop() sends first
  // The stop signals go to its whole process group, and once it ended whatever it left in the group is
  // killed: for a wrapper that starts processes of its own (hil/with-vcan's guest).
  bool whole_group = false;
};

class Child {
 public:
  // Starts argv[0] with stdin from /dev/null, stdout and stderr appended to output_path, in its own process
  // group (a Ctrl-C at the terminal reaches the parent only, which stops its children in order), with SIGTERM
  // as its parent-death signal (it dies with the parent, even one killed by SIGKILL). Throws Error if it
  // cannot be started (the exec error included).
  explicit Child(ChildOptions options);
  ~Child();  // stop()
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  const std::string& name() const { return o_.name; }
  pid_t pid() const { return pid_; }
  const std::vector<std::string>& argv() const { return o_.argv; }
  std::string command_line() const;  // argv joined by spaces
  const std::string& output_path() const { return o_.output_path; }

  // false once it exited (then reaped here; exit_status() and exit_text() say how).
  bool alive();
  // As a shell says it: the exit code, 128 + the signal that killed it; -1 while it runs.
  int exit_status() const;
  std::string exit_text() const;  // "exited with status 0", "killed by signal 9 (Killed)", "running"
  // The stop signal, then SIGKILL after `grace`; reaps it. Returns exit_status(). Idempotent.
  int stop(std::chrono::milliseconds grace = std::chrono::seconds(2));
  // Only sends the stop signal (to several children at once, each then stop()ped); nothing once it ended.
  void signal_stop();
  // Its output file from byte `from` on; the last `lines` non-empty lines of it, indented, for error messages
  // (of a line redrawn in place with \r, what it showed last).
  std::string output(std::size_t from = 0) const;
  std::string tail(int lines = 15) const;
  std::size_t output_size() const;

 private:
  void reaped(int status);
  pid_t signal_target() const { return o_.whole_group ? -pid_ : pid_; }  // its group, or itself

  ChildOptions o_;
  pid_t pid_ = -1;
  bool reaped_ = false, killed_ = false;
  int status_ = 0;  // waitpid's
};

// ---- finding a program ----
struct ProgramSearch {
  std::string name{};    // "lancio-sim"
  std::string given{};   // a path the user gave (must be an executable file, else BadProgram); empty: search
  std::string option{};  // the option that gives it ("--sim"), named in the errors
  // Tried relative to the directory of the running executable (/proc/self/exe), in order, before a sibling of
  // the same name and $PATH: the build tree's layout, e.g. "../../hil/sim/lancio-sim" from host/cli/.
  std::vector<std::string> beside_self{};
};
// The absolute path of the program. Throws BadProgram (a given path that is not executable) or Error listing
// where it looked and the option to give it.
std::string find_program(const ProgramSearch& search);
// A command as a shell finds it: a name with a '/' as it is (must be an executable file), a bare name on
// $PATH. Throws Error naming it.
std::string command_path(const std::string& command);

// ---- the two programs' command lines ----
struct SimCommand {
  std::string program{};             // the lancio-sim binary
  std::string can = "vcan0";         // --can
  std::string mode = "lockstep";     // --mode lockstep | realtime
  std::string profile = "ideal";     // --profile ideal | icub
  std::uint64_t seed = 1;            // --seed
  std::string config{};              // --config (lancio-rt's TOML: the arm starts at its setup posture)
  std::string can_log{};             // --log FILE (candump -l)
  bool quiet = false;                // --quiet (then it never prints its on-the-bus line)
  std::vector<std::string> extra{};  // further flags, passed as they are (fault injection, ...)
};
std::vector<std::string> argv_of(const SimCommand& c);
// The line lancio-sim prints (without --quiet) once its interface is open: "lockstep on vcan0". From then on
// lancio-rt's discovery finds its boards.
std::string on_bus_line(const SimCommand& c);

struct RtCommand {
  std::string program{};          // the lancio-rt binary
  std::string can = "vcan0";      // --can
  std::string mode = "lockstep";  // --mode lockstep | realtime
  bool no_realtime = true;        // --no-realtime: no SCHED_FIFO / mlockall (HIL, not a robot)
  std::string config{};           // --config
  std::string socket{};           // --socket (the command server)
  std::string can_log{};          // --log-can FILE
  // --sim-reset (lockstep only): before every plan lancio-sim puts the arm back at its start state.
  bool sim_reset = false;
  std::vector<std::string> extra{};  // further flags, passed as they are
};
std::vector<std::string> argv_of(const RtCommand& c);

// ---- waiting until ready ----
// One look: true when ready; `note` may say what it saw (for the timeout message). It may throw to give up.
using Probe = std::function<bool(std::string& note)>;
using InterruptCheck = std::function<bool()>;

// Calls `ready` every `poll` until it returns true. Throws Error when a child in `watch` exits first (naming
// it, how it ended and the end of its output), or when `timeout` passes ("<what> not within N s (last:
// note)"); Interrupted when `interrupted` says so. `what` reads after "waiting until": "lancio-rt is ready".
void wait_until(const std::string& what, const Probe& ready, std::initializer_list<Child*> watch,
                std::chrono::milliseconds timeout,
                std::chrono::milliseconds poll = std::chrono::milliseconds(20),
                const InterruptCheck& interrupted = {});
// wait_until the child's output from byte `from` on contains `text`.
void wait_for_output(Child& child, const std::string& text, std::size_t from,
                     std::chrono::milliseconds timeout, const InterruptCheck& interrupted = {});

}  // namespace lancio::launch
