// lancio-hil-demo: the HIL bus end to end, what `make demo` runs for now.
//
// Starts lancio-sim in lockstep on $LANCIO_CAN (default vcan0), checks that the 8 boards answer with their
// types, drives a scripted 2 s motion of the arm from the setup posture through the CAN protocol (velocity
// moves on shoulder pitch, elbow and wrist pitch, then a stop), prints the palm path every 100 ms and a
// summary. Exit 0 on success. Run it where vcan0 exists:  hil/with-vcan
// build/default/hil/demo/lancio-hil-demo
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <memory>
#include <string>

#include <fmt/core.h>
#include <CLI/CLI.hpp>

#include "lancio/hil/client.hpp"
#include "lancio/hil/sim_process.hpp"

namespace {

using lancio::can::ControlMode;
using lancio::hil::Vec3;

struct Step {
  double until_s;  // this segment ends at
  double v[3];     // deg/s for shoulder pitch (0), elbow (3), wrist pitch (5)
};
constexpr int kMovedJoints[3] = {0, 3, 5};
constexpr Step kScript[] = {
    {0.6, {-15.0, 20.0, -10.0}},  // raise the forearm, bend the elbow, tilt the hand
    {1.2, {10.0, -20.0, 10.0}},   // come back part of the way
    {1.5, {0.0, 0.0, 0.0}},       // stop (explicit zero velocity)
    {2.0, {0.0, 0.0, 0.0}},       // and let the velocity timeout hold it: no commands at all
};

int run(const std::string& iface, const std::string& sim_path, const std::string& profile, unsigned seed) {
  auto bus = lancio::hil::open_socketcan(iface);
  lancio::hil::Master master(*bus);

  lancio::hil::SimOptions options;
  options.can = iface;
  if (!sim_path.empty()) options.path = sim_path;
  options.profile = profile;
  options.seed = seed;
  lancio::hil::SimProcess sim(options);
  fmt::print("lancio-sim: {}\n", sim.command_line());
  sim.wait_ready(master);

  // Boards.
  bool boards_ok = true;
  const auto boards = master.discover();
  for (std::uint8_t b = lancio::can::kFirstBoard; b <= lancio::can::kLastBoard; ++b) {
    const auto& info = master.boards()[b];
    const auto want = lancio::can::expected_board_type(b);
    const bool ok = info && info->type == want;
    boards_ok = boards_ok && ok;
    if (info) {
      fmt::print("board {}: type {} ({}) firmware {}.{}.{}  {}\n", b, static_cast<int>(info->type),
                 info->type == lancio::can::BoardType::bll ? "BLL" : "4DC", info->fw_major, info->fw_minor,
                 info->build, ok ? "ok" : "WRONG TYPE");
    } else {
      fmt::print("board {}: no answer\n", b);
    }
  }
  if (!boards_ok || boards.size() != 8) {
    fmt::print(stderr, "lancio-hil-demo: expected 8 boards with types BLL(1-2)/4DC(3-8)\n");
    return 1;
  }

  // Motion.
  const auto wall0 = std::chrono::steady_clock::now();
  const lancio::hil::TickState first = master.tick();  // a copy: master.state() changes every tick
  const Vec3 start = first.palm;
  double q0[3];
  for (int i = 0; i < 3; ++i) q0[i] = first.position(kMovedJoints[i]);
  for (int j : kMovedJoints) master.set_mode(j, ControlMode::velocity);

  fmt::print("\npalm path (tracker PALM frames, world frame, Y up)\n{:>6} {:>8} {:>8} {:>8}\n", "t [s]",
             "x [m]", "y [m]", "z [m]");
  fmt::print("{:6.2f} {:8.4f} {:8.4f} {:8.4f}\n", 0.0, start.x, start.y, start.z);
  double path = 0, farthest = 0;
  Vec3 prev = start;
  int ticks = 0, frames = 0, undecodable = 0, palm_missing = 0;
  double t = 0;
  for (const Step& step : kScript) {
    const bool silent = &step == &kScript[3];
    while (t < step.until_s - 1e-9) {
      if (!silent)
        for (int i = 0; i < 3; ++i) master.velocity_move(kMovedJoints[i], step.v[i], 200.0);
      const auto& st = master.tick();
      ++ticks;
      frames += st.frames;
      undecodable += st.undecodable;
      if (st.palm_frames != 1) ++palm_missing;
      t = st.time_s - first.time_s;
      path += lancio::hil::distance(prev, st.palm);
      farthest = std::max(farthest, lancio::hil::distance(start, st.palm));
      prev = st.palm;
      if (ticks % 10 == 0)
        fmt::print("{:6.2f} {:8.4f} {:8.4f} {:8.4f}\n", t, st.palm.x, st.palm.y, st.palm.z);
    }
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  const auto& end = master.state();

  // The joints stopped: the last 0.3 s of silence must not move them.
  double creep = 0;
  {
    double q[3];
    for (int i = 0; i < 3; ++i) q[i] = end.position(kMovedJoints[i]);
    master.run(10);
    for (int i = 0; i < 3; ++i)
      creep = std::max(creep, std::abs(master.state().position(kMovedJoints[i]) - q[i]));
  }

  const int status = sim.stop();
  fmt::print("\nsummary\n");
  fmt::print("  ticks {} ({:.2f} s simulated) in {:.3f} s wall: {:.1f}x real time\n", ticks, t, wall,
             t / wall);
  fmt::print("  frames received {} ({:.1f} per tick), undecodable {}, ticks without PALM {}\n", frames,
             static_cast<double>(frames) / ticks, undecodable, palm_missing);
  fmt::print("  palm start ({:.4f}, {:.4f}, {:.4f}) end ({:.4f}, {:.4f}, {:.4f}) m\n", start.x, start.y,
             start.z, end.palm.x, end.palm.y, end.palm.z);
  fmt::print("  palm path length {:.4f} m, farthest from start {:.4f} m, end-start {:.4f} m\n", path,
             farthest, lancio::hil::distance(start, end.palm));
  for (int i = 0; i < 3; ++i)
    fmt::print("  joint {}: {:8.3f} -> {:8.3f} deg\n", kMovedJoints[i], q0[i], end.position(kMovedJoints[i]));
  fmt::print("  joints moved at most {:.4f} deg in 0.1 s after the stop\n", creep);
  fmt::print("  lancio-sim exit status {}\n", status);
  const std::string sim_out = sim.output();
  if (!sim_out.empty()) fmt::print("\nlancio-sim says:\n{}", sim_out);

  const bool ok = undecodable == 0 && palm_missing == 0 && farthest > 0.02 && creep < 0.05 && status == 0;
  fmt::print("\n{}\n", ok ? "demo OK" : "demo FAILED");
  return ok ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"lancio-hil-demo: lancio-sim in lockstep on a CAN bus, a scripted arm motion, the palm path"};
  std::string iface = lancio::hil::default_can_interface();
  std::string sim_path;
  std::string profile = "ideal";
  unsigned seed = 1;
  app.add_option("--can", iface, "CAN interface (default $LANCIO_CAN or vcan0)");
  app.add_option("--sim", sim_path, "lancio-sim binary (default $LANCIO_SIM or the one built with this)");
  app.add_option("--profile", profile, "simulator profile")->check(CLI::IsMember({"ideal", "icub"}));
  app.add_option("--seed", seed, "simulator seed");
  CLI11_PARSE(app, argc, argv);
  try {
    return run(iface, sim_path, profile, seed);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lancio-hil-demo: %s\n", e.what());
    return 1;
  }
}
