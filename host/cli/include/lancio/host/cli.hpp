#pragma once
// The `lancio` command line (host/cli). Exit codes, for scripts:
//   0  ok (request accepted, plan ran to its end)
//   1  refused by the controller, plan faulted / timed out / was interrupted, or a bad input file
//   2  usage (unknown command, bad option value)
//   3  cannot connect (no socket, refused, connection lost, answers that fail authentication)
#include <iosfwd>

namespace lancio::host {

enum ExitCode : int { kExitOk = 0, kExitRejected = 1, kExitUsage = 2, kExitConnect = 3 };

// Runs the CLI with argv; writes results to out and diagnostics to err. Host only.
int cli_main(int argc, char** argv, std::ostream& out, std::ostream& err);

}  // namespace lancio::host
