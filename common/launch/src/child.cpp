// A child process: fork/exec with its output in a file, its own process group and a parent-death signal; stop
// and reap.
#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <deque>
#include <fstream>
#include <sstream>
#include <thread>

#include "lancio/launch/launch.hpp"

namespace lancio::launch {

namespace {

// Writes a message from the child between fork and exec (async-signal-safe: write only).
void child_say(int fd, const char* a, const char* b, const char* c) {
  for (const char* s : {a, b, c, "\n"}) {
    std::size_t n = 0;
    while (s[n]) ++n;
    ssize_t r = ::write(fd, s, n);
    (void)r;
  }
}

std::string errno_text(int e) {
  return std::strerror(e);
}

// The parent's environment with `set` set and `unset` removed, as "NAME=value" strings (made before fork: the
// child may not allocate).
std::vector<std::string> environment_of(const std::vector<std::pair<std::string, std::string>>& set,
                                        const std::vector<std::string>& unset) {
  const auto name_of = [](const std::string& entry) { return entry.substr(0, entry.find('=')); };
  std::vector<std::string> env;
  for (char** e = environ; e && *e; ++e) {
    const std::string entry = *e;
    const std::string name = name_of(entry);
    const bool dropped =
        std::find(unset.begin(), unset.end(), name) != unset.end() ||
        std::any_of(set.begin(), set.end(), [&](const auto& kv) { return kv.first == name; });
    if (!dropped) env.push_back(entry);
  }
  for (const auto& [name, value] : set) env.push_back(name + "=" + value);
  return env;
}

}  // namespace

Child::Child(ChildOptions options) : o_(std::move(options)) {
  if (o_.argv.empty()) throw Error(o_.name + ": no command line");
  // Everything the child needs is prepared before fork: after it, in a process with threads, only
  // async-signal-safe calls are allowed until exec.
  std::vector<char*> args;
  for (auto& a : o_.argv) args.push_back(a.data());
  args.push_back(nullptr);
  std::vector<std::string> env_strings = environment_of(o_.set_env, o_.unset_env);
  std::vector<char*> envp;
  for (auto& e : env_strings) envp.push_back(e.data());
  envp.push_back(nullptr);
  const std::string message_prefix = o_.name + ": cannot execute ";
  const int out = ::open(o_.output_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (out < 0) throw Error(o_.name + ": cannot open " + o_.output_path + ": " + errno_text(errno));
  int std_out = out;
  if (!o_.stdout_path.empty()) {
    std_out = ::open(o_.stdout_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (std_out < 0) {
      const int e = errno;
      ::close(out);
      throw Error(o_.name + ": cannot open " + o_.stdout_path + ": " + errno_text(e));
    }
  }
  const auto close_outputs = [&] {
    ::close(out);
    if (std_out != out) ::close(std_out);
  };
  const int null_in = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
  int exec_pipe[2];  // the child writes its exec errno here; closed by a successful exec (O_CLOEXEC)
  if (null_in < 0 || ::pipe2(exec_pipe, O_CLOEXEC) != 0) {
    const int e = errno;
    close_outputs();
    if (null_in >= 0) ::close(null_in);
    throw Error(o_.name + ": cannot prepare the process: " + errno_text(e));
  }
  const pid_t parent = ::getpid();
  const int nice = o_.nice;
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int e = errno;
    close_outputs();
    ::close(null_in), ::close(exec_pipe[0]), ::close(exec_pipe[1]);
    throw Error(o_.name + ": fork failed: " + errno_text(e));
  }
  if (pid == 0) {
    (void)::setpgid(0, 0);
    (void)::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) ::_exit(127);  // the parent already died before the prctl
    // Relative to the parent's niceness (setpriority would set it absolutely: a parent run under `nice -n 15`
    // would have its children raised to 10, as root).
    if (nice != 0) (void)::nice(nice);
    sigset_t none;
    sigemptyset(&none);
    (void)::sigprocmask(SIG_SETMASK, &none, nullptr);
    struct sigaction dfl {};
    dfl.sa_handler = SIG_DFL;
    for (int sig : {SIGINT, SIGTERM, SIGPIPE, SIGCHLD}) (void)::sigaction(sig, &dfl, nullptr);
    ::dup2(null_in, 0);
    ::dup2(std_out, 1);
    ::dup2(out, 2);
    ::execve(args[0], args.data(), envp.data());
    const int e = errno;
    ssize_t w = ::write(exec_pipe[1], &e, sizeof e);
    (void)w;
    child_say(2, message_prefix.c_str(), args[0], "");
    ::_exit(127);
  }
  close_outputs();
  ::close(null_in);
  ::close(exec_pipe[1]);
  // As the child does: no race with a signal sent to the group at once.
  (void)::setpgid(pid, pid);
  int child_errno = 0;
  ssize_t n;
  do {
    n = ::read(exec_pipe[0], &child_errno, sizeof child_errno);
  } while (n < 0 && errno == EINTR);
  ::close(exec_pipe[0]);
  pid_ = pid;
  if (n == static_cast<ssize_t>(sizeof child_errno)) {
    int st = 0;
    while (::waitpid(pid, &st, 0) < 0 && errno == EINTR) {
    }
    reaped_ = true;
    status_ = st;
    throw Error(message_prefix + o_.argv[0] + ": " + errno_text(child_errno));
  }
}

Child::~Child() {
  stop();
}

std::string Child::command_line() const {
  std::string s;
  for (const auto& a : o_.argv) s += (s.empty() ? "" : " ") + a;
  return s;
}

void Child::reaped(int status) {
  reaped_ = true;
  status_ = status;
  // Whatever it left behind in its group (a wrapper's helpers) goes with it.
  if (o_.whole_group) (void)::kill(-pid_, SIGKILL);
}

bool Child::alive() {
  if (reaped_) return false;
  if (pid_ <= 0) return false;
  int st = 0;
  const pid_t r = ::waitpid(pid_, &st, WNOHANG);
  if (r == pid_) {
    reaped(st);
    return false;
  }
  return r == 0;
}

void Child::signal_stop() {
  if (alive()) (void)::kill(signal_target(), o_.stop_signal);
}

int Child::exit_status() const {
  if (!reaped_) return -1;
  if (WIFEXITED(status_)) return WEXITSTATUS(status_);
  if (WIFSIGNALED(status_)) return 128 + WTERMSIG(status_);
  return -1;
}

std::string Child::exit_text() const {
  if (!reaped_) return "running";
  std::string s;
  if (WIFEXITED(status_))
    s = "exited with status " + std::to_string(WEXITSTATUS(status_));
  else if (WIFSIGNALED(status_))
    s = "killed by signal " + std::to_string(WTERMSIG(status_)) + " (" + ::strsignal(WTERMSIG(status_)) + ")";
  else
    s = "ended";
  return killed_ ? s + " (SIGKILL after it ignored the stop signal)" : s;
}

int Child::stop(std::chrono::milliseconds grace) {
  if (!alive()) return exit_status();
  signal_stop();
  const auto deadline = std::chrono::steady_clock::now() + grace;
  while (std::chrono::steady_clock::now() < deadline) {
    if (!alive()) return exit_status();
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ::kill(signal_target(), SIGKILL);
  killed_ = true;
  int st = 0;
  while (::waitpid(pid_, &st, 0) < 0 && errno == EINTR) {
  }
  reaped(st);
  return exit_status();
}

std::string Child::output(std::size_t from) const {
  std::ifstream f(o_.output_path, std::ios::binary);
  if (from > 0) f.seekg(static_cast<std::streamoff>(from));
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::size_t Child::output_size() const {
  struct stat st {};
  return ::stat(o_.output_path.c_str(), &st) == 0 ? static_cast<std::size_t>(st.st_size) : 0;
}

std::string Child::tail(int lines) const {
  std::ifstream f(o_.output_path);
  std::deque<std::string> last;
  std::string line;
  while (std::getline(f, line)) {
    // A progress bar redrawn in place (a terminal's "\r\033[K", e.g. a user-mode Linux guest's console): only
    // what it showed last. Lines left empty say nothing in an error message.
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (const auto cr = line.find_last_of('\r'); cr != std::string::npos) line.erase(0, cr + 1);
    if (line.rfind("\033[K", 0) == 0) line.erase(0, 3);
    if (line.empty()) continue;
    last.push_back(line);
    if (static_cast<int>(last.size()) > lines) last.pop_front();
  }
  std::string s;
  for (const auto& l : last) s += "  " + l + "\n";
  return s;
}

}  // namespace lancio::launch
