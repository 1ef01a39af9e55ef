#pragma once
// The `lancio` command line (host/cli). Its exit codes, for scripts, are ExitCode (exit_code.hpp):
//   0    ok (request accepted, plan ran to its end, the job done)
//   1    refused by the controller, plan faulted / timed out, or a bad input file
//   2    usage (unknown command, bad option value)
//   3    cannot connect (no socket, refused, connection lost, answers that fail authentication)
//   130  interrupted (SIGINT during babble, an experiment or a throw job: the plan aborted, records kept)
// Every verb is registered through Commands (commands.hpp) by the module that implements it.
#include <iosfwd>

#include "lancio/host/commands.hpp"
#include "lancio/host/exit_code.hpp"

namespace lancio::host {

// Runs the CLI with argv; writes results to out and diagnostics to err. Host only.
ExitCode cli_main(int argc, char** argv, std::ostream& out, std::ostream& err);

}  // namespace lancio::host
