#pragma once
// A lancio-sim child process for HIL tests, benchmarks and the demo: its options, and a readiness wait
// through the test's own bus master. The process itself is lancio::launch::Child (common/launch), as under
// `lancio stack`. Not real-time safe; throws HilError.
#include <sys/types.h>

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "lancio/hil/client.hpp"

namespace lancio::launch {
class Child;
}

namespace lancio::hil {

// The lancio-sim binary: $LANCIO_SIM if set, else the path the build baked in (LANCIO_SIM_PATH), else
// "lancio-sim" looked up on PATH.
std::string default_sim_path();

struct SimOptions {
  std::string path = default_sim_path();  // a path (with a '/'), or a name looked up on $PATH
  std::string can = default_can_interface();
  std::string mode = "lockstep";  // lockstep | realtime
  std::string profile = "ideal";  // ideal | icub
  unsigned seed = 1;
  std::string log_file;            // --log FILE (candump -l), empty: none
  bool quiet = true;               // --quiet
  std::vector<std::string> extra;  // further flags, e.g. {"--drop", "0.1"}
};

class SimProcess {
 public:
  // Starts lancio-sim with the options' flags; stdout and stderr go to a temporary file (see output()),
  // removed when this is destroyed unless $LANCIO_KEEP_SIM_OUTPUT is set.
  explicit SimProcess(SimOptions options = {});
  ~SimProcess();  // stop()
  SimProcess(const SimProcess&) = delete;
  SimProcess& operator=(const SimProcess&) = delete;

  // Polls board 1's board info until it answers; throws HilError if the process exits or timeout passes.
  // Drains whatever else arrived afterwards so the master starts from a quiet bus.
  void wait_ready(Master& master, std::chrono::milliseconds timeout = std::chrono::seconds(20));
  // SIGTERM, wait up to grace, then SIGKILL. Returns the exit status (128 + signal when killed by a signal).
  // Idempotent: later calls return the same status.
  int stop(std::chrono::milliseconds grace = std::chrono::seconds(5));
  bool running();  // the child has not exited yet
  pid_t pid() const;
  std::string output() const;  // everything the child wrote to stdout/stderr so far
  const std::vector<std::string>& argv() const;
  std::string command_line() const;

 private:
  std::string output_path_;
  std::unique_ptr<launch::Child> child_;
};

}  // namespace lancio::hil
