#include "lancio/hil/sim_process.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>

namespace lancio::hil {

std::string default_sim_path() {
  const char* env = std::getenv("LANCIO_SIM");
  if (env != nullptr && *env != '\0') return env;
#ifdef LANCIO_SIM_PATH
  return LANCIO_SIM_PATH;
#else
  return "lancio-sim";
#endif
}

SimProcess::SimProcess(SimOptions o) {
  argv_ = {
      o.path, "--can", o.can, "--mode", o.mode, "--profile", o.profile, "--seed", std::to_string(o.seed)};
  if (!o.log_file.empty()) {
    argv_.push_back("--log");
    argv_.push_back(o.log_file);
  }
  if (o.quiet) argv_.push_back("--quiet");
  argv_.insert(argv_.end(), o.extra.begin(), o.extra.end());

  const char* tmp = std::getenv("TMPDIR");
  std::string templ = std::string(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp") + "/lancio-sim-out-XXXXXX";
  std::vector<char> name(templ.begin(), templ.end());
  name.push_back('\0');
  const int fd = mkstemp(name.data());
  if (fd < 0)
    throw HilError("cannot create the lancio-sim output file " + templ + ": " + std::strerror(errno));
  output_path_ = name.data();

  std::vector<char*> args;
  for (auto& a : argv_) args.push_back(a.data());
  args.push_back(nullptr);

  pid_ = fork();
  if (pid_ < 0) {
    ::close(fd);
    throw HilError(std::string("fork failed: ") + std::strerror(errno));
  }
  if (pid_ == 0) {
    ::dup2(fd, STDOUT_FILENO);
    ::dup2(fd, STDERR_FILENO);
    ::close(fd);
    ::execvp(args[0], args.data());
    const std::string msg = std::string("exec ") + args[0] + " failed: " + std::strerror(errno) + "\n";
    (void)!::write(STDERR_FILENO, msg.data(), msg.size());
    ::_exit(127);
  }
  ::close(fd);
}

SimProcess::~SimProcess() {
  try {
    stop();
  } catch (...) {
  }
  if (!output_path_.empty() && std::getenv("LANCIO_KEEP_SIM_OUTPUT") == nullptr)
    ::unlink(output_path_.c_str());
}

std::string SimProcess::command_line() const {
  std::string s;
  for (const auto& a : argv_) s += (s.empty() ? "" : " ") + a;
  return s;
}

bool SimProcess::reap(bool block) {
  if (exited_ || pid_ <= 0) return true;
  int st = 0;
  const pid_t r = ::waitpid(pid_, &st, block ? 0 : WNOHANG);
  if (r == pid_) {
    exited_ = true;
    status_ = WIFEXITED(st) ? WEXITSTATUS(st) : (WIFSIGNALED(st) ? 128 + WTERMSIG(st) : -1);
    return true;
  }
  return false;
}

bool SimProcess::running() {
  return !reap(false);
}

int SimProcess::stop(std::chrono::milliseconds grace) {
  if (reap(false)) return status_;
  ::kill(pid_, SIGINT);
  const auto deadline = std::chrono::steady_clock::now() + grace;
  while (std::chrono::steady_clock::now() < deadline) {
    if (reap(false)) return status_;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ::kill(pid_, SIGKILL);
  reap(true);
  return status_;
}

std::string SimProcess::output() const {
  std::ifstream in(output_path_);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void SimProcess::wait_ready(Master& master, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (!running()) {
      throw HilError("lancio-sim exited (status " + std::to_string(status_) +
                     ") before answering board info: `" + command_line() + "`\n" + output());
    }
    if (master.board_info(1, std::chrono::milliseconds(100))) break;
    if (std::chrono::steady_clock::now() > deadline) {
      throw HilError("lancio-sim did not answer board info of board 1 within " +
                     std::to_string(timeout.count()) + " ms: `" + command_line() + "`\n" + output());
    }
  }
  master.drain();
}

}  // namespace lancio::hil
