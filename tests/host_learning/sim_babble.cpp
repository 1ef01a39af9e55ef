// lancio-sim-babble (test utility): a synthetic babbling dataset made by simulating the arm directly
// (ArmWorld
// + the boards' emulation in velocity mode, no bus), before `lancio babble` exists. Per trial: the arm is
// reset to the setup posture and held 1 s in position mode, then every arm joint is switched to velocity mode
// and driven by the derivative of its own sum of n sinusoids (a position reference, n = 1 for the first fifth
// of the trials ... 5 for the last), one VELOCITY_MOVE per 10 ms tick (acceleration 5000 deg/s^2, lancio-rt's
// default). A trial that leaves the safety zone (Y outside [0.47, 0.80] m) or comes within 3 deg of a joint
// limit is interrupted and stored as discarded. Palm: the ideal profile's truth (no noise). Usage:
// lancio-sim-babble --out FILE [--trials 100] [--steps 500]
// [--seed 1] [--amplitude 20] [--resume]
#include <CLI/CLI.hpp>
#include <cmath>
#include <iostream>
#include <numbers>
#include <random>

#include "lancio/common/protocol.hpp"
#include "lancio/host/dataset.hpp"
#include "lancio/sim/arm_world.hpp"
#include "lancio/sim/boards.hpp"
#include "lancio/sim/world_plant.hpp"

namespace {
using namespace lancio;
constexpr double kDeg = std::numbers::pi / 180.0;

using sim::WorldPlant;

can::Axis axis_of(int joint) {
  return {can::board_of_joint(joint), can::axis_of_joint(joint)};
}

double unif(std::mt19937_64& rng, double lo, double hi) {
  return lo + (hi - lo) * static_cast<double>(rng() >> 11) * 0x1.0p-53;
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"lancio-sim-babble: synthetic babbling dataset from the simulated arm"};
  std::string out;
  int trials = 100, steps = 500;
  std::uint64_t seed = 1;
  double amplitude = 25;
  bool resume = false;
  app.add_option("--out", out)->required();
  app.add_option("--trials", trials);
  app.add_option("--steps", steps);
  app.add_option("--seed", seed);
  app.add_option("--amplitude", amplitude, "bound of each joint's position excursion, deg");
  app.add_flag("--resume", resume);
  CLI11_PARSE(app, argc, argv);

