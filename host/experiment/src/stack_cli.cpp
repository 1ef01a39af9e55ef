// `lancio stack -- CMD...`: lancio-sim and lancio-rt in lockstep (the experiments' Stack), CMD run against
// them.
#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>
#include <fmt/ostream.h>

#include <CLI/CLI.hpp>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <ostream>

#include "internal.hpp"

namespace lancio::experiment {

namespace {

namespace fs = std::filesystem;

// Runs argv with this process's stdin, stdout, stderr and environment plus LANCIO_SOCKET=socket; waits for
// it. Returns its exit status (128 + the signal that killed it; 127 when it cannot be executed, as a shell
// says).
int run_command(const std::vector<std::string>& argv, const std::string& socket, std::ostream& err) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  // The command gets the terminal's Ctrl-C and stops its own way (babble aborts the plan); lancio stack waits
  // for it and stops the stack after it, so a Ctrl-C does not take lancio-rt away under the command.
  struct sigaction ignore {
  }, old{};
  ignore.sa_handler = SIG_IGN;
  sigemptyset(&ignore.sa_mask);
  ::sigaction(SIGINT, &ignore, &old);
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::sigaction(SIGINT, &old, nullptr);
    ::setenv("LANCIO_SOCKET", socket.c_str(), 1);
    ::execvp(args[0], args.data());
    const int e = errno;
    const std::string msg = fmt::format("lancio stack: cannot execute {}: {}\n", argv[0], std::strerror(e));
    ssize_t w = ::write(STDERR_FILENO, msg.data(), msg.size());
    (void)w;
    ::_exit(127);
  }
  int status = 0;
  if (pid < 0) {
    fmt::print(err, "lancio stack: fork failed: {}\n", std::strerror(errno));
    status = -1;
  } else {
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
  }
  ::sigaction(SIGINT, &old, nullptr);
  if (pid < 0) return 127;
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 1;
}

}  // namespace

CLI::App* add_stack(host::Commands& commands, StackArgs& a) {
  auto* s = commands.add(
      commands.root(), "stack",
      "start lancio-sim and lancio-rt in lockstep on the CAN interface, wait until lancio-rt holds the setup "
      "posture, run CMD with LANCIO_SOCKET set to lancio-rt's socket, stop both; exits with CMD's status",
      [&a](const host::Context& c) { return run_stack(a, c.err); });
  s->add_option("--profile", a.profile, "lancio-sim's profile: ideal | icub (default ideal)")
      ->check(CLI::IsMember({"ideal", "icub"}));
  s->add_option("--seed", a.seed, "lancio-sim's seed (default 1)");
  s->add_option("--config", a.config, "lancio-rt's TOML configuration (also lancio-sim's setup posture)")
      ->check(CLI::ExistingFile);
  s->add_option("--sim", a.sim_path,
                "lancio-sim binary (default: beside lancio, in its build tree, or on $PATH)");
  s->add_option("--rt", a.rt_path,
                "lancio-rt binary (default: beside lancio, in its build tree, or on $PATH)");
  s->add_option("--can", a.can, "CAN interface (default $LANCIO_CAN, else vcan0)")
      ->envname("LANCIO_CAN")
      ->default_val("vcan0");
  s->add_option(
      "--logs", a.logs_dir,
      "where sim.out, rt.out and lancio-rt's socket go (default: a temporary directory, removed when CMD "
      "succeeds)");
  s->add_flag("--log-can", a.log_can, "also write both candump logs (sim-can.log, rt-can.log) into --logs");
  s->add_flag("--sim-reset", a.sim_reset,
              "lancio-rt --sim-reset: lancio-sim puts the arm back at its start state before every plan, so "
              "each plan's run depends on the plan alone (what `lancio babble --stacks` uses)");
  s->add_flag("--quiet", a.quiet, "no progress lines");
  s->add_option("CMD", a.command, "the command to run, after --")->required();
  return s;
}

host::ExitCode run_stack(const StackArgs& a, std::ostream& err) {
  std::string logs = a.logs_dir;
  bool temporary = false;
  if (logs.empty()) {
    std::string tmpl = (fs::temp_directory_path() / "lancio-stack.XXXXXX").string();
    if (::mkdtemp(tmpl.data()) == nullptr) {
      fmt::print(err, "lancio stack: cannot make a directory in {}: {}\n", fs::temp_directory_path().string(),
                 std::strerror(errno));
      return host::ExitCode::refused;
    }
    logs = tmpl;
    temporary = true;
  }
  detail::StackOptions so = detail::stack_options_of(a, host::Endpoint{}, logs, err);
  so.use_running = false;
  so.log_can = a.log_can;
  so.sim_reset = a.sim_reset;
  so.who = "stack";
  int status = 0;
  try {
    detail::Stack stack(so);
    stack.open(a.seed);
    status = run_command(a.command, stack.endpoint().unix_path, err);
    stack.stop();
  } catch (const detail::UsageError& e) {
    fmt::print(err, "lancio stack: {}\n", e.what());
    return host::ExitCode::usage;
  } catch (const std::exception& e) {
    // No stack (a binary missing, no CAN interface, lancio-rt not ready): the logs stay for a look.
    fmt::print(err, "lancio stack: {}; logs in {}\n", e.what(), logs);
    return host::ExitCode::cannot_connect;
  }
  if (status == 0 && temporary) {
    std::error_code ec;
    fs::remove_all(logs, ec);
  } else if (status != 0) {
    fmt::print(err, "lancio stack: {} exited with status {}; logs in {}\n", a.command.front(), status, logs);
  }
  // CMD's own status, passed through as env(1) and timeout(1) do.
  return static_cast<host::ExitCode>(status);
}

}  // namespace lancio::experiment
