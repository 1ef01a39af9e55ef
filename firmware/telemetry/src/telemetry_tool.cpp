// lancio-rt-telemetry: converts a lancio-rt binary telemetry file to CSV.
#include <cstdio>
#include <exception>

#include "lancio/rt/telemetry.hpp"

int main(int argc, char** argv) {
  if (argc != 3 || std::string(argv[1]) == "--help") {
    std::fprintf(stderr, "usage: lancio-rt-telemetry TELEMETRY.bin OUT.csv\n");
    return argc == 2 ? 0 : 2;
  }
  try {
    const auto n = lancio::rt::export_csv(argv[1], argv[2]);
    std::printf("%zu records -> %s\n", n, argv[2]);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "lancio-rt-telemetry: %s\n", e.what());
    return 1;
  }
  return 0;
}
