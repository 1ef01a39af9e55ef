#pragma once
// What `lancio` and every one of its verbs exit with (host/cli): one enum for every host module, no literal
// exit numbers. Host only.
#include <iosfwd>

namespace lancio::host {

// The exit status of `lancio` and of every verb, for scripts. The only exit codes the host uses.
enum class ExitCode : int {
  ok = 0,              // request accepted, plan ran to its end, the job is done
  refused = 1,         // refused by the controller, plan faulted / timed out, a bad input file, a failed job
  usage = 2,           // unknown command, bad option value
  cannot_connect = 3,  // no socket, refused, connection lost, answers that fail authentication, no stack
  // SIGINT: the plan was aborted, what was recorded is kept (128 + SIGINT, as a shell reports it).
  interrupted = 130,
};

inline int exit_status(ExitCode code) {
  return static_cast<int>(code);
}

// "usage", "cannot connect", ...
const char* to_string(ExitCode code);

// "2 (usage)": for messages and test failures.
std::ostream& operator<<(std::ostream& os, ExitCode code);

}  // namespace lancio::host
