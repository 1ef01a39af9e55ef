// Finding lancio-sim and lancio-rt, their command lines, and waiting until they are ready.
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <thread>

#include "lancio/launch/launch.hpp"

namespace lancio::launch {

namespace {

namespace fs = std::filesystem;

bool executable_file(const fs::path& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode) && ::access(p.c_str(), X_OK) == 0;
}

std::string seconds_text(std::chrono::milliseconds t) {
  char b[32];
  std::snprintf(b, sizeof b, t.count() % 1000 == 0 ? "%.0f s" : "%.1f s",
                static_cast<double>(t.count()) / 1000.0);
  return b;
}

// name in a directory of $PATH (an empty entry is the current directory), absolute.
std::optional<std::string> on_path(const std::string& name) {
  const char* path = std::getenv("PATH");
  if (!path) return std::nullopt;
  const std::string dirs = path;
  std::size_t start = 0;
  while (start <= dirs.size()) {
    const std::size_t colon = dirs.find(':', start);
    const std::string dir =
        dirs.substr(start, colon == std::string::npos ? std::string::npos : colon - start);
    start = colon == std::string::npos ? dirs.size() + 1 : colon + 1;
    const fs::path p = fs::path(dir.empty() ? "." : dir) / name;
    if (executable_file(p)) return fs::absolute(p).string();
  }
  return std::nullopt;
}

}  // namespace

std::string command_path(const std::string& command) {
  if (command.find('/') != std::string::npos) {
    if (!executable_file(command)) throw Error(command + ": not an executable file");
    return command;
  }
  if (const auto p = on_path(command)) return *p;
  throw Error(command + ": not found on $PATH");
}

std::string find_program(const ProgramSearch& s) {
  if (!s.given.empty()) {
    if (!executable_file(s.given)) throw BadProgram(s.option + " " + s.given + ": not an executable file");
    return fs::absolute(s.given).string();
  }
  std::vector<fs::path> tried;
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    std::vector<fs::path> near;
    for (const auto& r : s.beside_self) near.push_back(self.parent_path() / r);
    near.push_back(self.parent_path() / s.name);  // an installed sibling
    for (const fs::path& p : near) {
      const fs::path n = p.lexically_normal();
      if (executable_file(n)) return n.string();
      tried.push_back(n);
    }
  }
  if (const auto p = on_path(s.name)) return *p;
  std::string where;
  for (const auto& p : tried) where += p.string() + ", ";
  throw Error("cannot find " + s.name + ": not at " + where + "nor on $PATH; give " + s.option + " PATH");
}

std::vector<std::string> argv_of(const SimCommand& c) {
  std::vector<std::string> a = {
      c.program, "--can", c.can, "--mode", c.mode, "--profile", c.profile, "--seed", std::to_string(c.seed)};
  if (!c.config.empty()) a.insert(a.end(), {"--config", c.config});
  if (!c.can_log.empty()) a.insert(a.end(), {"--log", c.can_log});
  if (c.quiet) a.push_back("--quiet");
  a.insert(a.end(), c.extra.begin(), c.extra.end());
  return a;
}

std::string on_bus_line(const SimCommand& c) {
  return c.mode + " on " + c.can;
}

std::vector<std::string> argv_of(const RtCommand& c) {
  std::vector<std::string> a = {c.program};
  if (!c.config.empty()) a.insert(a.end(), {"--config", c.config});
  a.insert(a.end(), {"--can", c.can, "--mode", c.mode});
  if (c.no_realtime) a.push_back("--no-realtime");
  if (!c.socket.empty()) a.insert(a.end(), {"--socket", c.socket});
  if (!c.can_log.empty()) a.insert(a.end(), {"--log-can", c.can_log});
  if (c.sim_reset) a.push_back("--sim-reset");
  a.insert(a.end(), c.extra.begin(), c.extra.end());
  return a;
}

void wait_until(const std::string& what, const Probe& ready, std::initializer_list<Child*> watch,
                std::chrono::milliseconds timeout, std::chrono::milliseconds poll,
                const InterruptCheck& interrupted) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  std::string note;
  for (;;) {
    if (ready(note)) return;
    for (Child* c : watch) {
      if (c && !c->alive())
        throw Error(c->name() + " " + c->exit_text() + " while waiting until " + what + "; " +
                    c->output_path() + ":\n" + c->tail());
    }
    if (interrupted && interrupted()) throw Interrupted();
    if (std::chrono::steady_clock::now() > deadline) {
      std::string m = "gave up waiting until " + what + " after " + seconds_text(timeout) +
                      (note.empty() ? "" : " (last: " + note + ")");
      for (Child* c : watch)
        if (c) m += "; " + c->output_path() + ":\n" + c->tail();
      throw Error(m);
    }
    std::this_thread::sleep_for(poll);
  }
}

void wait_for_output(Child& child, const std::string& text, std::size_t from,
                     std::chrono::milliseconds timeout, const InterruptCheck& interrupted) {
  wait_until(
      child.name() + " prints '" + text + "'",
      [&](std::string&) { return child.output(from).find(text) != std::string::npos; }, {&child}, timeout,
      std::chrono::milliseconds(20), interrupted);
}

}  // namespace lancio::launch
