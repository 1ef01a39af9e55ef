// lancio-lstm-synth OUT [TRIALS=473] [STEPS=500] [SEED=1]: a synthetic babbling dataset (tests/host_lstm).
#include <cstdlib>
#include <iostream>
#include <string>

#include "synthetic.hpp"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: lancio-lstm-synth OUT [TRIALS] [STEPS] [SEED]\n";
    return 2;
  }
  const int n = argc > 2 ? std::atoi(argv[2]) : 473;
  const int steps = argc > 3 ? std::atoi(argv[3]) : 500;
  const auto seed = argc > 4 ? std::strtoull(argv[4], nullptr, 10) : 1ULL;
  lancio::dataset::DatasetInfo info;
  info.description = R"({"source":"tests/host_lstm/synthetic.hpp"})";
  lancio::dataset::write_dataset(argv[1], info, lancio::lstm::test::make_trials(n, steps, seed));
  std::cout << argv[1] << ": " << n << " trials x " << steps << " steps\n";
  return 0;
}
