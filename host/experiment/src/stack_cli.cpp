// `lancio stack -- CMD...`: lancio-sim and lancio-rt in lockstep (the experiments' Stack, over
// lancio::launch), CMD run against them.
#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>
#include <fmt/ostream.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <ostream>

#include "internal.hpp"

namespace lancio::experiment {

namespace {

namespace fs = std::filesystem;

// Runs argv with this process's stdin, stdout, stderr and environment plus `env` (NAME=VALUE, replacing those
// names); waits for it. Returns its exit status (128 + the signal that killed it; 127 when it cannot be
// executed, as a shell says).
int run_command(const std::vector<std::string>& argv, const std::vector<std::string>& env,
                std::ostream& err) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  // The environment is made before fork: between fork and exec only async-signal-safe calls.
  std::vector<std::string> environment;
  for (char** e = environ; *e != nullptr; ++e) {
    const std::string_view entry = *e;
    const auto replaced = [&](const std::string& v) {
      const auto eq = v.find('=');
      return entry.size() > eq && entry.substr(0, eq + 1) == std::string_view(v).substr(0, eq + 1);
    };
    if (std::none_of(env.begin(), env.end(), replaced)) environment.emplace_back(entry);
  }
  environment.insert(environment.end(), env.begin(), env.end());
  std::vector<char*> envp;
  for (auto& e : environment) envp.push_back(e.data());
  envp.push_back(nullptr);
  // The command gets the terminal's Ctrl-C and stops its own way (babble aborts the plan); lancio stack waits
  // for it and stops the stack after it, so a Ctrl-C does not take lancio-rt away under the command.
  struct sigaction ignore {
  }, old{};
  ignore.sa_handler = SIG_IGN;
  sigemptyset(&ignore.sa_mask);
  ::sigaction(SIGINT, &ignore, &old);
  const std::string cannot = fmt::format("lancio stack: cannot execute {}: ", argv[0]);
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::sigaction(SIGINT, &old, nullptr);
    ::execvpe(args[0], args.data(), envp.data());
    const char* why = std::strerror(errno);
    ssize_t w = ::write(STDERR_FILENO, cannot.data(), cannot.size());
    w = ::write(STDERR_FILENO, why, std::strlen(why));
    w = ::write(STDERR_FILENO, "\n", 1);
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
      "start lancio-sim and lancio-rt in lockstep on the CAN interface, wait until lancio-rt is up "
      "(holding the setup posture, or running the plan an --rt-arg=--plan gave it), run CMD with "
      "LANCIO_SOCKET set to lancio-rt's socket and LANCIO_SIM_PID, LANCIO_RT_PID to their process ids, stop "
      "both (lancio-rt first); exits with CMD's status",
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
  // A repeatable pass-through: one argument each, so a `--` after it still starts CMD.
  const auto pass_through = [s](const char* name, std::vector<std::string>& args, const std::string& help) {
    s->add_option(name, args, help)
        ->expected(1)
        ->allow_extra_args(false)
        ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  };
  pass_through("--sim-arg", a.sim_args,
               "one more argument for lancio-sim's command line, passed as it is (repeat it; write a flag as "
               "--sim-arg=--drop --sim-arg=0.01)");
  pass_through("--rt-arg", a.rt_args,
               "one more argument for lancio-rt's command line, passed as it is (repeat it; e.g. "
               "--rt-arg=--listen --rt-arg=tcp:127.0.0.1:7000)");
  s->add_flag("--check-stop", a.check_stop,
              "exit 1 when CMD succeeded but lancio-rt or lancio-sim did not exit 0 when stopped");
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
  so.sim_args = a.sim_args;
  so.rt_args = a.rt_args;
  so.sim_reset = a.sim_reset;
  so.who = "stack";
  int status = 0;
  detail::Stack::Stopped stopped;
  try {
    detail::Stack stack(so);
    stack.open(a.seed);
    status = run_command(
        a.command,
        {"LANCIO_SOCKET=" + stack.endpoint().unix_path, "LANCIO_SIM_PID=" + std::to_string(stack.sim_pid()),
         "LANCIO_RT_PID=" + std::to_string(stack.rt_pid())},
        err);
    stopped = stack.stop();
  } catch (const detail::UsageError& e) {
    fmt::print(err, "lancio stack: {}\n", e.what());
    return host::ExitCode::usage;
  } catch (const std::exception& e) {
    // No stack (a binary missing, no CAN interface, lancio-rt not ready): the logs stay for a look.
    fmt::print(err, "lancio stack: {}; logs in {}\n", e.what(), logs);
    return host::ExitCode::cannot_connect;
  }
  if (!a.quiet)
    fmt::print(err, "stack: stopped: lancio-rt {}, lancio-sim {}\n", stopped.rt_text, stopped.sim_text);
  const bool clean_stop = stopped.rt_status == 0 && stopped.sim_status == 0;
  if (status == 0 && a.check_stop && !clean_stop) {
    fmt::print(err, "lancio stack: --check-stop: lancio-rt {}, lancio-sim {} when stopped; logs in {}\n",
               stopped.rt_text, stopped.sim_text, logs);
    return host::ExitCode::refused;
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
