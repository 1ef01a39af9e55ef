#pragma once
// Shared pieces of the HIL tests: open the bus, start a lancio-sim and wait for it, arm facts the tests check
// the simulator against (the documented iCub values, not the simulator's own tables).
#include <array>
#include <cmath>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "lancio/common/robot.hpp"
#include "lancio/hil/client.hpp"
#include "lancio/hil/sim_process.hpp"

namespace lancio::hil::test {

// Real left-arm joint limits in degrees, and the hand's open posture (joints 7..15): lancio/common/robot.hpp.
inline constexpr const robot::PerArmJoint<double>& kLowerDeg = robot::kHardwareMinDeg;
inline constexpr const robot::PerArmJoint<double>& kUpperDeg = robot::kHardwareMaxDeg;
inline constexpr const robot::PerHandJoint<double>& kHandOpenDeg = robot::kHandOpenDeg;

// One bus + master + simulator. The simulator is started and answering when the constructor returns.
struct Session {
  std::unique_ptr<can::Bus> bus;
  std::unique_ptr<Master> master;
  std::unique_ptr<SimProcess> sim;

  explicit Session(SimOptions options = {}) {
    bus = lancio::hil::open_socketcan(options.can);
    master = std::make_unique<Master>(*bus);
    sim = std::make_unique<SimProcess>(std::move(options));
    sim->wait_ready(*master);
  }
  Master& m() { return *master; }
};

inline SimOptions options(const std::string& profile = "ideal", unsigned seed = 1,
                          std::vector<std::string> extra = {}) {
  SimOptions o;
  o.profile = profile;
  o.seed = seed;
  o.extra = std::move(extra);
  return o;
}

inline double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / static_cast<double>(v.size());
}
inline double stddev(const std::vector<double>& v) {  // sample standard deviation
  if (v.size() < 2) return 0;
  const double m = mean(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

}  // namespace lancio::hil::test
