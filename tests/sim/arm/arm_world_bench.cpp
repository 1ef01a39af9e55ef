// Speed of the ODE arm: one 1 ms step, with a joint PD computing the torques as the boards would.
#include <benchmark/benchmark.h>

#include <array>
#include <cmath>

#include "lancio/sim/arm_world.hpp"

namespace {

namespace robot = lancio::robot;

void BM_ArmWorldStep(benchmark::State& state) {
  lancio::sim::ArmWorld w;
  const robot::PerArmJoint<double> kp{60, 60, 30, 30, 5, 5, 5}, kd{3, 3, 1.5, 1.5, 0.1, 0.1, 0.1};
  const auto setup = lancio::sim::ArmWorld::setup_posture();
  long n = 0;
  for (auto _ : state) {
    if (w.time() > 5.0) {
      state.PauseTiming();
      w.reset();
      state.ResumeTiming();
    }
    const double s = std::sin(0.002 * static_cast<double>(n++));
    for (int k = 0; k < robot::kArmJoints; ++k) {
      const double target = setup[k] + 0.3 * s;
      w.set_torque(k, kp[k] * (target - w.position(k)) - kd[k] * w.velocity(k));
    }
    w.step();
    benchmark::DoNotOptimize(w.palm());
  }
  // Real-time factor: simulated seconds per wall second.
  state.counters["x_realtime"] = benchmark::Counter(
      static_cast<double>(state.iterations()) * lancio::sim::ArmWorld::kStep, benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ArmWorldStep);

void BM_PalmForwardKinematics(benchmark::State& state) {
  robot::PerArmJoint<double> q = lancio::sim::ArmWorld::setup_posture();
  for (auto _ : state) {
    q[0] += 1e-9;
    benchmark::DoNotOptimize(lancio::sim::palm_forward_kinematics(q));
  }
}
BENCHMARK(BM_PalmForwardKinematics);

}  // namespace

BENCHMARK_MAIN();
