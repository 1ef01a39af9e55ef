// Child processes (lancio-sim, lancio-rt) and finding their binaries.
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <thread>

#include "internal.hpp"

namespace lancio::experiment::detail {

namespace {

bool executable_file(const std::filesystem::path& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode) && ::access(p.c_str(), X_OK) == 0;
}

// Writes a message from the child between fork and exec (async-signal-safe: write only).
void child_say(int fd, const char* a, const char* b) {
  auto put = [fd](const char* s) {
    std::size_t n = 0;
    while (s[n]) ++n;
    ssize_t r = ::write(fd, s, n);
    (void)r;
  };
  put(a);
  put(b);
  put("\n");
}

}  // namespace

Child::Child(std::string name, const std::vector<std::string>& argv, const std::string& output_path, int nice)
    : name_(std::move(name)), output_(output_path) {
  // Everything the child needs is prepared before fork: after it, in a process with threads, only
  // async-signal-safe calls are allowed until exec.
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const int out = ::open(output_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (out < 0)
    throw StackError(fmt::format("{}: cannot open {}: {}", name_, output_path, std::strerror(errno)));
  const int null_in = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
  int exec_pipe[2];  // the child writes its exec errno here; closed by a successful exec (O_CLOEXEC)
  if (null_in < 0 || ::pipe2(exec_pipe, O_CLOEXEC) != 0) {
    const int e = errno;
    ::close(out);
    if (null_in >= 0) ::close(null_in);
    throw StackError(fmt::format("{}: cannot prepare the process: {}", name_, std::strerror(e)));
  }
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int e = errno;
    ::close(out), ::close(null_in), ::close(exec_pipe[0]), ::close(exec_pipe[1]);
    throw StackError(fmt::format("{}: fork failed: {}", name_, std::strerror(e)));
  }
  if (pid == 0) {
    // Own process group: a Ctrl-C at the terminal reaches `lancio` only, which stops the plan and then us in
    // order.
    (void)::setpgid(0, 0);
    // Die with `lancio` even when it is killed (SIGKILL runs no destructor).
    (void)::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(127);  // the parent already died before the prctl
    // Lockstep runs flat out; niced, it leaves the CPU to `lancio`'s recorder and requests (one CPU under
    // UML).
    (void)::setpriority(PRIO_PROCESS, 0, nice);
    sigset_t none;
    sigemptyset(&none);
    (void)::sigprocmask(SIG_SETMASK, &none, nullptr);
    struct sigaction dfl {};
    dfl.sa_handler = SIG_DFL;
    for (int sig : {SIGINT, SIGTERM, SIGPIPE, SIGCHLD}) (void)::sigaction(sig, &dfl, nullptr);
    ::dup2(null_in, 0);
    ::dup2(out, 1);
    ::dup2(out, 2);
    ::execv(args[0], args.data());
    const int e = errno;
    ssize_t w = ::write(exec_pipe[1], &e, sizeof e);
    (void)w;
    child_say(2, "lancio experiment: cannot execute ", args[0]);
    ::_exit(127);
  }
  ::close(out);
  ::close(null_in);
  ::close(exec_pipe[1]);
  int child_errno = 0;
  ssize_t n;
  do {
    n = ::read(exec_pipe[0], &child_errno, sizeof child_errno);
  } while (n < 0 && errno == EINTR);
  ::close(exec_pipe[0]);
  pid_ = pid;
  if (n == static_cast<ssize_t>(sizeof child_errno)) {
    int st = 0;
    ::waitpid(pid, &st, 0);
    reaped_ = true;
    status_ = st;
    throw StackError(fmt::format("{}: cannot execute {}: {}", name_, argv[0], std::strerror(child_errno)));
  }
}

Child::~Child() {
  terminate();
}

bool Child::alive() {
  if (reaped_) return false;
  int st = 0;
  const pid_t r = ::waitpid(pid_, &st, WNOHANG);
  if (r == pid_) {
    reaped_ = true;
    status_ = st;
    return false;
  }
  return r == 0;
}

std::string Child::exit_text() const {
  if (!reaped_) return "running";
  if (WIFEXITED(status_)) return fmt::format("exited with status {}", WEXITSTATUS(status_));
  if (WIFSIGNALED(status_))
    return fmt::format("killed by signal {} ({})", WTERMSIG(status_), ::strsignal(WTERMSIG(status_)));
  return "ended";
}

std::string Child::terminate(std::chrono::milliseconds grace) {
  if (pid_ <= 0 || !alive()) return exit_text();
  ::kill(pid_, SIGTERM);
  const auto deadline = std::chrono::steady_clock::now() + grace;
  while (std::chrono::steady_clock::now() < deadline) {
    if (!alive()) return exit_text();
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ::kill(pid_, SIGKILL);
  int st = 0;
  while (::waitpid(pid_, &st, 0) < 0 && errno == EINTR) {
  }
  reaped_ = true;
  status_ = st;
  return exit_text() + " (SIGKILL after " + std::to_string(grace.count()) + " ms)";
}

std::string Child::tail(int lines) const {
  std::ifstream f(output_);
  std::deque<std::string> last;
  std::string line;
  while (std::getline(f, line)) {
    last.push_back(line);
    if (static_cast<int>(last.size()) > lines) last.pop_front();
  }
  std::string s;
  for (const auto& l : last) s += "  " + l + "\n";
  return s;
}

std::string find_program(const std::string& name, const std::string& given, const std::string& build_relative,
                         const std::string& option) {
  namespace fs = std::filesystem;
  if (!given.empty()) {
    if (!executable_file(given))
      throw UsageError(fmt::format("{} {}: not an executable file", option, given));
    return fs::absolute(given).string();
  }
  std::vector<fs::path> tried;
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    // The build tree (build/<preset>/host/cli/lancio -> build/<preset>/<build_relative>), then an installed
    // sibling.
    for (const fs::path& p : {self.parent_path() / build_relative, self.parent_path() / name}) {
      const fs::path n = p.lexically_normal();
      if (executable_file(n)) return n.string();
      tried.push_back(n);
    }
  }
  if (const char* path = std::getenv("PATH")) {
    std::string dirs = path;
    std::size_t start = 0;
    while (start <= dirs.size()) {
      const std::size_t colon = dirs.find(':', start);
      const std::string dir =
          dirs.substr(start, colon == std::string::npos ? std::string::npos : colon - start);
      start = colon == std::string::npos ? dirs.size() + 1 : colon + 1;
      const fs::path p = fs::path(dir.empty() ? "." : dir) / name;
      if (executable_file(p)) return fs::absolute(p).string();
    }
  }
  std::string where;
  for (const auto& p : tried) where += p.string() + ", ";
  throw StackError(fmt::format("cannot find {}: not at {}nor on $PATH; give {} PATH", name, where, option));
}

}  // namespace lancio::experiment::detail
