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
#include "lancio/launch/launch.hpp"

namespace lancio::experiment::detail {

namespace {

using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Appends a header line to a child's output file, so that the files of several starts read apart.
std::size_t mark(const std::string& path, const std::string& who, const std::vector<std::string>& argv,
                 int start) {
  std::ofstream f(path, std::ios::app);
  std::string line = fmt::format("=== lancio {}: start {}:", who, start);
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
  try {
    sim_bin_ = launch::find_program({.name = "lancio-sim",
                                     .given = o_.sim_path,
                                     .option = "--sim",
                                     .beside_self = {"../../hil/sim/lancio-sim"}});
    rt_bin_ = launch::find_program({.name = "lancio-rt",
                                    .given = o_.rt_path,
                                    .option = "--rt",
                                    .beside_self = {"../../firmware/app/lancio-rt"}});
  } catch (const launch::BadProgram& e) {
    throw UsageError(e.what());
  } catch (const launch::Error& e) {
    throw StackError(e.what());
  }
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

pid_t Stack::sim_pid() const {
  return sim_ ? sim_->pid() : 0;
}
pid_t Stack::rt_pid() const {
  return rt_ ? rt_->pid() : 0;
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
  // Not quiet: lancio-sim prints its on-the-bus line (the readiness below) only then, and its events
  // (hand-open command, release, landing point) are worth having in sim.out. --config: the arm starts at
  // lancio-rt's setup posture.
  launch::SimCommand sim{.program = sim_bin_,
                         .can = o_.can,
                         .profile = o_.profile,
                         .seed = seed,
                         .config = o_.config,
                         .extra = o_.sim_args};
  launch::RtCommand rt{.program = rt_bin_,
                       .can = o_.can,
                       .config = o_.config,
                       .socket = sock,
                       .sim_reset = o_.sim_reset,
                       .extra = o_.rt_args};
  if (o_.log_can) {
    sim.can_log = (fs::path(o_.logs_dir) / ("sim-can" + suffix + ".log")).string();
    rt.can_log = (fs::path(o_.logs_dir) / ("rt-can" + suffix + ".log")).string();
  }
  const auto sim_argv = launch::argv_of(sim);
  const auto rt_argv = launch::argv_of(rt);

  // Niced: lockstep runs flat out, and the CPU is better left to lancio's recorder and requests (one CPU
  // under user-mode Linux).
  constexpr int kNice = 10;
  const auto t0 = Clock::now();
  try {
    const std::size_t sim_from = mark(sim_out, o_.who, sim_argv, starts_);
    sim_ = std::make_unique<launch::Child>(
        launch::ChildOptions{.name = "lancio-sim", .argv = sim_argv, .output_path = sim_out, .nice = kNice});
    // On the bus: lancio-rt's discovery then finds the boards.
    launch::wait_for_output(*sim_, launch::on_bus_line(sim), sim_from, std::chrono::seconds(30),
                            o_.interrupted);
    mark(rt_out, o_.who, rt_argv, starts_);
    rt_ = std::make_unique<launch::Child>(
        launch::ChildOptions{.name = "lancio-rt", .argv = rt_argv, .output_path = rt_out, .nice = kNice});
    // Up once its command server answers and it holds the setup posture (discovery, configuration, the move),
    // or runs the plan --rt-arg gave it.
    launch::wait_until(
        "lancio-rt is ready",
        [&](std::string& note) {
          if (!fs::exists(sock)) {
            note = "no " + sock + " yet";
            return false;
          }
          try {
            return host::probe_up(own_endpoint_, note);
          } catch (const host::StartupFault& e) {
            throw StackError(fmt::format("{}; {}:\n{}", e.what(), rt_out, rt_->tail()));
          }
        },
        {sim_.get(), rt_.get()}, std::chrono::seconds(90), std::chrono::milliseconds(100), o_.interrupted);
  } catch (const launch::Interrupted&) {
    throw Interrupted();
  } catch (const launch::Error& e) {
    throw StackError(e.what());
  }
  say(fmt::format("lancio-sim (pid {}, seed {}) and lancio-rt (pid {}) ready on {} in {:.1f} s", sim_->pid(),
                  seed, rt_->pid(), o_.can, since(t0)));
}

void Stack::check_alive() {
  if (!own_) return;
  for (launch::Child* c : {sim_.get(), rt_.get()}) {
    if (c && !c->alive())
      throw StackError(fmt::format("{} {}; {}:\n{}", c->name(), c->exit_text(), c->output_path(), c->tail()));
  }
}

Stack::Stopped Stack::stop() {
  // lancio-rt first: on SIGTERM it zeroes the velocities and holds, with one more TICK the simulator must
  // answer.
  Stopped how;
  if (rt_) how.rt_status = rt_->stop(), how.rt_text = rt_->exit_text();
  if (sim_) how.sim_status = sim_->stop(), how.sim_text = sim_->exit_text();
  rt_.reset();
  sim_.reset();
  open_ = false;
  if (!socket_dir_.empty()) {
    std::error_code ec;
    fs::remove_all(socket_dir_, ec);
    socket_dir_.clear();
  }
  return how;
}

}  // namespace lancio::experiment::detail
