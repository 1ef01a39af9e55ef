// The stack an experiment runs on: a lancio-rt that answers at the endpoint, or lancio-sim + lancio-rt
// started here.
#include <stdlib.h>
#include <unistd.h>

#include <fmt/format.h>
#include <filesystem>
#include <fstream>
#include <ostream>
#include <sstream>
#include <thread>

#include "internal.hpp"

namespace lancio::experiment::detail {

namespace {

using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

std::string file_text(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// Appends a header line to a child's output file, so that the files of several starts read apart.
std::size_t mark(const std::string& path, const std::vector<std::string>& argv, int start) {
  std::ofstream f(path, std::ios::app);
  std::string line = fmt::format("=== lancio experiment: start {}:", start);
  for (const auto& a : argv) line += " " + a;
  f << line << "\n";
  f.flush();
  return static_cast<std::size_t>(fs::file_size(path));
}

}  // namespace

Stack::Stack(StackOptions o) : o_(std::move(o)) {}

Stack::~Stack() {
  stop();
}

void Stack::say(const std::string& line) const {
  if (o_.progress) *o_.progress << o_.who << ": " << line << '\n' << std::flush;
}

std::string Stack::describe() const {
  if (!own_)
    return o_.endpoint.tcp.empty() ? "lancio-rt at " + o_.endpoint.unix_path
                                   : "lancio-rt at tcp " + o_.endpoint.tcp;
  return fmt::format(
      "lancio-sim (profile {}) and lancio-rt in lockstep on {}, started by lancio experiment "
      "(logs in {})",
      o_.profile, o_.can, o_.logs_dir);
}

void Stack::prepare() {
  if (prepared_) return;
  // A controller that answers is used as it is (a robot, or a stack someone started).
  if (o_.use_running) {
    try {
      host::Connection c(o_.endpoint);
      const auto a = c.request(command::Type::status);
      own_ = false;
      prepared_ = true;
      say(fmt::format("using {} (state {})", describe(), command::text_of(a.status.state_name)));
      return;
    } catch (const host::ConnectError& e) {
      if (!o_.endpoint.tcp.empty())  // a remote controller was asked for explicitly: do not start one instead
        throw StackError(e.what());
      say(fmt::format("no lancio-rt at {} ({}): the experiment starts lancio-sim and lancio-rt on {}",
                      o_.endpoint.unix_path, e.what(), o_.can));
    } catch (const host::ProtocolError& e) {
      throw StackError(e.what());
    }
  }
  own_ = true;
  sim_bin_ = find_program("lancio-sim", o_.sim_path, "../../hil/sim/lancio-sim", "--sim");
  rt_bin_ = find_program("lancio-rt", o_.rt_path, "../../firmware/app/lancio-rt", "--rt");
  probe_can();
  prepared_ = true;
}

void Stack::probe_can() const {
  if (const std::string why = CanRecorder::probe(o_.can); !why.empty())
    throw StackError(
        why.find("with-vcan") != std::string::npos
            ? why
            : fmt::format("{} (run under hil/with-vcan, which provides vcan0, or give --can IF)", why));
}

void Stack::open(std::uint64_t seed) {
  if (open_) return;
  prepare();
  if (own_) start_own(seed);
  open_ = true;
}

void Stack::restart(std::uint64_t seed) {
  if (!own_ || !open_) return;
  stop();
  start_own(seed);
  open_ = true;
}

void Stack::start_own(std::uint64_t seed) {
  probe_can();
  fs::create_directories(o_.logs_dir);
  ++starts_;
  // The first free name: an earlier invocation's logs (a resumed experiment, a throw after a reach) are kept.
  std::string suffix;
  for (int n = 1;; ++n) {
    suffix = n == 1 ? "" : fmt::format("-{}", n);
    if (!fs::exists(fs::path(o_.logs_dir) / ("sim-can" + suffix + ".log"))) break;
  }

  // The command socket: OUT/logs/rt.sock, unless that path is too long for a UNIX socket (108 bytes with the
  // NUL).
  std::string sock = (fs::path(o_.logs_dir) / "rt.sock").string();
  if (sock.size() > 100) {
    if (socket_dir_.empty()) {
      std::string tmpl = (fs::temp_directory_path() / "lancio-experiment.XXXXXX").string();
      if (!::mkdtemp(tmpl.data())) throw StackError("cannot make a directory for lancio-rt's socket in /tmp");
      socket_dir_ = tmpl;
    }
    sock = socket_dir_ + "/rt.sock";
  }
  std::error_code ec;
  fs::remove(sock, ec);  // a stale socket of an earlier start
  own_endpoint_ = o_.endpoint;
  own_endpoint_.tcp.clear();
  own_endpoint_.key.reset();
  own_endpoint_.unix_path = sock;

  const std::string sim_out = (fs::path(o_.logs_dir) / "sim.out").string();
  const std::string rt_out = (fs::path(o_.logs_dir) / "rt.out").string();
  // No --quiet: lancio-sim prints "lockstep on IF" (the sign it is on the bus) only without it, and its
  // events (hand-open command, release, landing point) are worth having in sim.out.
  std::vector<std::string> sim_argv = {sim_bin_,   "--can",    o_.can,
                                       "--mode",   "lockstep", "--profile",
                                       o_.profile, "--seed",   std::to_string(seed)};
  if (o_.log_can)
    sim_argv.insert(sim_argv.end(),
                    {"--log", (fs::path(o_.logs_dir) / ("sim-can" + suffix + ".log")).string()});
  // The arm starts at lancio-rt's setup posture.
  if (!o_.config.empty()) sim_argv.insert(sim_argv.end(), {"--config", o_.config});
  std::vector<std::string> rt_argv = {rt_bin_};
  if (!o_.config.empty()) rt_argv.insert(rt_argv.end(), {"--config", o_.config});
  rt_argv.insert(rt_argv.end(), {"--can", o_.can, "--mode", "lockstep", "--no-realtime", "--socket", sock});
  if (o_.sim_reset) rt_argv.push_back("--sim-reset");
  if (o_.log_can)
    rt_argv.insert(rt_argv.end(),
                   {"--log-can", (fs::path(o_.logs_dir) / ("rt-can" + suffix + ".log")).string()});

  const auto t0 = Clock::now();
  const std::size_t sim_from = mark(sim_out, sim_argv, starts_);
  sim_ = std::make_unique<Child>("lancio-sim", sim_argv, sim_out);
  // lancio-sim's first line comes once its interface is open: lancio-rt's discovery then finds the boards.
  const std::string on_bus = "lockstep on " + o_.can;
  for (;;) {
    const std::string text = file_text(sim_out);
    if (text.size() > sim_from && text.find(on_bus, sim_from) != std::string::npos) break;
    if (!sim_->alive())
      throw StackError(fmt::format("lancio-sim {} before it was on the bus; {}:\n{}", sim_->exit_text(),
                                   sim_out, sim_->tail()));
    if (since(t0) > 30)
      throw StackError(fmt::format("lancio-sim: no '{}' in {} within 30 s", on_bus, sim_out));
    if (o_.interrupted && o_.interrupted()) throw Interrupted();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  mark(rt_out, rt_argv, starts_);
  rt_ = std::make_unique<Child>("lancio-rt", rt_argv, rt_out);
  // Ready once its command server answers and it holds the setup posture (discovery, configuration, the
  // move).
  std::string last;
  for (;;) {
    check_alive();
    if (o_.interrupted && o_.interrupted()) throw Interrupted();
    if (since(t0) > 90)
      throw StackError(fmt::format("lancio-rt not ready within 90 s (last: {}); {}:\n{}",
                                   last.empty() ? "no answer" : last, rt_out, rt_->tail()));
    if (fs::exists(sock)) {
      try {
        host::Connection c(own_endpoint_);
        const auto s = c.request(command::Type::status).status;
        const std::string_view state = command::text_of(s.state_name);
        last = "state " + std::string(state);
        if (state == "ready" || state == "holding") break;
        if (state == "fault")
          throw StackError(fmt::format("lancio-rt faulted while starting: {}: {}; {}:\n{}",
                                       command::text_of(s.fault_name), command::text_of(s.fault_reason),
                                       rt_out, rt_->tail()));
      } catch (const host::ConnectError& e) {
        last = e.what();
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  say(fmt::format("lancio-sim (pid {}, seed {}) and lancio-rt (pid {}) ready on {} in {:.1f} s", sim_->pid(),
                  seed, rt_->pid(), o_.can, since(t0)));
}

void Stack::check_alive() {
  if (!own_) return;
  for (Child* c : {sim_.get(), rt_.get()}) {
    if (c && !c->alive())
      throw StackError(fmt::format("{} {}; {}:\n{}", c->name(), c->exit_text(), c->output_path(), c->tail()));
  }
}

void Stack::stop() {
  // lancio-rt first: on SIGTERM it zeroes the velocities and holds, with one more TICK the simulator must
  // answer.
  if (rt_) rt_->terminate();
  if (sim_) sim_->terminate();
  rt_.reset();
  sim_.reset();
  open_ = false;
  if (!socket_dir_.empty()) {
    std::error_code ec;
    fs::remove_all(socket_dir_, ec);
    socket_dir_.clear();
  }
}

}  // namespace lancio::experiment::detail
