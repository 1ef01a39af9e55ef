// A stand-in for one stack of `lancio babble --stacks` (tests/babble/stacks_test.cpp): no bus, no simulator.
// Appends the trials of --only-trials to the part file --out (whose header the coordinator wrote) as a
// stack's `lancio babble --resume` would: one record per trial in index order, each a pure function of the
// session's seed and its index, and for the throws regime the line of each throw that releases the ball,
// after its record. Prints a babble --json summary on stdout at the end.
//   fake_stack --out PART --only-trials LIST [--delay-ms D] [--die-after N] [--hang]
// --die-after N: exit 3 after N trials (a stack that fails); --hang: sleep until killed after them.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "fake_trials.hpp"
#include "lancio/host/babble.hpp"
#include "lancio/host/babble_stacks.hpp"
#include "lancio/host/dataset.hpp"

using namespace lancio;

int main(int argc, char** argv) {
  std::string out, list;
  int delay_ms = 0, die_after = -1;
  bool hang = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--out")
      out = value();
    else if (a == "--only-trials")
      list = value();
    else if (a == "--delay-ms")
      delay_ms = std::stoi(value());
    else if (a == "--die-after")
      die_after = std::stoi(value());
    else if (a == "--hang")
      hang = true;
    else {
      std::fprintf(stderr, "fake_stack: unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  try {
    dataset::DatasetWriter w = dataset::DatasetWriter::resume(out);
    const babble::GeneratorConfig g = babble::parse_description(w.info().description);
    int n = 0;
    for (const std::uint32_t i : babble::parse_trial_list(list, g.trials)) {
      if (n == die_after) {
        if (hang)
          for (;;) ::pause();
        std::fprintf(stderr, "fake_stack: dying after %d trials, as told\n", n);
        return 3;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
      w.append(test::fake_trial(g, i));
      if (const auto line = test::fake_throw_line(g, i)) {
        FILE* f = std::fopen((out + ".throws.jsonl").c_str(), "a");
        std::fputs(line->c_str(), f);
        std::fclose(f);
      }
      std::fprintf(stderr, "fake_stack: trial %u\n", i);
      ++n;
    }
    nlohmann::json j;
    j["this_run"] = {{"controller_s", 5.0 * n}, {"plan_steps_s", 4.0 * n}};
    std::printf("%s\n", j.dump().c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fake_stack: %s\n", e.what());
    return 1;
  }
}
