// rt_make_test_plan OUT.plan [steps] [release_step] [amplitude_deg_s]: writes a small velocity plan
// (sinusoids from the setup posture, predicted palm = the setup palm) for lancio-rt's --plan in HIL runs.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "lancio/common/plan.hpp"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr,
                 "usage: rt_make_test_plan OUT.plan [steps=150] [release_step=120] [amplitude_deg_s=10]\n");
    return 2;
  }
  const int steps = argc > 2 ? std::atoi(argv[2]) : 150;
  const int release = argc > 3 ? std::atoi(argv[3]) : 120;
  const double amp = argc > 4 ? std::atof(argv[4]) : 10;
  static lancio::plan::Plan p;
  p.steps = static_cast<std::uint16_t>(steps);
  for (int k = 0; k < steps; ++k) {
    for (int j = 0; j < lancio::robot::kArmJoints; ++j)
      p.commands[k][j] = amp * std::sin(2 * M_PI * k / steps) * (j % 2 ? 1 : -1);
    p.predicted_palm[k] = lancio::robot::kSetupPalm;
  }
  p.release_step = release;
  p.target = {0.3, 0.0, 1.0};
  std::vector<std::uint8_t> bytes(lancio::plan::serialized_size(p));
  if (lancio::plan::serialize(p, bytes) == 0) return 1;
  std::FILE* f = std::fopen(argv[1], "wb");
  if (!f || std::fwrite(bytes.data(), 1, bytes.size(), f) != bytes.size()) return 1;
  std::fclose(f);
  return 0;
}
