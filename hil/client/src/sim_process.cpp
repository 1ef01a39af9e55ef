#include "lancio/hil/sim_process.hpp"

#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>

#include "lancio/launch/launch.hpp"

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
  launch::SimCommand c;
  c.can = o.can;
  c.mode = o.mode;
  c.profile = o.profile;
  c.seed = o.seed;
  c.can_log = o.log_file;
  c.quiet = o.quiet;
  c.extra = std::move(o.extra);

  const char* tmp = std::getenv("TMPDIR");
  std::string templ = std::string(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp") + "/lancio-sim-out-XXXXXX";
  const int fd = ::mkstemp(templ.data());
  if (fd < 0)
    throw HilError("cannot create the lancio-sim output file " + templ + ": " + std::strerror(errno));
  ::close(fd);
  output_path_ = templ;
  try {
    const bool named = o.path.find('/') == std::string::npos;
    c.program = launch::find_program({.name = named ? o.path : "lancio-sim",
                                      .given = named ? "" : o.path,
                                      .option = "SimOptions::path ($LANCIO_SIM)"});
    child_ = std::make_unique<launch::Child>(
        launch::ChildOptions{.name = "lancio-sim", .argv = launch::argv_of(c), .output_path = output_path_});
  } catch (const launch::Error& e) {
    ::unlink(output_path_.c_str());
    throw HilError(e.what());
  }
}

SimProcess::~SimProcess() {
  child_.reset();  // stops it
  if (!output_path_.empty() && std::getenv("LANCIO_KEEP_SIM_OUTPUT") == nullptr)
    ::unlink(output_path_.c_str());
}

int SimProcess::stop(std::chrono::milliseconds grace) {
  return child_->stop(grace);
}
bool SimProcess::running() {
  return child_->alive();
}
pid_t SimProcess::pid() const {
  return child_->pid();
}
std::string SimProcess::output() const {
  return child_->output();
}
const std::vector<std::string>& SimProcess::argv() const {
  return child_->argv();
}
std::string SimProcess::command_line() const {
  return child_->command_line();
}

void SimProcess::wait_ready(Master& master, std::chrono::milliseconds timeout) {
  try {
    // Each look waits up to 100 ms for the answer, so the poll between looks is short.
    launch::wait_until(
        "board 1 answers board info (`" + command_line() + "`)",
        [&](std::string&) { return master.board_info(1, std::chrono::milliseconds(100)).has_value(); },
        {child_.get()}, timeout, std::chrono::milliseconds(1));
  } catch (const launch::Error& e) {
    throw HilError(e.what());
  }
  master.drain();
}

}  // namespace lancio::hil