  sim::BoardsConfig bc = sim::BoardsConfig::defaults();
  for (int j = 0; j < 16; ++j) {
    bc.lower_rad[j] = sim::ArmWorld::lower_limit(j);
    bc.upper_rad[j] = sim::ArmWorld::upper_limit(j);
  }
  dataset::DatasetInfo info;
  info.description =
      "{\"source\":\"lancio-sim-babble\",\"profile\":\"ideal\",\"seed\":" + std::to_string(seed) +
      ",\"amplitude_deg\":" + std::to_string(amplitude) + ",\"steps\":" + std::to_string(steps) + "}";
  std::unique_ptr<dataset::DatasetWriter> w;
  std::size_t first = 0;
  try {
    if (resume) {
      dataset::ReadReport rep;
      w = std::make_unique<dataset::DatasetWriter>(dataset::DatasetWriter::resume(out, &rep));
      if (!rep.warning.empty()) std::cerr << "warning: " << rep.warning << '\n';
      first = w->trials_in_file();
    } else {
      w = std::make_unique<dataset::DatasetWriter>(dataset::DatasetWriter::create(out, info, true));
    }
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << '\n';
    return 1;
  }
  std::size_t kept = 0;
  for (int i = static_cast<int>(first); i < trials; ++i) {
    sim::ArmWorld world;
    WorldPlant plant(world);
    sim::Boards boards(bc);
    world.reset();
    boards.reset(plant, 0.0);
    std::vector<can::Frame> frames;
    int ms = 0;
    auto step_ms = [&](int n) {
      for (int k = 0; k < n; ++k) {
        boards.step(plant, ms * 1e-3, 1e-3);
        world.step();
        ++ms;
      }
    };
    step_ms(1000);  // settle in the setup posture
    for (int j = 0; j < robot::kArmJoints; ++j)
      boards.handle(can::encode(can::SetControlMode{axis_of(j), can::ControlMode::velocity}), plant,
                    ms * 1e-3, frames);

    dataset::Trial t;
    t.meta.index = static_cast<std::uint32_t>(i);
    t.meta.seed = seed * 1000003ULL + static_cast<std::uint64_t>(i);
    t.meta.sinusoids = static_cast<std::uint8_t>(1 + (5 * i) / std::max(trials, 1));
    std::mt19937_64 rng(t.meta.seed);
    // Position references q_ref(t) = setup + sum_i A_i (sin(2 pi f_i t + phi_i) - sin phi_i), the sum's
    // amplitude bounded per joint (its room to the nearer limit, at most `amplitude` deg); the command is its
    // derivative (deg/s), faded in over the first 0.2 s so each trial starts from rest.
    struct Sine {
      double f, phase, a;
    };
    std::vector<Sine> sines[7];
    const auto setup = sim::ArmWorld::setup_posture();
    for (int j = 0; j < robot::kArmJoints; ++j) {
      const double room =
          std::min(sim::ArmWorld::upper_limit(j) - setup[j], setup[j] - sim::ArmWorld::lower_limit(j)) / kDeg;
      const double bound = std::min(amplitude, 0.45 * room);
      double sum = 0;
      for (int s = 0; s < t.meta.sinusoids; ++s) {
        sines[j].push_back({unif(rng, 0.1, 1.0), unif(rng, 0, 2 * std::numbers::pi), unif(rng, 0.3, 1.0)});
        sum += sines[j].back().a;
      }
      const double amp = bound * unif(rng, 0.5, 1.0) / sum;
      for (auto& s : sines[j]) s.a *= amp;
    }
    const auto acc = can::acceleration_move_raw(5000 * can::kTicksPerDegree);
    for (int k = 0; k < steps; ++k) {
      dataset::Step s;
      const double tk = k * 0.01;
      for (int j = 0; j < robot::kArmJoints; ++j) {
        double v = 0;
        for (const auto& sn : sines[j])
          v += sn.a * 2 * std::numbers::pi * sn.f * std::cos(2 * std::numbers::pi * sn.f * tk + sn.phase);
        const double fade = tk < 0.2 ? 0.5 - 0.5 * std::cos(std::numbers::pi * tk / 0.2) : 1.0;
        s.command[j] = fade * v;
        s.joints[j] = world.position(j) / kDeg;
      }
      const Eigen::Vector3d p = world.palm();
      s.palm = {p.x(), p.y(), p.z()};
      t.steps.push_back(s);
      if (p.y() < robot::kZone.y_min || p.y() > robot::kZone.y_max) {
        t.meta.kept = false;
        t.meta.reason = "left the safety zone";
        break;
      }
      bool near_limit = false;
      for (int j = 0; j < robot::kArmJoints; ++j)
        near_limit |= world.position(j) < sim::ArmWorld::lower_limit(j) + 3 * kDeg ||
                      world.position(j) > sim::ArmWorld::upper_limit(j) - 3 * kDeg;
      if (near_limit) {
        t.meta.kept = false;
        t.meta.reason = "near a joint limit";
        break;
      }
      for (int j = 0; j < robot::kArmJoints; ++j)
        boards.handle(can::encode(can::VelocityMove{
                          axis_of(j), can::velocity_move_raw(s.command[j] * can::kTicksPerDegree), acc}),
                      plant, ms * 1e-3, frames);
      frames.clear();
      step_ms(10);
    }
    w->append(t);
    kept += t.meta.kept ? 1 : 0;
    std::cerr << "trial " << i << ": " << (t.meta.kept ? "kept" : "discarded (" + t.meta.reason + ")") << ", "
              << t.steps.size() << " steps\n";
  }
  std::cerr << "wrote " << out << ": " << kept << " kept of " << (trials - static_cast<int>(first))
            << " new trials\n";
  return 0;
}
