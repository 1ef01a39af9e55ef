// hil_bench: lockstep speed factor (simulated s per wall s) and TICK round trip (TICK sent -> TICK_DONE
// received) of lancio-sim driving the 7-joint arm over CAN. Figures for docs/performance.md.
//   hil/with-vcan build/default/tests/hil/hil_bench [ticks]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <vector>

#include "lancio/hil/client.hpp"
#include "lancio/hil/sim_process.hpp"

namespace {

using Clock = std::chrono::steady_clock;

struct Figures {
  double wall_s = 0, sim_s = 0;
  std::vector<double> rtt_us;
  double frames_per_tick = 0;
};

// commands: 0 = TICK only; 7 = a VELOCITY_MOVE to each arm joint before every TICK (what lancio-rt streams).
Figures measure(lancio::hil::Master& m, int ticks, int commands) {
  Figures f;
  long frames = 0;
  const double sim0 = m.time_s();
  const auto t0 = Clock::now();
  for (int i = 0; i < ticks; ++i) {
    const double sign = (i / 100) % 2 == 0 ? 1.0 : -1.0;  // back and forth, 1 s each way
    for (int j = 0; j < commands; ++j) m.velocity_move(j, sign * (j < 4 ? 10.0 : 5.0), 500.0);
    const auto a = Clock::now();
    frames += m.tick().frames;
    f.rtt_us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - a).count());
  }
  f.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  f.sim_s = m.time_s() - sim0;
  f.frames_per_tick = static_cast<double>(frames) / ticks;
  return f;
}

void report(const char* what, Figures f) {
  std::sort(f.rtt_us.begin(), f.rtt_us.end());
  const double n = static_cast<double>(f.rtt_us.size());
  auto pct = [&](double p) { return f.rtt_us[static_cast<std::size_t>(p * (n - 1))]; };
  double sum = 0;
  for (double x : f.rtt_us) sum += x;
  std::printf("%-34s %6zu ticks  %7.2f s sim  %7.3f s wall  speed %6.2fx  frames/tick %5.1f\n", what,
              f.rtt_us.size(), f.sim_s, f.wall_s, f.sim_s / f.wall_s, f.frames_per_tick);
  std::printf(
      "%-34s send (commands + TICK) -> TICK_DONE us: mean %.0f  median %.0f  p90 %.0f  p99 %.0f  max %.0f\n",
      "", sum / n, pct(0.5), pct(0.9), pct(0.99), f.rtt_us.back());
}

}  // namespace

int main(int argc, char** argv) {
  const int ticks = argc > 1 ? std::atoi(argv[1]) : 2000;
  try {
    const std::string iface = lancio::hil::default_can_interface();
    auto bus = lancio::hil::open_socketcan(iface);
    lancio::hil::Master m(*bus);
    lancio::hil::SimOptions o;
    lancio::hil::SimProcess sim(o);
    const auto s0 = Clock::now();
    sim.wait_ready(m);
    std::printf("lancio-sim up and answering in %.3f s: %s\n",
                std::chrono::duration<double>(Clock::now() - s0).count(), sim.command_line().c_str());
    for (int j = 0; j < lancio::robot::kArmJoints; ++j) m.set_mode(j, lancio::can::ControlMode::velocity);
    m.run(10);  // warm up
    report("TICK only (arm holding)", measure(m, ticks, 0));
    report("7 VELOCITY_MOVE + TICK per tick", measure(m, ticks, 7));
    std::printf("lancio-sim exit status %d\n", sim.stop());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hil_bench: %s\n", e.what());
    return 1;
  }
}
